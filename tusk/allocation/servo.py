"""The servo model and the MPC settings: what the controller knows of the actuators' dynamics.

:class:`ServoModel` is one servo's response to its command: a pure delay, a first-order lag, a
rate limit and a backlash width (the position limits are the controller set-up's ``limits``).
It is what the residual diagnosis estimates (its actuator-dynamics effect), what the MPC
allocator plans over, and what the controller set-up's ``[servo]`` section holds.

:class:`MpcSettings` is the controller set-up's ``[mpc]`` section: the horizon, the MPC grid and
the weights of the MPC allocator (``backend = "mpc"``).

Both are frozen value objects validated at construction; a bad value raises
:class:`~tusk.errors.ConfigError` naming the key and the fix.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from ..errors import ConfigError

# The reference servos (the UMN Ultra Stick 25e model's: Dorobantu et al. 2013, "System
# identification for small, low-cost, fixed-wing unmanned aircraft", J. Aircraft 50(4)):
# surfaces limited to +-25 deg, 150 deg/s, a 20 ms transport delay and a 30 ms first-order lag,
# 1 deg hysteresis. Every default in tusk that stands for "the servos" comes from here: the
# allocator's limits, the device's clamp, the virtual tunnel's servos, the set-up's [servo].
SERVO_LIMIT_DEG = 25.0
SERVO_RATE_DPS = 150.0
SERVO_DELAY_S = 0.020
SERVO_LAG_S = 0.030
SERVO_BACKLASH_DEG = 1.0


def _finite_nonnegative(key: str, value: float, *, upper: float, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(key, f"{value!r} is not a number; give it in [{unit}]") from None
    if not math.isfinite(v) or v < 0 or v > upper:
        raise ConfigError(key, f"{v!r} is out of range; use 0 <= {key} <= {upper} [{unit}]")
    return v


@dataclass(frozen=True)
class ServoModel:
    """One servo's response to its command, the same for every surface.

    Parameters
    ----------
    delay_s : pure (transport) delay [s], >= 0.
    lag_s : first-order lag time constant [s], >= 0.
    rate_dps : rate limit [deg/s], > 0; ``inf`` for none.
    backlash_deg : backlash (hysteresis) width [deg], >= 0.
    source : where the numbers come from (``"config"``, ``"diagnosis: FILE"``, ...).
    """

    delay_s: float = 0.0
    lag_s: float = 0.0
    rate_dps: float = math.inf
    backlash_deg: float = 0.0
    source: str = "config"

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalize in place once
        set_(
            self,
            "delay_s",
            _finite_nonnegative("servo.delay_s", self.delay_s, upper=1.0, unit="s"),
        )
        set_(self, "lag_s", _finite_nonnegative("servo.lag_s", self.lag_s, upper=2.0, unit="s"))
        set_(
            self,
            "backlash_deg",
            _finite_nonnegative("servo.backlash_deg", self.backlash_deg, upper=10.0, unit="deg"),
        )
        try:
            rate = float(self.rate_dps)
        except (TypeError, ValueError):
            raise ConfigError(
                "servo.rate_dps", f"{self.rate_dps!r} is not a number; give it in [deg/s]"
            ) from None
        if math.isnan(rate) or rate <= 0:
            raise ConfigError(
                "servo.rate_dps", f"{rate!r}; a rate limit is > 0 [deg/s] (inf for none)"
            )
        set_(self, "rate_dps", rate)

    @property
    def is_identity(self) -> bool:
        """True when the servo follows its command at once (no delay, lag, rate or backlash)."""
        return (
            self.delay_s == 0
            and self.lag_s == 0
            and math.isinf(self.rate_dps)
            and self.backlash_deg == 0
        )

    def to_dict(self) -> dict:
        """JSON/TOML-safe mapping (an unlimited rate is ``None``)."""
        d = asdict(self)
        d["rate_dps"] = None if math.isinf(self.rate_dps) else self.rate_dps
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str | None = None) -> ServoModel:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ConfigError`."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(
                f"servo.{unknown[0]}", f"unknown key; the servo model has {sorted(known)}"
            )
        kw = dict(d)
        if kw.get("rate_dps") is None:
            kw["rate_dps"] = math.inf
        if source is not None:
            kw["source"] = source
        return cls(**kw)


# MPC defaults: a horizon that covers the reference servos' delay plus two lag time constants
# (20 + 2 x 30 ms = 80 ms) on a 10 ms grid; weights relative to the one-step allocator's l1.
DEFAULT_HORIZON = 10
DEFAULT_MPC_DT_S = 0.01
MPC_SOLVERS = ("qpoases", "osqp", "daqp", "qrqp", "proxqp", "highs")


@dataclass(frozen=True)
class MpcSettings:
    """The MPC allocator's horizon, grid and weights (the controller set-up's ``[mpc]``).

    Parameters
    ----------
    horizon : number of MPC steps, >= 1.
    dt_s : MPC grid step [s] (> 0); coarser than the control period is move blocking in time.
    w_rate : weight of the command rate ||u_k - u_{k-1}||^2 along the horizon (>= 0), in the
        same units as the one-step allocator's l1.
    w_trim : weight toward trim ||u_k - u_trim||^2 along the horizon (>= 0), as l0.
    w_terminal : extra weight of the last step's wrench error (>= 0).
    solver : CasADi ``conic`` plugin, one of :data:`MPC_SOLVERS`.
    preview : use a known target schedule over the horizon where one is given (else hold it).
    """

    horizon: int = DEFAULT_HORIZON
    dt_s: float = DEFAULT_MPC_DT_S
    w_rate: float | None = None  # None: the set-up's l1
    w_trim: float | None = None  # None: the set-up's l0
    w_terminal: float = 0.0
    solver: str = "qpoases"
    preview: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ConfigError("mpc.horizon", f"{self.horizon!r}; give an integer >= 1")
        try:
            dt = float(self.dt_s)
        except (TypeError, ValueError):
            raise ConfigError("mpc.dt_s", f"{self.dt_s!r} is not a number [s]") from None
        if not math.isfinite(dt) or dt <= 0:
            raise ConfigError("mpc.dt_s", f"{dt!r}; the MPC grid step is > 0 [s]")
        object.__setattr__(self, "dt_s", dt)
        for key in ("w_rate", "w_trim", "w_terminal"):
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(
                    self, key, _finite_nonnegative(f"mpc.{key}", v, upper=1e12, unit="-")
                )
        if self.solver not in MPC_SOLVERS:
            raise ConfigError("mpc.solver", f"{self.solver!r}; use one of {MPC_SOLVERS}")

    def check_servo(self, servo: ServoModel) -> None:
        """Raise :class:`ConfigError` when the horizon cannot represent the servo's delay."""
        span_s = self.horizon * self.dt_s
        if servo.delay_s >= span_s:
            raise ConfigError(
                "servo.delay_s",
                f"{servo.delay_s} s is not shorter than the MPC horizon "
                f"({self.horizon} x {self.dt_s} s = {span_s:g} s); raise mpc.horizon or "
                "mpc.dt_s",
            )

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict) -> MpcSettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"mpc.{unknown[0]}", f"unknown key; [mpc] has {sorted(known)}")
        return cls(**d)


# the set-up's default [servo]: the reference servos' delay, lag and rate (backlash is left to
# the plant; the MPC plans with a smooth servo)
REFERENCE_SERVO = ServoModel(
    delay_s=SERVO_DELAY_S, lag_s=SERVO_LAG_S, rate_dps=SERVO_RATE_DPS, source="reference servos"
)

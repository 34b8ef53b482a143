"""The controller set-up: everything that decides a command, one validated value, one TOML file.

:class:`ControllerSetup` holds the allocation backend, the trim, the position and rate limits,
the weights rule with its parameters, the target rule, the MPC's horizon and the servo model.
``tusk track``, ``tusk onboard`` and ``tusk demo`` all fly one (``--controller FILE``; their
per-flag options override the file's entries), so the controller a figure measures is the one a
user flies. Its file form (``tusk controller init`` writes the default with comments)::

    [allocation]
    backend = "box"              # any installed backend name, or "mpc"
    trim_deg = [0, 0, 0, 0]
    linearize = "previous"       # unstructured models: at the previous command, or "trim"
    [limits]                     # the reference servos by default
    lower_deg = -25              # scalar or 4 values
    upper_deg = 25
    rate_dps = 150               # unbounded = true says "no limits" explicitly
    [weights]
    rule = "coefficients"        # "coefficients" | "fixed" | "explicit"
    kappa = 1.0                  # coefficients: l1 = kappa lambda0, l0 = l0_rel lambda0
    l0_rel = [0.1, 0.1, 0.001, 0.001]  # per surface: the flaperons, which the wing taps see
    [target]
    rule = "attitude"            # "attitude" | "setup" | "file" (then file = "PATH")
    [mpc]                        # tusk.allocation.servo.MpcSettings (backend = "mpc")
    horizon = 10
    [servo]                      # tusk.allocation.servo.ServoModel
    delay_s = 0.02
    lag_s = 0.03
    rate_dps = 150

Weights rules (:mod:`tusk.tracking.weights` states and derives them):

- ``coefficients``: W = 1 / (q S_i) on Fz, Tx, Ty, Tz (0 on Fx, Fy) at the airspeed, l1 = kappa
  lambda0, l0 = l0_rel lambda0. The airspeed is the one measured each tick (the calibrated
  probes' mean V, :meth:`tusk.contract.FrameModel.airspeed_mps`): the controller re-weights
  every tick, in tracking and onboard alike (:class:`~tusk.controller.step.WrenchController`).
- ``fixed``: W = I and the given l0, l1 (the allocation package's defaults 1e-4, 1e-3).
- ``explicit``: the given W (6 values) with the given l0, l1.

Every bad entry raises :class:`~tusk.errors.ConfigError` naming the file, the key and the fix.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ..allocation.problem import DEFAULT_L0, DEFAULT_L1, ActuatorLimits
from ..allocation.servo import (
    REFERENCE_SERVO,
    SERVO_LIMIT_DEG,
    SERVO_RATE_DPS,
    MpcSettings,
    ServoModel,
)
from ..errors import BackendNotFound, ConfigError

N_CONTROLS = 4  # u = [d_la, d_ra, d_el, d_ru] [deg] (tusk.runs.CONTROLS)
N_WRENCH = 6
MPC_BACKEND = "mpc"
WEIGHT_RULES = ("coefficients", "fixed", "explicit")
TARGET_RULES = ("attitude", "setup", "file")
LINEARIZE = ("previous", "trim")
# the coefficients rule's defaults (tusk.tracking.weights): half-way to the optimum each tick at
# the surfaces' mean control power; l0 per surface (la, ra, el, ru): on the flaperons, whose
# deflection the wing taps in the observation see, a pull toward trim that keeps that loop
# stable; on the tail surfaces only for uniqueness
DEFAULT_KAPPA = 1.0
DEFAULT_L0_REL = (0.1, 0.1, 1e-3, 1e-3)
# below this measured airspeed the coefficients rule weighs as at it (W grows as 1 / V^2: a
# stalled or starting tunnel must not make W, and with it the command, jump)
MIN_WEIGHT_SPEED_MPS = 3.0
REFERENCE_SPEED_MPS = 10.0  # the weights before any valid flow was measured (training speed)
# the control rate the coefficients rule's kappa is stated at (the paper campaign's tracking)
REFERENCE_TICK_HZ = 100.0

# the TOML file's sections and keys, with what each means (the comments of `controller init`)
SCHEMA = {
    "allocation": {
        "backend": 'an installed backend (box, osqp, qpsolvers:daqp, casadi, ...) or "mpc"',
        "trim_deg": "trim command [deg], 4 values; the command before the first tick",
        "linearize": 'unstructured models: linearized at the "previous" command or at "trim"',
    },
    "limits": {
        "lower_deg": "position limits [deg], a scalar or 4 values",
        "upper_deg": "",
        "rate_dps": "rate limit [deg/s], a scalar or 4 values",
        "unbounded": "true: no position or rate limit at all (says so explicitly)",
    },
    "weights": {
        "rule": '"coefficients" | "fixed" | "explicit"',
        "kappa": "coefficients: l1 = kappa x the surfaces' mean control power lambda0",
        "l0_rel": "coefficients: l0 = l0_rel x lambda0, a scalar or 4 values (one per surface)",
        "l0": "fixed, explicit: weight of ||u - u_trim||^2 [N^2/deg^2], a scalar or 4 values",
        "l1": "fixed, explicit: weight of ||u - u_prev||^2 [N^2/deg^2]",
        "W": "explicit: wrench weights, 6 values (Fx, Fy, Fz, Tx, Ty, Tz)",
    },
    "target": {
        "rule": "\"attitude\" (the set-up's program on the trim at each instant's rig "
        'attitude) | "setup" (its own target_* columns) | "file"',
        "file": 'rule "file": a run with target_Fx_n .. target_Tz_nm (relative to this file)',
    },
    "mpc": {
        "horizon": "MPC steps (backend = mpc)",
        "dt_s": "MPC grid step [s]",
        "w_rate": "weight of the command rate (default: l1)",
        "w_trim": "weight toward trim (default: l0)",
        "w_terminal": "extra weight of the last step's wrench error",
        "solver": "CasADi conic plugin",
        "preview": "use a known target schedule over the horizon",
    },
    "servo": {
        "delay_s": "pure delay [s]",
        "lag_s": "first-order lag [s]",
        "rate_dps": "rate limit [deg/s] (inf: none)",
        "backlash_deg": "backlash width [deg]",
        "source": "where the numbers come from",
    },
}


def _number(key: str, value, *, unit: str, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(key, f"{value!r} is not a number; give it in [{unit}]")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ConfigError(key, f"{v!r}; give a finite number in [{unit}]")
    return v


def _vector(key: str, value, *, n: int, unit: str, allow_inf: bool = False) -> tuple:
    """A scalar or ``n`` numbers -> a tuple of ``n`` floats; errors name the key and the fix."""
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) != n:
            raise ConfigError(key, f"{len(value)} values; give a scalar or {n} values [{unit}]")
        return tuple(_number(key, v, unit=unit, allow_inf=allow_inf) for v in value)
    return (_number(key, value, unit=unit, allow_inf=allow_inf),) * n


def kappa_at(kappa: float, rate_hz: float) -> float:
    """The coefficients rule's kappa at control rate ``rate_hz`` [Hz] for ``kappa`` stated at
    :data:`REFERENCE_TICK_HZ`: the same smoothing time constant in seconds.

    At the surfaces' mean control power the command keeps r = kappa / (1 + kappa) of its
    distance to the unsmoothed optimum per tick, a first-order filter of time constant
    tau = -dt / ln r; the same tau at another rate keeps r' = r^(f_ref / f) per tick, which is
    kappa' = r' / (1 - r') (kappa 1 at 100 Hz: tau 14.4 ms; kappa' 5.29 at 400 Hz).
    """
    f = float(rate_hz)
    if not (math.isfinite(f) and f > 0):
        raise ConfigError("rate_hz", f"{rate_hz!r}; the control rate is > 0 [Hz]")
    r = (kappa / (1.0 + kappa)) ** (REFERENCE_TICK_HZ / f)
    return r / (1.0 - r)


def check_backend(name: str) -> None:
    """Raise :class:`ConfigError` (key ``allocation.backend``) unless ``name`` is ``mpc`` or
    an allocation backend usable here; the message lists the installed ones."""
    if name == MPC_BACKEND:
        return
    from ..allocation.backends import _resolve, available_backends

    if not isinstance(name, str):
        raise ConfigError("allocation.backend", f"{name!r} is not a backend name")
    try:
        _resolve(name)
        if ":" in name and name not in available_backends():
            raise BackendNotFound(name)
    except BackendNotFound:
        raise ConfigError(
            "allocation.backend",
            f"'{name}' is not an installed backend; use one of {available_backends()} or "
            f"'{MPC_BACKEND}' (a missing solver library: pip install 'tusk-control[all]')",
        ) from None


@dataclass(frozen=True)
class ControllerSetup:
    """Everything that decides a command (module docstring); frozen, validated on creation.

    Parameters
    ----------
    backend : allocation backend name, or ``"mpc"`` for the MPC allocator.
    trim_deg : trim command (4,) [deg]; also the command before the first tick.
    linearize : where models that are not control-affine are linearized: ``previous``
        (the previous command, a successive linearization) or ``trim``.
    lower_deg, upper_deg : position limits (4,) [deg]; rate_dps : rate limits (4,) [deg/s]
        (``inf``: none). Default the reference servos (:mod:`tusk.allocation.servo`).
    weights_rule : ``coefficients``, ``fixed`` or ``explicit`` (module docstring).
    kappa, l0_rel : the coefficients rule's l1 and l0 relative to lambda0 (``l0_rel`` a scalar
        or 4 values, one per surface; default 0.1 on the flaperons, 0.001 on the tail:
        :mod:`tusk.tracking.weights`, "l0").
    l0, l1 : weights of ||u - u_trim||^2 and ||u - u_prev||^2 [N^2/deg^2] (fixed, explicit;
        ``l0`` a scalar or 4 values).
    W : wrench weights (6,) (explicit; resolved coefficients give them too).
    target_rule : ``attitude``, ``setup`` or ``file`` (then ``target_file``).
    mpc : the MPC's horizon, grid and weights (used when ``backend == "mpc"``).
    servo : the servo model (the MPC's plant).
    source : where the set-up came from (a file path, ``"defaults"``); not part of equality.
    """

    backend: str = "box"
    trim_deg: tuple[float, ...] = (0.0,) * N_CONTROLS
    linearize: str = "previous"
    lower_deg: tuple[float, ...] = (-SERVO_LIMIT_DEG,) * N_CONTROLS
    upper_deg: tuple[float, ...] = (SERVO_LIMIT_DEG,) * N_CONTROLS
    rate_dps: tuple[float, ...] = (SERVO_RATE_DPS,) * N_CONTROLS
    weights_rule: str = "coefficients"
    kappa: float = DEFAULT_KAPPA
    l0_rel: float | tuple[float, ...] = DEFAULT_L0_REL
    l0: float | tuple[float, ...] = DEFAULT_L0
    l1: float = DEFAULT_L1
    W: tuple[float, ...] | None = None
    target_rule: str = "attitude"
    target_file: str | None = None
    mpc: MpcSettings = field(default_factory=MpcSettings)
    servo: ServoModel = REFERENCE_SERVO
    source: str = field(default="defaults", compare=False)

    def __post_init__(self) -> None:
        put = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 - frozen: normalize once
        check_backend(self.backend)
        put("trim_deg", _vector("allocation.trim_deg", self.trim_deg, n=N_CONTROLS, unit="deg"))
        if self.linearize not in LINEARIZE:
            raise ConfigError(
                "allocation.linearize", f"{self.linearize!r}; use one of {list(LINEARIZE)}"
            )
        for key, name in (("limits.lower_deg", "lower_deg"), ("limits.upper_deg", "upper_deg")):
            put(name, _vector(key, getattr(self, name), n=N_CONTROLS, unit="deg", allow_inf=True))
        lo, hi = np.array(self.lower_deg), np.array(self.upper_deg)
        if (lo > hi).any():
            i = int(np.flatnonzero(lo > hi)[0])
            raise ConfigError(
                "limits.lower_deg",
                f"lower_deg[{i}] = {lo[i]:g} is above upper_deg[{i}] = {hi[i]:g} deg; "
                "give lower_deg <= upper_deg",
            )
        rate = _vector(
            "limits.rate_dps", self.rate_dps, n=N_CONTROLS, unit="deg/s", allow_inf=True
        )
        unbounded = (lo == -np.inf).all() and (hi == np.inf).all() and np.isinf(rate).all()
        if not np.isfinite(np.r_[lo, hi]).all() and not unbounded:
            raise ConfigError(
                "limits.lower_deg",
                "infinite position limits; give finite limits [deg], or `unbounded = true` "
                "for no position or rate limit at all",
            )
        if any(r <= 0 for r in rate):
            raise ConfigError(
                "limits.rate_dps",
                f"{list(rate)}; a rate limit is > 0 [deg/s] (`unbounded = true` for none)",
            )
        put("rate_dps", rate)
        if not all(lo_ <= t <= hi_ for lo_, t, hi_ in zip(lo, self.trim_deg, hi, strict=True)):
            raise ConfigError(
                "allocation.trim_deg",
                f"{list(self.trim_deg)} is outside the position limits; put the trim within "
                "[lower_deg, upper_deg]",
            )
        if self.weights_rule not in WEIGHT_RULES:
            raise ConfigError("weights.rule", f"{self.weights_rule!r}; use one of {WEIGHT_RULES}")
        put("kappa", _number("weights.kappa", self.kappa, unit="-"))
        put("l0_rel", _per_surface("weights.l0_rel", self.l0_rel, unit="-"))
        if not (self.kappa > 0 and min(_values(self.l0_rel)) >= 0):
            raise ConfigError(
                "weights.kappa",
                f"kappa {self.kappa:g}, l0_rel {weight_text(self.l0_rel)}: need kappa > 0 and "
                "l0_rel >= 0",
            )
        put("l0", _per_surface("weights.l0", self.l0, unit="N^2/deg^2"))
        put("l1", _number("weights.l1", self.l1, unit="N^2/deg^2"))
        l0 = _values(self.l0)
        if not (min(l0) >= 0 and self.l1 >= 0 and min(l0) + self.l1 > 0):
            raise ConfigError(
                "weights.l1",
                f"l0 {weight_text(self.l0)}, l1 {self.l1:g}: need both >= 0 and l0 + l1 > 0 "
                "(try l1 = 1e-3)",
            )
        if self.W is not None:
            if not isinstance(self.W, (list, tuple, np.ndarray)):
                raise ConfigError("weights.W", f"give {N_WRENCH} values (Fx, Fy, Fz, Tx, Ty, Tz)")
            W = _vector("weights.W", self.W, n=N_WRENCH, unit="1/N, 1/(N m)")
            if any(w < 0 for w in W) or not any(w > 0 for w in W):
                raise ConfigError("weights.W", f"{list(W)}; weights are >= 0, at least one > 0")
            put("W", W)
        if self.weights_rule == "explicit" and self.W is None:
            raise ConfigError("weights.W", 'rule "explicit" needs W = [6 values]')
        if self.target_rule not in TARGET_RULES:
            raise ConfigError("target.rule", f"{self.target_rule!r}; use one of {TARGET_RULES}")
        if (self.target_rule == "file") != (self.target_file is not None):
            raise ConfigError(
                "target.file",
                'give file = "PATH" exactly when rule = "file"'
                if self.target_rule == "file"
                else f'file is only read with rule = "file" (the rule is "{self.target_rule}")',
            )
        if not isinstance(self.mpc, MpcSettings):
            raise ConfigError("mpc", f"expected MpcSettings, got {type(self.mpc).__name__}")
        if not isinstance(self.servo, ServoModel):
            raise ConfigError("servo", f"expected ServoModel, got {type(self.servo).__name__}")
        if self.backend == MPC_BACKEND:
            self.mpc.check_servo(self.servo)

    # -- derived views -----------------------------------------------------------------------
    @classmethod
    def unbounded(cls, **changes) -> ControllerSetup:
        """No position or rate limit (the allocator's; the servos keep their own)."""
        inf = (math.inf,) * N_CONTROLS
        return cls(lower_deg=(-math.inf,) * N_CONTROLS, upper_deg=inf, rate_dps=inf, **changes)

    @property
    def is_unbounded(self) -> bool:
        return all(math.isinf(v) for v in (*self.lower_deg, *self.upper_deg, *self.rate_dps))

    @property
    def limits(self) -> ActuatorLimits:
        """The position and rate limits as :class:`tusk.allocation.ActuatorLimits`."""
        return ActuatorLimits(
            lb=np.array(self.lower_deg), ub=np.array(self.upper_deg), rate=np.array(self.rate_dps)
        )

    def replace(self, **changes) -> ControllerSetup:
        """A copy with ``changes`` (validated again): how per-flag options override a file."""
        return replace(self, **changes)

    def weights_at(
        self, speed_mps: float | None, rate_hz: float | None = None
    ) -> tuple[np.ndarray | None, float, float]:
        """(W (6,) or None for identity, l0, l1) at airspeed ``speed_mps`` [m/s] and control
        rate ``rate_hz`` [Hz] (default :data:`REFERENCE_TICK_HZ`).

        Rule ``coefficients`` needs a speed: None or NaN (no valid flow) raises; a speed below
        :data:`MIN_WEIGHT_SPEED_MPS` weighs as at it. Its ``kappa`` is stated at
        :data:`REFERENCE_TICK_HZ`: at another rate l1 gives the same smoothing time constant
        in seconds (:func:`kappa_at`), so 400 Hz onboard smooths as 100 Hz tracking does.
        """
        if self.weights_rule == "fixed":
            return None, _weight(self.l0), self.l1
        if self.weights_rule == "explicit":
            return np.array(self.W), _weight(self.l0), self.l1
        if speed_mps is None or not math.isfinite(speed_mps):
            raise ConfigError(
                "weights.rule",
                "the coefficients rule scales W with the airspeed: give a speed [m/s] "
                "(setup.resolved(speed_mps), setup.allocator(model, speed_mps=...))",
            )
        from ..tracking.weights import coefficient_weights

        speed = max(float(speed_mps), MIN_WEIGHT_SPEED_MPS)
        kappa = kappa_at(self.kappa, REFERENCE_TICK_HZ if rate_hz is None else rate_hz)
        w, l0, l1 = coefficient_weights(speed, kappa=kappa, l0_rel=self.l0_rel)
        return w, _weight(l0), l1

    def resolved(
        self, speed_mps: float | None = None, rate_hz: float | None = None
    ) -> ControllerSetup:
        """The set-up with its weights as numbers (rule ``explicit``; W None stays identity
        for ``fixed``) at airspeed ``speed_mps`` [m/s] (needed by ``coefficients``) and
        control rate ``rate_hz`` [Hz] (default :data:`REFERENCE_TICK_HZ`)."""
        if self.weights_rule != "coefficients":
            return self
        w, l0, l1 = self.weights_at(speed_mps, rate_hz)
        l0 = float(l0) if np.ndim(l0) == 0 else tuple(float(x) for x in l0)
        return replace(self, weights_rule="explicit", W=tuple(float(x) for x in w), l0=l0, l1=l1)

    def allocator(self, model, speed_mps: float | None = None, rate_hz: float | None = None):
        """The allocator this set-up flies for ``model``: the one-step
        :class:`tusk.allocation.Allocator`, or with ``backend = "mpc"`` the MPC allocator
        (:class:`tusk.allocation.mpc.MpcAllocator`), weighted at ``speed_mps`` [m/s] (rule
        ``coefficients``: default the reference speed, re-weighted each tick by the
        controller from the measured airspeed) for a control rate ``rate_hz`` [Hz]."""
        speed = REFERENCE_SPEED_MPS if speed_mps is None else speed_mps
        W, l0, l1 = self.weights_at(speed, rate_hz)
        common = dict(limits=self.limits, weights=W, l0=l0, l1=l1, u_trim=np.array(self.trim_deg))
        if self.backend != MPC_BACKEND:
            from ..allocation import Allocator

            return Allocator(model, backend=self.backend, **common)
        try:
            from ..allocation.mpc import MpcAllocator
        except ImportError:
            raise ConfigError(
                "allocation.backend",
                '"mpc" needs tusk.allocation.mpc.MpcAllocator, which this installation does '
                'not have; use a one-step backend (backend = "box") or install a tusk with '
                "the MPC allocator and the casadi extra",
            ) from None
        return MpcAllocator(model, **common, mpc=self.mpc, servo=self.servo)

    def controller(
        self, model, target=None, *, speed_mps: float | None = None, rate_hz: float | None = None
    ):
        """The :class:`~tusk.controller.step.WrenchController` this set-up flies with ``model``
        toward ``target``: its allocator (:meth:`allocator`, first weighted at ``speed_mps``),
        the linearization of a model that is not control-affine (``linearize``) and, with rule
        ``coefficients``, the re-weighting at the airspeed measured each tick; ``rate_hz``: the
        control rate (the rule's smoothing is a time constant, :meth:`weights_at`)."""
        from .step import LinearizedAtPrevious, Reweight, WrenchController

        linearize = self.linearize == "previous" and not model.affine
        shim = LinearizedAtPrevious(model) if linearize else model
        speed = REFERENCE_SPEED_MPS if speed_mps is None else float(speed_mps)
        allocator = self.allocator(shim, speed, rate_hz)
        if linearize:
            shim.allocator = allocator
        reweight = None
        if self.weights_rule == "coefficients":
            w, _, _ = self.weights_at(REFERENCE_SPEED_MPS)
            reweight = Reweight(
                w * REFERENCE_SPEED_MPS**2,
                speed_mps=max(speed, MIN_WEIGHT_SPEED_MPS),
                min_speed_mps=MIN_WEIGHT_SPEED_MPS,
            )
        return WrenchController(shim, allocator, target, reweight)

    def target_for(self, setup_run, *, base: Path | None = None):
        """The :class:`~tusk.controller.step.WrenchTarget` this set-up flies on a tracking
        set-up (a run, :mod:`tusk.tracking.setups`): its program on the attitude trim, its own
        target columns, or the target file's (``base``: the folder ``target_file`` is
        relative to; default the set-up file's)."""
        from ..runs import read_run
        from .step import WrenchTarget

        if self.target_rule == "file":
            return WrenchTarget.from_run(read_run(self.target_path(base)))
        if self.target_rule == "attitude":
            from ..tracking.targets import attitude_target

            setup_run = attitude_target(setup_run)
        return WrenchTarget.from_run(setup_run)

    def target_path(self, base: Path | None = None) -> Path:
        p = Path(self.target_file)
        if not p.is_absolute():
            root = base if base is not None else _source_dir(self.source)
            p = root / p
        return p

    # -- mappings and files ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The TOML file's sections as a mapping (JSON-safe: ``inf`` is None, as in sidecars)."""
        d = self._sections()
        j = lambda v: None if isinstance(v, float) and math.isinf(v) else v  # noqa: E731
        for sec in d.values():
            for k, v in sec.items():
                sec[k] = [j(x) for x in v] if isinstance(v, list) else j(v)
        return d

    def _sections(self) -> dict:
        lim: dict = {"unbounded": True} if self.is_unbounded else {}
        if not self.is_unbounded:
            lim.update(
                lower_deg=_compact(self.lower_deg),
                upper_deg=_compact(self.upper_deg),
                rate_dps=_compact(self.rate_dps),
            )
        weights: dict = {"rule": self.weights_rule}
        if self.weights_rule == "coefficients":
            weights.update(kappa=self.kappa, l0_rel=_compact(_values(self.l0_rel)))
        else:
            weights.update(l0=_compact(_values(self.l0)), l1=self.l1)
            if self.W is not None:
                weights["W"] = list(self.W)
        target: dict = {"rule": self.target_rule}
        if self.target_file is not None:
            target["file"] = self.target_file
        return {
            "allocation": {
                "backend": self.backend,
                "trim_deg": list(self.trim_deg),
                "linearize": self.linearize,
            },
            "limits": lim,
            "weights": weights,
            "target": target,
            "mpc": self.mpc.to_dict(),
            "servo": {k: v for k, v in asdict(self.servo).items()},
        }

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "mapping") -> ControllerSetup:
        """A set-up from the file's sections (missing entries take the defaults), or from
        :meth:`to_dict`'s mapping (a log's sidecar); unknown sections or keys, and bad values,
        raise :class:`ConfigError` naming the key."""
        d = dict(d)
        unknown = sorted(set(d) - set(SCHEMA))
        if unknown:
            raise ConfigError(unknown[0], f"unknown section; the sections are {list(SCHEMA)}")
        sec = {}
        for name, keys in SCHEMA.items():
            part = d.get(name, {})
            if not isinstance(part, dict):
                raise ConfigError(name, f"expected a [{name}] table, got {part!r}")
            bad = sorted(set(part) - set(keys))
            if bad:
                raise ConfigError(f"{name}.{bad[0]}", _unknown_key(name, bad[0], keys))
            sec[name] = part
        kw: dict = {"source": source}
        a, lim, w, t = sec["allocation"], sec["limits"], sec["weights"], sec["target"]
        kw.update({k: a[k] for k in ("backend", "trim_deg", "linearize") if k in a})
        unbounded = lim.get("unbounded", False)
        if not isinstance(unbounded, bool):
            raise ConfigError("limits.unbounded", f"{unbounded!r}; write true or false")
        if unbounded:
            given = sorted(set(lim) - {"unbounded"})
            if given:
                raise ConfigError(
                    f"limits.{given[0]}",
                    "unbounded = true means no limits; drop the limits or unbounded",
                )
            inf = (math.inf,) * N_CONTROLS
            kw.update(lower_deg=tuple(-x for x in inf), upper_deg=inf, rate_dps=inf)
        else:
            kw.update({k: lim[k] for k in ("lower_deg", "upper_deg") if k in lim})
            if "rate_dps" in lim:  # None is to_dict's (a sidecar's) JSON form of inf
                kw["rate_dps"] = _inf_for_none(lim["rate_dps"])
        if "rule" in w:
            kw["weights_rule"] = w["rule"]
        kw.update({k: w[k] for k in ("kappa", "l0_rel", "l0", "l1", "W") if k in w})
        if "rule" in t:
            kw["target_rule"] = t["rule"]
        if "file" in t:
            kw["target_file"] = str(t["file"])
        kw["mpc"] = MpcSettings.from_dict(sec["mpc"]) if sec["mpc"] else MpcSettings()
        if sec["servo"]:
            base = asdict(REFERENCE_SERVO) | {"source": source}
            kw["servo"] = ServoModel.from_dict(base | sec["servo"])
        return cls(**kw)

    @classmethod
    def from_toml(cls, path: str | Path) -> ControllerSetup:
        """Read a controller file; any error names the file, the key and the fix."""
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10: the same parser as the tomli package
            import tomli as tomllib

        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError("file", f"cannot read it ({exc.strerror})", path=path) from None
        try:
            d = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("file", f"not valid TOML ({exc})", path=path) from None
        try:
            return cls.from_dict(d, source=str(path))
        except ConfigError as exc:
            raise ConfigError(exc.key, exc.problem, path=path) from None

    def to_toml(self, path: str | Path | None = None, *, comments: bool = True) -> str:
        """The TOML text of this set-up (with a comment per key); written to ``path`` if given."""
        lines = [
            "# tusk controller set-up: everything that decides a command (docs/controller.md).",
            "# tusk track / onboard / demo --controller FILE; their flags override entries.",
        ]
        for name, entries in self._sections().items():
            lines.append("")
            lines.append(f"[{name}]")
            for key, value in entries.items():
                text = f"{key} = {_toml_value(value)}"
                note = SCHEMA[name].get(key, "")
                lines.append(f"{text:<32} # {note}" if comments and note else text)
        out = "\n".join(lines) + "\n"
        if path is not None:
            Path(path).write_text(out, encoding="utf-8")
        return out

    def describe(self) -> str:
        """One line: backend, limits, weights, target (for logs and reports)."""
        if self.is_unbounded:
            lim = "unbounded"
        else:
            lim = (
                f"{_compact(self.lower_deg)}..{_compact(self.upper_deg)} deg, "
                f"{_compact(self.rate_dps)} deg/s"
            )
        if self.weights_rule == "coefficients":
            w = f"coefficients (kappa {self.kappa:g}, l0_rel {weight_text(self.l0_rel)})"
        else:
            w = f"{self.weights_rule} (W {list(self.W) if self.W else 'I'}, "
            w += f"l0 {weight_text(self.l0)}, "
            w += f"l1 {self.l1:g})"
        t = self.target_rule + (f" {self.target_file}" if self.target_file else "")
        return f"backend {self.backend}, limits {lim}, weights {w}, target {t}"


def _unknown_key(section: str, key: str, keys) -> str:
    """Why ``key`` is not in ``[section]``: a known quantity in another unit, or unknown."""
    base = key.rsplit("_", 1)[0]
    same = [k for k in keys if k.rsplit("_", 1)[0] == base and "_" in k]
    if same and "_" in key:
        unit = same[0].rsplit("_", 1)[1]
        return (
            f"wrong unit: [{section}] takes {same[0]} (in {unit}); convert the value and "
            f"name it {same[0]}"
        )
    return f"unknown key; [{section}] has {', '.join(keys)}"


def _per_surface(key: str, value, *, unit: str):
    """A weight given as a scalar (kept a float) or one value per surface (a tuple of 4)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        vals = _vector(key, value, n=N_CONTROLS, unit=unit)
        return vals[0] if all(v == vals[0] for v in vals) else vals
    return _number(key, value, unit=unit)


def _values(value) -> tuple[float, ...]:
    """A scalar-or-per-surface weight as its values (one, or one per surface)."""
    return tuple(value) if isinstance(value, tuple) else (value,)


def _weight(value):
    """A scalar-or-per-surface weight as the allocator takes it: a float or a (4,) array."""
    return np.array(value, dtype=float) if isinstance(value, (tuple, list, np.ndarray)) else value


def weight_text(value, spec: str = "g") -> str:
    """A scalar or per-surface weight as text (``spec``: the number format): ``1e-05`` or
    ``[0.1, 0.1, 0.001, 0.001]``."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(format(float(v), spec) for v in value) + "]"
    return format(float(value), spec)


def _inf_for_none(value):
    """A rate limit as :meth:`ControllerSetup.to_dict` writes it (None: inf), back to numbers."""
    if isinstance(value, (list, tuple)):
        return [math.inf if v is None else v for v in value]
    return math.inf if value is None else value


def _source_dir(source: str) -> Path:
    p = Path(source)
    return p.parent if p.suffix == ".toml" else Path.cwd()


def _compact(values):
    """One number where every actuator has the same, else the list."""
    vals = list(values)
    return vals[0] if all(v == vals[0] for v in vals) else vals


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    return str(v)


FIELDS = tuple(f.name for f in fields(ControllerSetup))

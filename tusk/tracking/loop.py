"""One closed-loop force-tracking run in the virtual tunnel.

Every tick (the set-up's sample period, 10 ms in the paper campaign):

1. the tunnel's last sample gives the probe and tap pressures and the air density;
2. :class:`tusk.controller.WrenchController` turns them into the observation o (through the
   model's probe calibration), asks the model for A(o), B(o) and the allocator for the command
   u that best meets the target wrench within the limits (the same code the onboard loop runs);
3. u (through an optional command filter, such as a lag-aware commander) goes to the tunnel's
   servos for one period while the rig and vane follow the set-up's schedule, and the balance
   measures the wrench at its end.

The result is a run in the run format (role ``tracking``): every tunnel column, the target
``target_*`` (row j holds the set-point that row j's command was allocated for, that is the
set-up's target one tick earlier), the model's predicted wrench ``pred_*`` (A + B u; held
from the last tick that had one where the allocator fell back), the
allocator's own deflection ``alloc_*_deg`` (equal to ``u_*_deg`` without a command filter)
and the allocation status per tick (``alloc_status`` as a code, ``alloc_saturated``,
``alloc_failed``; the code table is in the sidecar). It can be evaluated and diagnosed like any
recorded run.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..allocation import DEFAULT_L0, DEFAULT_L1, Allocator, Status
from ..controller import WrenchController, WrenchTarget
from ..errors import ConfigError, DimensionError
from ..runs import CONTROLS, PROBE_PORTS, TAPS, TARGETS, TIME, WRENCH, Run
from .oracle import ORACLE, TunnelOracle
from .setups import schedule, setup_rate_hz, setup_speed_mps
from .weights import DEFAULT_KAPPA, DEFAULT_L0_REL, WEIGHT_RULES, coefficient_weights

PRED = tuple(f"pred_{c}" for c in WRENCH)
ALLOC_U = tuple(c.replace("u_", "alloc_", 1) for c in CONTROLS)
STATUS_COLUMNS = ("alloc_status", "alloc_saturated", "alloc_failed")
STATUS_CODES = {s.value: i for i, s in enumerate(Status)}
LINEARIZE = ("previous", "trim")


@dataclass(frozen=True)
class TrackingSettings:
    """The allocator of the tracking experiment: one set of weights for every model.

    Attributes
    ----------
    backend : allocation backend (``box``: exact, the default).
    weights_rule : ``fixed`` (``weights``, ``l0``, ``l1`` as given; the defaults are the
        allocation package's, W = I, 1e-4 and 1e-3, as the onboard loop uses) or
        ``coefficients`` (W, l0, l1 from the airframe at each set-up's speed,
        :mod:`tusk.tracking.weights`; :meth:`experiment` gives it, and the tracking experiment
        uses it unless told otherwise).
    l0, l1 : weights of ||u - u_trim||^2 and ||u - u_prev||^2 [N^2/deg^2] (rule ``fixed``).
    kappa, l0_rel : rule ``coefficients``: l1 = kappa lambda0, l0 = l0_rel lambda0, lambda0 the
        surfaces' mean squared control power in coefficients (1: half-way each tick).
    lb_deg, ub_deg : position limits [deg] (the reference servos: +-25 deg).
    rate_dps : rate limit [deg/s] (150 deg/s); ``inf`` for none.
    weights : wrench weights W (6,) or None for identity (rule ``fixed``).
    u_trim_deg : trim command [deg] (zeros), also the command before the first tick.
    linearize : where models that are not control-affine (the unstructured ones) are linearized:
        ``previous`` (at the previous command, a successive linearization) or ``trim``.
    """

    backend: str = "box"
    l0: float = DEFAULT_L0
    l1: float = DEFAULT_L1
    lb_deg: float = -25.0
    ub_deg: float = 25.0
    rate_dps: float = 150.0
    weights: tuple[float, ...] | None = None
    u_trim_deg: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    linearize: str = "previous"
    weights_rule: str = "fixed"
    kappa: float = DEFAULT_KAPPA
    l0_rel: float = DEFAULT_L0_REL

    def __post_init__(self) -> None:
        if self.linearize not in LINEARIZE:
            raise ConfigError("linearize", f"{self.linearize!r}; use one of {LINEARIZE}")
        if self.weights_rule not in WEIGHT_RULES:
            raise ConfigError("weights_rule", f"{self.weights_rule!r}; use one of {WEIGHT_RULES}")
        if not (self.kappa > 0 and self.l0_rel >= 0):
            raise ConfigError(
                "kappa, l0_rel",
                f"need kappa > 0 and l0_rel >= 0, got {self.kappa!r}, {self.l0_rel!r}",
            )

    @classmethod
    def experiment(cls, **changes) -> TrackingSettings:
        """The tracking experiment's allocator: the ``coefficients`` rule."""
        return cls(**{"weights_rule": "coefficients", **changes})

    @classmethod
    def unbounded(cls, **changes) -> TrackingSettings:
        """No position or rate limit (the allocator's bounds; the servos keep their own)."""
        return cls(lb_deg=-math.inf, ub_deg=math.inf, rate_dps=math.inf, **changes)

    def resolved(self, speed_mps: float | None) -> TrackingSettings:
        """The settings with W, l0, l1 as numbers at tunnel speed ``speed_mps`` [m/s] (rule
        ``coefficients``; needs the speed) or as they are (rule ``fixed``)."""
        if self.weights_rule == "fixed":
            return self
        if speed_mps is None:
            raise ConfigError(
                "speed_mps",
                "the coefficients rule scales W with the tunnel "
                "speed: call settings.resolved(speed_mps) first",
            )
        w, l0, l1 = coefficient_weights(speed_mps, kappa=self.kappa, l0_rel=self.l0_rel)
        return replace(self, weights=tuple(float(x) for x in w), l0=l0, l1=l1)

    def allocator(self, model, *, speed_mps: float | None = None) -> Allocator:
        s = self.resolved(speed_mps)
        limits = {"lb": s.lb_deg, "ub": s.ub_deg, "rate": s.rate_dps}
        return Allocator(
            model,
            backend=s.backend,
            limits=limits,
            weights=s.weights,
            l0=s.l0,
            l1=s.l1,
            u_trim=s.u_trim_deg,
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("lb_deg", "ub_deg", "rate_dps"):  # JSON has no inf
            d[k] = d[k] if math.isfinite(d[k]) else None
        return d


class _LinearizedAtPrevious:
    """A model whose ``affine_terms`` linearize at the allocator's previous command."""

    def __init__(self, model) -> None:
        self.model = model
        self.allocator = None

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        return self.model.observation_frame(pressures_pa, taps_pa, rho_kgm3)

    def affine_terms(self, o):
        return self.model.affine_terms(o, self.allocator.u_prev)


def _needs_linearization(model) -> bool:
    spec = getattr(model, "spec", None)
    return getattr(spec, "structure", "affine") != "affine"


def round_seed(setup: Run, round_index: int) -> int:
    """Tunnel seed of round ``round_index`` of ``setup`` (from its ``run_seed`` or name)."""
    base = setup.meta.get("run_seed")
    base = int(base) if base is not None else zlib.crc32(setup.name.encode())
    return int(np.random.SeedSequence([base, int(round_index)]).generate_state(1)[0])


def track_run(
    model,
    setup: Run,
    *,
    settings: TrackingSettings | None = None,
    config=None,
    seed: int = 0,
    target: WrenchTarget | None = None,
    command_filter=None,
    label: str | None = None,
    name: str | None = None,
) -> Run:
    """Run one closed-loop tracking experiment in the virtual tunnel and record it.

    Parameters
    ----------
    model : a wrench model (``observation_frame`` and ``affine_terms``, such as a
        :class:`tusk.learning.WrenchModel`), or ``"oracle"`` for the tunnel's own quasi-steady
        wrench (:class:`~tusk.tracking.oracle.TunnelOracle`).
    setup : the tracking set-up (schedule and target, see :mod:`tusk.tracking.setups`).
    settings : the allocator (default :class:`TrackingSettings`: the allocation defaults; the
        tracking experiment's is :meth:`TrackingSettings.experiment`), resolved at the set-up's
        speed (the sidecar's ``tracking.allocator`` holds the W, l0, l1 used).
    config : tunnel config (a :class:`~tusk.tunnel.TunnelConfig`, mapping, preset or path);
        default the set-up's ``effects`` metadata, else ``paper``.
    seed : tunnel seed (noise, turbulence, vortex shedding); see :func:`round_seed`.
    target : the desired wrench (default the set-up's ``target_*`` columns).
    command_filter : optional object with ``step(u_deg) -> command`` (and ``reset(u_deg)``)
        between the allocator and the servos, e.g. :class:`tusk.residuals.LagAwareCommander`.
    label, name : the model's label and the recorded run's name (defaults from both names).

    Returns
    -------
    The recorded run (one row per tick, see the module docstring).
    """
    from ..tunnel import COLUMNS, TunnelConfig, VirtualTunnel

    settings = settings or TrackingSettings()
    if config is None:
        config = setup.meta.get("effects")
    cfg = TunnelConfig.coerce(config)
    speed, rate = setup_speed_mps(setup), setup_rate_hz(setup)
    dt = 1.0 / rate
    slow = schedule(setup)
    if len(slow) < 2:
        raise DimensionError(f"tracking set-up '{setup.name}' needs at least 2 rows")
    target = target if target is not None else WrenchTarget.from_run(setup)
    tunnel = VirtualTunnel(cfg, seed=seed, speed_mps=speed, sample_rate_hz=rate)
    u_trim = np.asarray(settings.u_trim_deg, dtype=float)
    tunnel.reset(u_deg=u_trim, **_slow_kwargs(slow[0]))
    if isinstance(model, str) and model == ORACLE:
        model = TunnelOracle(tunnel)
    label = label or getattr(model, "name", type(model).__name__)
    shim = (
        _LinearizedAtPrevious(model)
        if (settings.linearize == "previous" and _needs_linearization(model))
        else model
    )
    allocator = settings.allocator(shim, speed_mps=speed)
    if shim is not model:
        shim.allocator = allocator
    controller = WrenchController(shim, allocator, target)
    if command_filter is not None and hasattr(command_filter, "reset"):
        command_filter.reset(u_trim)

    sample = tunnel.step(u_trim, **_slow_kwargs(slow[0]))
    n = len(slow) - 1
    width = len(COLUMNS)
    extra = len(TARGETS) + len(PRED) + len(ALLOC_U) + len(STATUS_COLUMNS)
    table = np.empty((n, width + extra))
    ports, taps = list(PROBE_PORTS), list(TAPS)
    y_pred = np.zeros(len(WRENCH))  # held over fallback ticks, which predict nothing
    for j in range(n):
        step = controller.step(
            sample[TIME],
            [sample[c] for c in ports],
            [sample[c] for c in taps],
            sample["air_density_kgm3"],
            dt,
        )
        command = (
            step.u_deg
            if command_filter is None
            else np.asarray(command_filter.step(step.u_deg), dtype=float)
        )
        sample = tunnel.step(command, **_slow_kwargs(slow[j + 1]))
        row = table[j]
        row[:width] = list(sample.values())
        row[width : width + 6] = step.y_des
        if np.isfinite(step.y_pred).all():
            y_pred = step.y_pred
        row[width + 6 : width + 12] = y_pred
        row[width + 12 : width + 16] = step.u_deg
        row[width + 16] = STATUS_CODES[step.status]
        row[width + 17] = float(step.saturated)
        row[width + 18] = float(step.status.startswith("fallback-"))
    names = (*COLUMNS, *TARGETS, *PRED, *ALLOC_U, *STATUS_COLUMNS)
    data = {c: np.round(table[:, i], 6) for i, c in enumerate(names)}
    data[TIME] = table[:, 0]
    meta = {k: v for k, v in setup.meta.items() if k not in ("setup", "name", "effects")}
    meta.update(
        role="tracking",
        name=name or f"{setup.name}_{label}",
        tunnel_speed_mps=speed,
        sample_rate_hz=rate,
        description=f"closed-loop force tracking of set-up '{setup.name}' with model {label}",
        setup=setup.name,
        seed=int(seed),
        effects=cfg.to_dict(),
        tracking={
            "model": label,
            "settings": settings.to_dict(),
            "allocator": settings.resolved(speed).to_dict(),
            "command_filter": None if command_filter is None else type(command_filter).__name__,
            "status_codes": STATUS_CODES,
            "status_counts": controller.status_counts,
        },
    )
    return Run(data, meta)


def _slow_kwargs(row: np.ndarray) -> dict:
    a, b, yaw, x = (float(v) for v in row)
    return {"rig_alpha_deg": a, "rig_beta_deg": b, "gust_yaw_deg": yaw, "gust_x_m": x}

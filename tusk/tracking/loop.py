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

import zlib
from dataclasses import dataclass

import numpy as np

from ..allocation import Status
from ..controller import ControllerSetup, WrenchTarget
from ..controller.step import ControlStep
from ..errors import DimensionError
from ..runs import CONTROLS, DENSITY, PROBE_PORTS, TAPS, TARGETS, TIME, WRENCH, Run
from .oracle import ORACLE, TunnelOracle
from .setups import schedule, setup_rate_hz, setup_speed_mps

PRED = tuple(f"pred_{c}" for c in WRENCH)
ALLOC_U = tuple(c.replace("u_", "alloc_", 1) for c in CONTROLS)
STATUS_COLUMNS = ("alloc_status", "alloc_saturated", "alloc_failed")
STATUS_CODES = {s.value: i for i, s in enumerate(Status)}


@dataclass
class Timing:
    """When the controller acted, per plant sample j of a run (length n each): the timing hook
    of :func:`closed_loop`.

    Attributes
    ----------
    processed : the controller stepped on sample j (in process: every sample but the last,
        whose command would act after the run; over serial: the frames the host received live).
    applied_from : the sample whose command the plant got over sample j; -1: trim.
    clock_start : the sample at which the controller's run clock starts (0; over serial, the
        first live frame the host received, later than the plant's run start when the host
        skipped the run's first frames): sample j is at run time ``(j + 1 - clock_start) / rate``.
    """

    processed: np.ndarray
    applied_from: np.ndarray
    clock_start: int = 0

    @classmethod
    def nominal(cls, n: int) -> Timing:
        """Every sample processed, each command applied over the next sample."""
        return cls(np.ones(n, dtype=bool), np.arange(n) - 1)

    def off_nominal(self) -> int:
        """Samples whose timing differs from :meth:`nominal` (skipped frames, late commands)."""
        nominal = Timing.nominal(len(self.processed))
        return int(
            (
                (self.processed != nominal.processed) | (self.applied_from != nominal.applied_from)
            ).sum()
        )


@dataclass
class Tick:
    """Sample j of a closed loop: what the plant gave and what the controller did with it."""

    row: dict  # the plant's sample (run-format columns)
    u_applied: np.ndarray  # (4,) the command the plant got over this sample [deg]
    step: ControlStep | None  # the controller's tick on this sample (None: not processed)
    u_host: np.ndarray  # (4,) the last command computed, up to this sample [deg]


def closed_loop(
    plant,
    controller,
    *,
    n_samples: int,
    rate_hz: float,
    trim_deg,
    timing: Timing | None = None,
    rho_kgm3: float | None = None,
    command_filter=None,
    wire=None,
):
    """THE closed loop, tracking's and the onboard loop's in-process reference: yields a
    :class:`Tick` per plant sample j = 0 .. n_samples - 1.

    Sample j: the plant steps with the command of sample ``timing.applied_from[j]`` (trim before
    any), ``plant(u_deg, j) -> row``; where ``timing.processed[j]`` the controller steps on the
    row's pressures at run time ``(j + 1 - timing.clock_start) / rate_hz`` (the device's sample
    clock) with ``dt``
    the time since the last processed sample; its command (through ``command_filter.step``, if
    given) is what a later sample applies. ``timing`` None is the nominal timing (every sample,
    each command over the next one). ``rho_kgm3`` None uses the row's own density. ``wire``
    (``command(u) -> u``, ``frame(p, taps) -> (p, taps)``) rounds what crosses a serial link.
    The allocator (and the filter) start from trim.
    """
    trim = np.asarray(trim_deg, dtype=float)
    timing = timing or Timing.nominal(n_samples)
    controller.allocator.reset(trim)
    if command_filter is not None:
        command_filter.reset(trim)
    sent: dict[int, np.ndarray] = {}  # sample -> the command computed from it, as sent
    ports, taps = list(PROBE_PORTS), list(TAPS)
    last_j, u_host = None, trim.copy()
    for j in range(n_samples):
        u = sent.get(int(timing.applied_from[j]), trim)
        if wire is not None:
            u = wire.command(u)
        row = plant(u, j)
        step = None
        if timing.processed[j]:
            p, tp = [row[c] for c in ports], [row[c] for c in taps]
            if wire is not None:
                p, tp = wire.frame(p, tp)
            dt = 1.0 / rate_hz if last_j is None else (j - last_j) / rate_hz
            rho = row[DENSITY] if rho_kgm3 is None else rho_kgm3
            step = controller.step((j + 1 - timing.clock_start) / rate_hz, p, tp, rho, dt)
            u_host = np.asarray(step.u_deg, dtype=float)
            sent[j] = (
                u_host
                if command_filter is None
                else np.asarray(command_filter.step(u_host), dtype=float)
            )
            last_j = j
        yield Tick(row, u, step, u_host)


def round_seed(setup: Run, round_index: int) -> int:
    """Tunnel seed of round ``round_index`` of ``setup`` (from its ``run_seed`` or name)."""
    base = setup.meta.get("run_seed")
    base = int(base) if base is not None else zlib.crc32(setup.name.encode())
    return int(np.random.SeedSequence([base, int(round_index)]).generate_state(1)[0])


def track_run(
    model,
    setup: Run,
    *,
    controller: ControllerSetup | None = None,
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
    controller : the controller set-up (default :class:`~tusk.controller.ControllerSetup`:
        box, the reference servos, the coefficients rule, the attitude target); its weights
        follow the airspeed measured each tick, starting at the set-up's speed (the sidecar's
        ``tracking.allocator`` holds the W, l0, l1 at the set-up's speed).
    config : tunnel config (a :class:`~tusk.tunnel.TunnelConfig`, mapping, preset or path);
        default the set-up's ``effects`` metadata, else ``paper``.
    seed : tunnel seed (noise, turbulence, vortex shedding); see :func:`round_seed`.
    target : the desired wrench (default the controller's target rule on the set-up:
        :meth:`ControllerSetup.target_for`).
    command_filter : optional object with ``step(u_deg) -> command`` and ``reset(u_deg)``
        between the allocator and the servos, e.g. :class:`tusk.residuals.LagAwareCommander`.
    label, name : the model's label and the recorded run's name (defaults from both names).

    Returns
    -------
    The recorded run (one row per tick, see the module docstring).
    """
    from ..tunnel import COLUMNS, TunnelConfig, VirtualTunnel

    controller = controller or ControllerSetup()
    if config is None:
        config = setup.meta.get("effects")
    cfg = TunnelConfig.coerce(config)
    speed, rate = setup_speed_mps(setup), setup_rate_hz(setup)
    slow = schedule(setup)
    if len(slow) < 2:
        raise DimensionError(f"tracking set-up '{setup.name}' needs at least 2 rows")
    target = target if target is not None else controller.target_for(setup)
    tunnel = VirtualTunnel(cfg, seed=seed, speed_mps=speed, sample_rate_hz=rate)
    u_trim = np.asarray(controller.trim_deg, dtype=float)
    tunnel.reset(u_deg=u_trim, **_slow_kwargs(slow[0]))  # the set-up's start, servos at trim
    if isinstance(model, str) and model == ORACLE:
        model = TunnelOracle(tunnel)
    label = label or model.name
    wrench_controller = controller.controller(model, target, speed_mps=speed, rate_hz=rate)
    n = len(slow) - 1
    width = len(COLUMNS)
    extra = len(TARGETS) + len(PRED) + len(ALLOC_U) + len(STATUS_COLUMNS)
    table = np.empty((n, width + extra))
    y_pred = np.zeros(len(WRENCH))  # held over fallback ticks, which predict nothing
    # sample 0 is the reset tunnel's first; row j records sample j + 1, the result of tick j
    nominal = Timing.nominal(n + 1)
    nominal.processed[n] = False  # the last sample's command would act after the run
    ticks = closed_loop(
        lambda u, j: tunnel.step(u, **_slow_kwargs(slow[j])),
        wrench_controller,
        n_samples=n + 1,
        rate_hz=rate,
        trim_deg=u_trim,
        timing=nominal,
        command_filter=command_filter,
    )
    step = next(ticks).step
    for j, tick in enumerate(ticks):
        row = table[j]
        row[:width] = list(tick.row.values())
        row[width : width + 6] = step.y_des
        if np.isfinite(step.y_pred).all():
            y_pred = step.y_pred
        row[width + 6 : width + 12] = y_pred
        row[width + 12 : width + 16] = step.u_deg
        row[width + 16] = STATUS_CODES[step.status]
        row[width + 17] = float(step.saturated)
        row[width + 18] = float(step.status.startswith("fallback-"))
        step = tick.step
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
            "controller": controller.to_dict(),
            "allocator": controller.resolved(speed, rate).to_dict(),
            "command_filter": None if command_filter is None else type(command_filter).__name__,
            "status_codes": STATUS_CODES,
            "status_counts": wrench_controller.status_counts,
        },
    )
    return Run(data, meta)


def _slow_kwargs(row: np.ndarray) -> dict:
    a, b, yaw, x = (float(v) for v in row)
    return {"rig_alpha_deg": a, "rig_beta_deg": b, "gust_yaw_deg": yaw, "gust_x_m": x}

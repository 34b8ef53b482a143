"""Campaigns: lists of runs generated in the virtual tunnel, deterministic from a seed.

The ``paper`` campaign follows the paper's design (docs/tunnel.md):

- ``cal_vVV_calm`` / ``cal_vVV_gust`` (role ``calibration``): V in {8, 10, 12} m/s, a 5 x 5 grid
  of alpha, beta in {-10, -5, 0, 5, 10} deg held with settling, flaperons at trim, the vane
  parked (``gust: false``) or moving (``gust: true``);
- ``train_NNN`` (role ``training``) at 10 m/s: every surface exercised over its range (random
  steps, multisines, chirps) while alpha, beta and the vane move;
- ``val_vVV_stage1`` / ``val_vVV_stage2`` (role ``validation``) at 7, 9, 10 and 14 m/s: Stage I
  continuous sweeps of rig and vane, Stage II rig setpoint holds with the vane active;
- ``track_vVV_stage1`` / ``track_vVV_stage2`` (role ``tracking``): set-ups for closed-loop force
  tracking, the rig and vane schedule plus the target wrench ``target_*`` (see
  :func:`tracking_target`). They hold no measurements: the tracking experiment drives the
  tunnel with them.

Each run gets its own seeds from ``SeedSequence([seed, index])``: one for its schedules and one
for the tunnel, so a run can be regenerated alone (``run_seed`` in its sidecar).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from .. import runs
from ..errors import ConfigError
from ..progress import Progress
from . import params as P
from . import schedules as sch
from .config import TunnelConfig
from .tunnel import VirtualTunnel

SAMPLE_RATE_HZ = 100.0
GRID_DEG = (-10.0, -5.0, 0.0, 5.0, 10.0)
COMMAND_AMPLITUDE_DEG = 22.0
SETTLED_DEG = 0.05
STAGE2_SETPOINTS = ((0.0, 0.0), (5.0, 3.0), (8.0, -4.0), (2.0, 6.0))
DECIMALS = {
    "pa": 3,
    "n": 5,
    "nm": 6,
    "deg": 5,
    "m": 6,
    "mps": 5,
    "kgm3": 6,
    "c": 4,
    "rpm": 1,
    "s": 6,
}


@dataclass(frozen=True)
class RunSpec:
    """What one run is: name, role, speed, kind of schedule, duration and metadata."""

    name: str
    role: str
    speed_mps: float
    kind: str  # calibration | training | stage1 | stage2
    duration_s: float
    index: int
    meta: dict = field(default_factory=dict)


def paper_specs(*, quick: bool = False, length_scale: float = 1.0) -> list[RunSpec]:
    """The runs of the ``paper`` campaign (``quick``: the same design, fewer and shorter).

    ``length_scale`` K makes every run K times longer (a calibration point is held K times
    longer, the settling time stays; below 1 the calibration grid keeps its length, so that
    every point still settles): lab-scale data of the same design, 30 is about 4 million
    samples.
    """
    if not length_scale > 0:
        raise ConfigError("length_scale", f"must be > 0, got {length_scale!r}")
    specs: list[RunSpec] = []
    cal_scale = max(length_scale, 1.0)

    def add(name, role, speed, kind, duration, **meta):
        k = cal_scale if kind == "calibration" else length_scale
        specs.append(RunSpec(name, role, speed, kind, duration * k, len(specs), meta))

    hold = 1.0 if quick else 2.0
    for v in (8, 10, 12):
        for gust in (False, True):
            add(
                f"cal_v{v:02d}_{'gust' if gust else 'calm'}",
                "calibration",
                float(v),
                "calibration",
                hold * 25,
                gust=gust,
                hold_s=hold * cal_scale,
                settle_s=0.5 if quick else 0.7,
                description=f"probe calibration grid at {v} m/s, "
                f"vane {'moving' if gust else 'parked'}",
            )
    for i in range(2 if quick else 8):
        add(
            f"train_{i:03d}",
            "training",
            10.0,
            "training",
            20.0 if quick else 60.0,
            description="force-model training: surfaces over their range, rig and vane moving",
        )
    track = (
        "force-tracking set-up, Stage {stage} at {v} m/s: rig and vane schedule and target "
        "wrench (lift steps and a 0.1 Hz sinusoid about trim, moments and side force held "
        "at trim)"
    )
    kinds = (
        (
            "val",
            "validation",
            "stage",
            8.0 if quick else 40.0,
            "validation Stage {stage} at {v} m/s",
            {},
        ),
        ("track", "tracking", "track", 10.0 if quick else 30.0, track, {"setup": True}),
    )
    for prefix, role, kind, duration, text, extra in kinds:
        for v in (7, 9, 10, 14):
            for stage in ("I", "II"):
                add(
                    f"{prefix}_v{v:02d}_stage{len(stage)}",
                    role,
                    float(v),
                    f"{kind}{len(stage)}",
                    duration,
                    stage=stage,
                    description=text.format(stage=stage, v=v),
                    **extra,
                )
    return specs


CAMPAIGNS = {"paper": paper_specs}


def run_seeds(seed: int, index: int) -> tuple[int, int]:
    """(schedule seed, tunnel seed) of run ``index`` in a campaign seeded with ``seed``."""
    a, b = np.random.SeedSequence([int(seed), int(index)]).generate_state(2)
    return int(a), int(b)


def _schedule(spec: RunSpec, rng: np.random.Generator, dt: float) -> dict[str, np.ndarray]:
    """Rig setpoints, vane and commands for one run, at the output rate."""
    n = int(round(spec.duration_s / dt))
    out: dict[str, np.ndarray] = {"u": np.zeros((n, 4)), "yaw": np.zeros(n), "stage": np.zeros(n)}
    if spec.kind == "calibration":
        points = sch.serpentine(GRID_DEG, GRID_DEG)
        setp, flag, index = sch.hold_grid(
            points, dt, hold_s=spec.meta["hold_s"], settle_s=spec.meta["settle_s"]
        )
        out.update(alpha_set=setp[:n, 0], beta_set=setp[:n, 1], settled=flag[:n], hold=index[:n])
        if spec.meta["gust"]:
            out["yaw"], out["stage"] = sch.vane_motion(rng, n, dt, yaw_deg=30.0, shedding=False)
    elif spec.kind in ("training", "stage1", "track1"):
        out["alpha_set"] = sch.smooth_random(rng, n, dt, -6.0, 12.0, corner_hz=0.08)
        out["beta_set"] = sch.smooth_random(rng, n, dt, -8.0, 8.0, corner_hz=0.06)
        out["yaw"], out["stage"] = sch.vane_motion(rng, n, dt, yaw_deg=40.0, shedding=True)
    else:  # stage2, track2: rig setpoint holds with the vane active
        per = n // (4 if spec.kind == "stage2" else 2) + 1
        order = rng.permutation(len(STAGE2_SETPOINTS))[: 4 if spec.kind == "stage2" else 2]
        setp = np.repeat(np.asarray(STAGE2_SETPOINTS)[order], per, axis=0)[:n]
        out["alpha_set"], out["beta_set"] = setp[:, 0], setp[:, 1]
        out["yaw"], out["stage"] = sch.vane_motion(rng, n, dt, yaw_deg=40.0, shedding=True)
    if spec.kind in ("training", "stage1", "stage2"):
        out["u"] = sch.control_excitation(rng, n, dt, amplitude=COMMAND_AMPLITUDE_DEG)
    out["alpha"] = sch.rig_response(out["alpha_set"], dt)
    out["beta"] = sch.rig_response(out["beta_set"], dt)
    if spec.kind == "calibration":  # settled: past the settling time and within 0.05 deg
        error = np.maximum(
            np.abs(out["alpha"] - out["alpha_set"]), np.abs(out["beta"] - out["beta_set"])
        )
        out["settled"] = out["settled"] * (error < SETTLED_DEG)
    return out


def tracking_target(
    tunnel: VirtualTunnel, t_s: np.ndarray, alpha_deg: float, beta_deg: float
) -> np.ndarray:
    """Target wrench (n, 6): trim at the mean attitude, lift steps and a slow sinusoid.

    Trim is the tunnel's own noise-free quasi-steady wrench at zero deflection at the run's mean
    attitude with the vane parked. Fz gets steps of +-6 % of q S (5 s each, in the order 0, +, 0,
    -) plus a 0.1 Hz sinusoid of half that; the other five components stay at trim.
    """
    trim_cfg = TunnelConfig.preset("ideal").updated({"gust.enabled": False})
    probe = VirtualTunnel(
        trim_cfg, speed_mps=tunnel.speed_mps, sample_rate_hz=tunnel.sample_rate_hz
    )
    probe.reset(rig_alpha_deg=alpha_deg, rig_beta_deg=beta_deg)
    A, _ = probe.true_affine_terms(aero_only=True)
    q_s = 0.5 * probe.last["rho"][0] * tunnel.speed_mps**2 * P.WING_AREA_M2
    step = 0.06 * q_s * np.array([0.0, 1.0, 0.0, -1.0])[(t_s // 5.0).astype(int) % 4]
    target = np.tile(A, (len(t_s), 1))
    target[:, 2] += -(step + 0.5 * 0.06 * q_s * np.sin(2 * np.pi * 0.1 * t_s))
    return target


def _rounded(name: str, values: np.ndarray) -> np.ndarray:
    unit = name.rsplit("_", 1)[-1]
    return np.round(values, DECIMALS.get(unit, 6))


def simulate_run(spec: RunSpec, config: TunnelConfig, seed: int) -> runs.Run:
    """Generate one run of a campaign."""
    s_seed, t_seed = run_seeds(seed, spec.index)
    dt = 1.0 / SAMPLE_RATE_HZ
    sched = _schedule(spec, np.random.default_rng(s_seed), dt)
    tunnel = VirtualTunnel(
        config, seed=t_seed, speed_mps=spec.speed_mps, sample_rate_hz=SAMPLE_RATE_HZ
    )
    meta = {
        "role": spec.role,
        "tunnel_speed_mps": spec.speed_mps,
        "sample_rate_hz": SAMPLE_RATE_HZ,
        **{k: v for k, v in spec.meta.items() if k not in ("hold_s", "settle_s")},
        "seed": int(seed),
        "run_seed": t_seed,
        "effects": config.to_dict(),
        "name": spec.name,
    }
    first = dict(
        rig_alpha_deg=sched["alpha"][0],
        rig_beta_deg=sched["beta"][0],
        gust_yaw_deg=sched["yaw"][0],
        gust_x_m=sched["stage"][0],
    )
    if spec.role == "tracking":
        n = len(sched["alpha"])
        t = (np.arange(n) + 1) * dt
        data = {
            runs.TIME: t,
            runs.TUNNEL_SPEED: np.full(n, spec.speed_mps),
            "rig_alpha_deg": sched["alpha"],
            "rig_beta_deg": sched["beta"],
            "gust_yaw_deg": sched["yaw"],
            "gust_x_m": sched["stage"],
        }
        target = tracking_target(
            tunnel, t, float(np.mean(sched["alpha"])), float(np.mean(sched["beta"]))
        )
        data.update(zip(runs.TARGETS, target.T, strict=True))
        return runs.Run({k: _rounded(k, v) for k, v in data.items()}, meta)
    tunnel.reset(u_deg=sched["u"][0], **first)
    data = tunnel.advance(sched["u"], sched["alpha"], sched["beta"], sched["yaw"], sched["stage"])
    if spec.kind == "calibration":
        data["rig_settled"] = sched["settled"]
        data["rig_alpha_set_deg"], data["rig_beta_set_deg"] = sched["alpha_set"], sched["beta_set"]
    return runs.Run({k: _rounded(k, v) for k, v in data.items()}, meta)


def _worker(args) -> runs.Run:
    spec, config_dict, seed = args
    return simulate_run(spec, TunnelConfig.from_dict(config_dict), seed)


def generate_runs(
    name: str = "paper",
    *,
    seed: int = 0,
    config=None,
    quick: bool = False,
    quiet: bool = False,
    workers: int = 1,
    executor=None,
    length_scale: float = 1.0,
) -> tuple[dict, Iterator[runs.Run]]:
    """The campaign's metadata and its runs, generated one after the other (in campaign order),
    so that a caller can write each and let it go: a lab-scale campaign (``length_scale`` 30:
    about 4 million samples) is never held whole.

    Parameters
    ----------
    name : campaign name (``paper``).
    seed : campaign seed; the same seed and config give the same data.
    config : :class:`TunnelConfig`, mapping, preset name or JSON path (None: ``paper``).
    quick : the small version (fewer, shorter runs) for tests and ``tusk demo --quick``.
    quiet : no progress display.
    workers : processes to use (1: in this process); the result does not depend on it.
    executor : a :class:`tusk.executor.Executor` to run the runs on instead (left open).
    length_scale : every run this many times longer (see :func:`paper_specs`).
    """
    if name not in CAMPAIGNS:
        raise ConfigError(
            "campaign", f"unknown campaign {name!r}; campaigns are {', '.join(CAMPAIGNS)}"
        )
    cfg = TunnelConfig.coerce(config)
    specs = CAMPAIGNS[name](quick=quick, length_scale=length_scale)
    meta = {
        "generator": "tusk.tunnel",
        "seed": int(seed),
        "quick": bool(quick),
        **({"length_scale": float(length_scale)} if length_scale != 1 else {}),
        "sample_rate_hz": SAMPLE_RATE_HZ,
        "effects": cfg.to_dict(),
    }

    def each() -> Iterator[runs.Run]:
        from ..executor import using

        with Progress(len(specs), f"tunnel {name}", quiet=quiet) as progress:
            with using(executor, workers) as pool:
                jobs = [(s, cfg.to_dict(), seed) for s in specs]
                for run in pool.map(_worker, jobs):
                    progress.update(1, run.name)
                    yield run

    return meta, each()


def simulate_campaign(name: str = "paper", **options) -> runs.Campaign:
    """Generate a campaign in the virtual tunnel, held whole; ``options`` (``seed``,
    ``config``, ``quick``, ``quiet``, ``workers``, ``executor``, ``length_scale``) as
    :func:`generate_runs`."""
    meta, each = generate_runs(name, **options)
    return runs.Campaign(name, list(each), meta)

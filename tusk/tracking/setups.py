"""Tracking set-ups: the rig and vane schedule and the target wrench a closed-loop run follows.

A set-up is a run of role ``tracking`` with ``t_s``, ``target_Fx_n .. target_Tz_nm`` and
(optionally) the rig and vane schedule ``rig_alpha_deg``, ``rig_beta_deg``, ``gust_yaw_deg``,
``gust_x_m``; a missing schedule column holds 0. The ``paper`` campaign carries eight
(``track_vVV_stage1/2``: Stage I continuous sweeps of rig and vane, Stage II two rig setpoints
held with the vane active; the default target is trim plus lift steps and a 0.1 Hz sinusoid,
see :func:`tusk.tunnel.tracking_target`). :func:`tunnel_setups` makes the same set-ups at any
speed without a campaign.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ConfigError, RunFormatError
from ..runs import GUST, RIG_ATTITUDE, TARGETS, TIME, TUNNEL_SPEED, WRENCH, Campaign, Run

SCHEDULE = (*RIG_ATTITUDE, *GUST)
STAGES = ("I", "II")


def is_setup(run: Run) -> bool:
    """True for a tracking set-up (targets, no measurements), False for a recorded run."""
    return (
        run.role == "tracking"
        and all(c in run for c in TARGETS)
        and not all(c in run for c in WRENCH)
    )


def setup_speed_mps(run: Run) -> float:
    """The set-up's tunnel speed [m/s]: metadata, else the median of its speed column."""
    if TUNNEL_SPEED in run.meta:
        return float(run.meta[TUNNEL_SPEED])
    if TUNNEL_SPEED in run:
        return float(np.median(run[TUNNEL_SPEED]))
    raise RunFormatError(
        run.path,
        f"tracking set-up '{run.name}' has no tunnel speed",
        column=TUNNEL_SPEED,
        fix=f"add '{TUNNEL_SPEED}' to its sidecar or as a column",
    )


def setup_rate_hz(run: Run) -> float:
    """The set-up's sample rate [Hz]: metadata ``sample_rate_hz``, else from its time column."""
    if "sample_rate_hz" in run.meta:
        return float(run.meta["sample_rate_hz"])
    t = run[TIME]
    if len(t) < 2:
        raise RunFormatError(run.path, f"tracking set-up '{run.name}' has fewer than 2 rows")
    return float(1.0 / np.median(np.diff(t)))


def schedule(run: Run) -> np.ndarray:
    """(n, 4) rig alpha, rig beta [deg], vane yaw [deg], vane stage position [m]; 0 if absent."""
    return np.column_stack([run[c] if c in run else np.zeros(len(run)) for c in SCHEDULE])


def truncated(run: Run, duration_s: float | None) -> Run:
    """The set-up's first ``duration_s`` seconds (all of it for None or a longer duration)."""
    if duration_s is None:
        return run
    if not duration_s > 0:
        raise ConfigError("duration_s", f"must be positive, got {duration_s!r}")
    t = run[TIME]
    keep = t - t[0] < duration_s - 1e-9
    return run if keep.all() else run.slice(keep)


def _stage_of(run: Run) -> str | None:
    stage = run.meta.get("stage")
    return None if stage is None else str(stage)


def select_setups(runs, *, stages=None, speeds_mps=None) -> list[Run]:
    """The set-ups among ``runs`` at the given stages and speeds (None: all), in order."""
    out = []
    for run in runs:
        if not is_setup(run):
            continue
        if stages is not None and _stage_of(run) not in stages:
            continue
        if speeds_mps is not None and not any(
            abs(setup_speed_mps(run) - v) < 0.05 for v in speeds_mps
        ):
            continue
        out.append(run)
    return out


def campaign_setups(campaign: Campaign, *, stages=None, speeds_mps=None) -> list[Run]:
    """The tracking set-ups of a campaign; raises naming what the campaign holds if none match."""
    found = select_setups(campaign.runs, stages=stages, speeds_mps=speeds_mps)
    if not found:
        have = [
            f"{r.name} ({setup_speed_mps(r):g} m/s, stage {_stage_of(r)})"
            for r in campaign.runs
            if is_setup(r)
        ]
        raise RunFormatError(
            campaign.root,
            f"campaign '{campaign.name}' has no tracking set-up"
            + (f" at stage(s) {list(stages)}" if stages else "")
            + (f" at {list(speeds_mps)} m/s" if speeds_mps else "")
            + f"; set-ups present: {', '.join(have) or 'none'}",
            fix="generate the paper campaign (tusk tunnel simulate) or use --speed",
        )
    return found


def tunnel_setups(
    speeds_mps, *, stages=STAGES, seed: int = 0, quick: bool = False, config=None
) -> list[Run]:
    """The paper campaign's tracking set-ups at ``speeds_mps``, generated in the tunnel.

    At the paper's speeds (7, 9, 10, 14 m/s) these are the campaign's own set-ups for ``seed``;
    at another speed the 10 m/s set-up of the stage (same schedule seeds) at that speed.
    """
    from ..tunnel import TunnelConfig, paper_specs, simulate_run

    bad = [s for s in stages if s not in STAGES]
    if bad:
        raise ConfigError("stage", f"{bad[0]!r} is not a stage; stages are I and II")
    cfg = TunnelConfig.coerce(config)
    specs = [s for s in paper_specs(quick=quick) if s.role == "tracking"]
    out = []
    for v in speeds_mps:
        v = float(v)
        for stage in stages:
            same = [s for s in specs if s.meta["stage"] == stage]
            spec = next((s for s in same if abs(s.speed_mps - v) < 1e-9), None)
            if spec is None:
                ref = next(s for s in same if s.speed_mps == 10.0)
                spec = dataclasses.replace(
                    ref, name=f"track_v{v:g}_stage{len(stage)}".replace(".", "p"), speed_mps=v
                )
            out.append(simulate_run(spec, cfg, seed))
    return out

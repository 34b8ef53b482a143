"""Tracking metrics of recorded closed-loop runs, grouped by speed and stage, and over rounds.

Per group of runs, over every tick of them:

- ``rmse``: the paper's aggregate over the 6-D wrench error measured - target,
  sqrt(mean over ticks and channels of e^2) (mixing N and N m, so Fz dominates it);
  ``rmse_per_channel``: six numbers in y order [N, N, N, N m, N m, N m].
- ``floor_rmse``, ``floor_per_channel``: the same for measured - true wrench, where the run has
  the tunnel's ``true_*`` columns: what the balance alone adds (its noise and dynamics), the
  floor no controller can get under.
- ``rmssd_deg``: root mean square of successive differences of each command (4,) [deg per
  tick], pooled over the runs (differences never span two runs); ``rmssd_mean_deg`` their mean.
- ``saturated_share``: share of ticks with a position or rate bound active (the target out of
  reach within the limits; reported as saturation, never as failure); ``failed_share``: share
  of ``fallback-*`` ticks (the allocator held a safe command).
- :func:`direction_flips_per_s`: how often each command reverses its direction, per second (a
  controller banging between rate limits reverses on a third of the ticks).
"""

from __future__ import annotations

import numpy as np

from ..learning.evaluate import speed_key
from ..runs import CONTROLS, TARGETS, WRENCH, Run
from .setups import setup_speed_mps

TRUE = tuple(f"true_{c}" for c in WRENCH)


def group_metrics(runs: list[Run]) -> dict:
    """The metrics of the module docstring over ``runs`` (recorded tracking runs)."""
    y = np.concatenate([r.matrix(WRENCH) for r in runs])
    e = y - np.concatenate([r.matrix(TARGETS) for r in runs])
    diffs = np.concatenate([np.diff(r.matrix(CONTROLS), axis=0) for r in runs])
    rmssd = np.sqrt(np.mean(diffs**2, axis=0))
    out = {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "rmse_per_channel": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "rmssd_deg": rmssd.tolist(),
        "rmssd_mean_deg": float(rmssd.mean()),
        "saturated_share": float(np.mean(np.concatenate([r["alloc_saturated"] for r in runs]))),
        "failed_share": float(np.mean(np.concatenate([r["alloc_failed"] for r in runs]))),
        "n_samples": int(len(y)),
        "runs": [r.name for r in runs],
    }
    if all(all(c in r for c in TRUE) for r in runs):
        f = y - np.concatenate([r.matrix(TRUE) for r in runs])
        out["floor_rmse"] = float(np.sqrt(np.mean(f**2)))
        out["floor_per_channel"] = np.sqrt(np.mean(f**2, axis=0)).tolist()
    return out


def tracking_metrics(runs: list[Run]) -> dict:
    """``overall`` and ``per_speed`` (keyed like evaluation: ``"10"``) with ``per_stage``."""
    groups: dict[float, list[Run]] = {}
    for r in runs:
        groups.setdefault(round(setup_speed_mps(r), 1), []).append(r)
    per_speed = {}
    for v in sorted(groups):
        g = group_metrics(groups[v])
        stages = sorted({str(r.meta["stage"]) for r in groups[v] if "stage" in r.meta})
        g["per_stage"] = {
            s: group_metrics([r for r in groups[v] if str(r.meta.get("stage")) == s])
            for s in stages
        }
        per_speed[speed_key(v)] = g
    return {"overall": group_metrics(runs), "per_speed": per_speed}


NUMERIC = (
    "rmse",
    "rmse_per_channel",
    "floor_rmse",
    "floor_per_channel",
    "rmssd_deg",
    "rmssd_mean_deg",
    "saturated_share",
    "failed_share",
)


def mean_std(values) -> dict:
    """``mean``, ``std`` (population, over rounds) and ``values`` of numbers or equal lists."""
    a = np.asarray(values, dtype=float)
    return {"mean": a.mean(axis=0).tolist(), "std": a.std(axis=0).tolist(), "values": a.tolist()}


def _summary_group(groups: list[dict]) -> dict:
    return {k: mean_std([g[k] for g in groups]) for k in NUMERIC if all(k in g for g in groups)}


def summarize_rounds(per_round: list[dict]) -> dict:
    """Mean and std over rounds of every number of :func:`tracking_metrics`."""
    out = {"overall": _summary_group([r["overall"] for r in per_round]), "per_speed": {}}
    speeds = [k for k in per_round[0]["per_speed"] if all(k in r["per_speed"] for r in per_round)]
    for v in speeds:
        groups = [r["per_speed"][v] for r in per_round]
        entry = _summary_group(groups)
        stages = set.intersection(*(set(g["per_stage"]) for g in groups))
        entry["per_stage"] = {
            s: _summary_group([g["per_stage"][s] for g in groups]) for s in sorted(stages)
        }
        out["per_speed"][v] = entry
    return out


def pick(metrics: dict, speed: str | None = None, stage: str | None = None) -> dict:
    """The group of one round's :func:`tracking_metrics` at ``speed`` (key) and ``stage``."""
    g = metrics["overall"] if speed is None else metrics["per_speed"][speed]
    return g if stage is None else g["per_stage"][stage]


def paired_reduction(
    per_round_a: list[dict],
    per_round_b: list[dict],
    key: str,
    *,
    index: int | None = None,
    speed: str | None = None,
    stage: str | None = None,
) -> dict:
    """Per round, 100 (1 - a / b) of metric ``key`` (element ``index`` of a list metric), for
    rounds run with the same seeds; mean and std over rounds. Positive: ``a`` is lower."""
    vals = []
    for ra, rb in zip(per_round_a, per_round_b, strict=True):
        a, b = pick(ra, speed, stage)[key], pick(rb, speed, stage)[key]
        if index is not None:
            a, b = a[index], b[index]
        vals.append(100.0 * (1.0 - a / b) if b > 0 else float("nan"))
    return mean_std(vals)


def balance_noise_floor(config=None) -> tuple[np.ndarray, float]:
    """The tracking-error floor the balance sets: its noise standard deviation per channel (6,)
    [N, N m] (white plus coloured share, ``balance.noise_std``; zeros with the noise off) and
    their 6-D aggregate sqrt(mean sigma^2), comparable with ``rmse``.

    No controller gets under it: the measured wrench carries this noise whatever the command.
    """
    from ..tunnel import TunnelConfig

    bal = TunnelConfig.coerce(config).balance
    sigma = np.asarray(bal.noise_std, dtype=float) if bal.noise else np.zeros(len(WRENCH))
    return sigma, float(np.sqrt(np.mean(sigma**2)))


def direction_flips_per_s(u_deg: np.ndarray, rate_hz: float, *, tol_deg: float = 1e-9) -> list:
    """Reversals of each command's direction per second: (N, 4) commands [deg] at ``rate_hz``.

    A reversal is a tick whose move has the opposite sign of the previous non-zero move (moves
    under ``tol_deg`` are holds and keep the previous direction).
    """
    du = np.diff(np.asarray(u_deg, dtype=float), axis=0)
    flips = []
    for col in du.T:
        moves = np.sign(col[np.abs(col) > tol_deg])
        flips.append(int(np.count_nonzero(moves[1:] != moves[:-1])))
    duration_s = max(len(du), 1) / float(rate_hz)
    return [f / duration_s for f in flips]

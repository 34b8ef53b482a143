"""Campaign runs as model arrays, checked, and split by run.

Rows of one run are near copies of their neighbours, so a random row split would leak the
held-out data into training. Every split here is by run; only a campaign with a single training
run falls back to holding out that run's last contiguous block.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError, RunFormatError, TuskWarning
from ..runs import CAMPAIGN_FILE, CONTROLS, TUNNEL_SPEED, WRENCH, Campaign, Run
from .observation import FlowCalibration, controls, observation, wrench

MAX_INVALID_SHARE = 0.05  # largest share of a run's samples that may lack a flow estimate


@dataclass
class RunArrays:
    """One run as model arrays.

    Attributes
    ----------
    name : the run's name.
    o : (N, n_obs) observation.
    u : (N, 4) control [deg].
    y : (N, 6) measured wrench [N, N m].
    speed_mps : the run's tunnel speed (metadata, else the median of its speed column, else the
        mean probe airspeed), rounded to 0.1 m/s; used to group evaluation.
    stage : the run's ``stage`` metadata (``"I"``, ``"II"``) or None.
    n_dropped : samples left out because the probe calibration gives no flow estimate there.
    rows : indices of the run's samples that are here (None: all, in order).
    yhat : (N, 6) the model's prediction when it needs the whole run (an augmented model's
        servo and delay fixes), else None (``predict(o, u)`` row by row).
    """

    name: str
    o: np.ndarray
    u: np.ndarray
    y: np.ndarray
    speed_mps: float
    stage: str | None = None
    n_dropped: int = 0
    rows: np.ndarray | None = None
    yhat: np.ndarray | None = None


def _campaign_path(campaign: Campaign):
    return campaign.root / CAMPAIGN_FILE if campaign.root is not None else None


def runs_with_role(campaign: Campaign, role: str, purpose: str) -> list[Run]:
    """The runs of ``role``; raises :class:`RunFormatError` that lists the roles present."""
    selected = campaign.by_role(role)
    if not selected:
        present = sorted({str(r.role) for r in campaign.runs})
        raise RunFormatError(
            _campaign_path(campaign),
            f"campaign '{campaign.name}' has no runs with role '{role}' ({purpose}); "
            f"its runs have role(s) {', '.join(present) or 'none'}",
            fix=f'mark those runs with "role": "{role}" in {CAMPAIGN_FILE} or their sidecars',
        )
    return selected


def run_speed_mps(run: Run, o: np.ndarray | None = None) -> float:
    """The tunnel speed of ``run`` [m/s], rounded to 0.1 m/s (see :class:`RunArrays`)."""
    if TUNNEL_SPEED in run.meta:
        speed = float(run.meta[TUNNEL_SPEED])
    elif TUNNEL_SPEED in run:
        speed = float(np.median(run[TUNNEL_SPEED]))
    elif o is not None:
        speed = float(np.mean(o[:, [0, 3]]))
    else:
        speed = float("nan")
    return round(speed, 1)


def run_arrays(
    run: Run,
    calibration: FlowCalibration,
    *,
    taps: bool,
    max_invalid: float = MAX_INVALID_SHARE,
    extra_inputs: tuple[str, ...] = (),
    observe=None,
) -> RunArrays:
    """One run as :class:`RunArrays` (checks the columns, names what is missing).

    Samples where the calibration gives no flow estimate (NaN: a port spread too small, a flow
    outside the calibrated range, as when a shed vortex passes a probe) are left out and
    counted in ``n_dropped``; more than ``max_invalid`` of the run raises
    :class:`CalibrationError`. ``observe``: ``run -> o`` (NaN rows for samples without a
    flow estimate) instead of the calibration, taps and extra inputs.
    """
    run.require(CONTROLS + WRENCH, "wrench model data")
    if observe is not None:  # the model's own observation (the model contract)
        o = np.asarray(observe(run), dtype=float)
    else:
        o = observation(run, calibration, taps=taps, invalid="nan", extra=tuple(extra_inputs))
    good = np.isfinite(o).all(axis=1)
    n_bad = int(len(o) - good.sum())
    if n_bad > max_invalid * len(o):
        first = int(np.flatnonzero(~good)[0]) + 1
        raise CalibrationError(
            f"run '{run.name}': the probe calibration gives no flow in {n_bad} of {len(o)} "
            f"samples ({100 * n_bad / len(o):.1f} %, more than {100 * max_invalid:g} %; first at "
            f"data row {first}); check the probe pressures, or calibrate over this flow range"
        )
    stage = run.meta.get("stage")
    return RunArrays(
        run.name,
        o[good],
        controls(run)[good],
        wrench(run)[good],
        run_speed_mps(run, o[good]),
        None if stage is None else str(stage),
        n_bad,
        None if n_bad == 0 else np.flatnonzero(good),
    )


def campaign_arrays(
    campaign: Campaign,
    calibration: FlowCalibration,
    *,
    role: str,
    taps: bool,
    purpose: str,
    extra_inputs: tuple[str, ...] = (),
    observe=None,
) -> list[RunArrays]:
    """Every run of ``role`` as :class:`RunArrays` (the observation followed by the
    ``extra_inputs`` columns); one warning sums up the samples left out."""
    out = [
        run_arrays(r, calibration, taps=taps, extra_inputs=extra_inputs, observe=observe)
        for r in runs_with_role(campaign, role, purpose)
    ]
    dropped = [r for r in out if r.n_dropped]
    if dropped:
        total = sum(r.n_dropped for r in dropped)
        rows = sum(len(r.o) + r.n_dropped for r in out)
        worst = max(dropped, key=lambda r: r.n_dropped / (len(r.o) + r.n_dropped))
        share = 100 * worst.n_dropped / (len(worst.o) + worst.n_dropped)
        warnings.warn(
            f"{purpose}: left out {total} of {rows} {role} samples ({100 * total / rows:.2f} %) "
            f"in {len(dropped)} run(s) where the probe calibration gives no flow estimate "
            f"(most in '{worst.name}': {share:.2f} %)",
            TuskWarning,
            stacklevel=2,
        )
    return out


def split_runs(n_runs: int, holdout_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of training and held-out runs: ``round(fraction * n)`` runs (at least one) held
    out, chosen by ``seed``. With one run both are ``[0]`` (the caller splits it in time)."""
    if n_runs < 1:
        raise RunFormatError(None, "no runs to split", fix="give at least one run")
    if n_runs == 1:
        return np.array([0]), np.array([0])
    n_hold = min(max(1, int(round(holdout_fraction * n_runs))), n_runs - 1)
    order = np.random.default_rng(seed).permutation(n_runs)
    return np.sort(order[n_hold:]), np.sort(order[:n_hold])


def stack(
    runs: list[RunArrays], *, stride: int = 1, rows: str = "all", fraction: float = 0.2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate (o, u, y) of ``runs``, every ``stride``-th row.

    ``rows`` selects a contiguous block of each run: ``"all"``, ``"head"`` (the first
    ``1 - fraction``) or ``"tail"`` (the last ``fraction``), for the single-run time split.
    """
    parts = []
    for r in runs:
        n = len(r.o)
        cut = int(round((1.0 - fraction) * n))
        block = {"all": slice(0, n), "head": slice(0, cut), "tail": slice(cut, n)}[rows]
        idx = np.arange(block.start, block.stop, stride)
        parts.append((r.o[idx], r.u[idx], r.y[idx]))
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def auto_stride(n_rows: int, max_rows: int) -> int:
    """The smallest stride that brings ``n_rows`` to at most ``max_rows``."""
    return max(1, int(np.ceil(n_rows / max_rows)))

"""Evaluation of a wrench model on a campaign's validation runs, grouped by speed and stage.

Metrics, per group, over every sample of its runs:

- ``rmse``: the paper's aggregate over the concatenated 6-D wrench,
  ``sqrt(mean over samples and channels of e^2)``. It mixes N and N m, so Fz dominates it.
- ``rmse_per_channel``: six numbers in y order [N, N, N, N m, N m, N m].
- ``nrmse_per_channel``: each channel's RMSE over its spread (standard deviation of the measured
  channel in the same group): 0 is perfect, 1 is no better than the group's mean.
- ``spread_per_channel``: those standard deviations, to renormalize by another yardstick.

``degradation_pct``: the change of the RMSE from the in-distribution speed (10 m/s) to the
shifted one (14 m/s) in percent, aggregate and per channel.
"""

from __future__ import annotations

import numpy as np

from ..runs import WRENCH, Campaign
from .dataset import RunArrays, campaign_arrays, runs_with_role
from .observation import FlowCalibration

REFERENCE_SPEEDS_MPS = (10.0, 14.0)


def speed_key(speed_mps: float) -> str:
    """``10.0 -> "10"``, ``9.5 -> "9.5"``: the JSON key of a speed group."""
    return "unknown" if not np.isfinite(speed_mps) else f"{speed_mps:g}"


def metrics(y: np.ndarray, y_hat: np.ndarray) -> dict:
    """RMSE aggregate and per channel, spread and normalized RMSE of (N, 6) arrays."""
    e = y_hat - y
    per = np.sqrt(np.mean(e**2, axis=0))
    spread = y.std(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrmse = np.where(spread > 0, per / spread, np.nan)
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "rmse_per_channel": per.tolist(),
        "nrmse_per_channel": nrmse.tolist(),
        "spread_per_channel": spread.tolist(),
        "n_samples": int(len(y)),
    }


def degradation(base: dict, shifted: dict) -> dict:
    """Percent change of ``rmse`` and ``rmse_per_channel`` from ``base`` to ``shifted``."""
    pct = lambda a, b: 100.0 * (b - a) / a if a > 0 else float("nan")  # noqa: E731
    return {
        "rmse": pct(base["rmse"], shifted["rmse"]),
        "rmse_per_channel": [
            pct(a, b)
            for a, b in zip(base["rmse_per_channel"], shifted["rmse_per_channel"], strict=True)
        ],
    }


def _group(runs: list[RunArrays], predictions: list[np.ndarray]) -> dict:
    y = np.concatenate([r.y for r in runs])
    out = metrics(y, np.concatenate(predictions))
    out["runs"] = [r.name for r in runs]
    return out


def evaluate_arrays(model, runs: list[RunArrays], *, reference=REFERENCE_SPEEDS_MPS) -> dict:
    """Metrics of ``model`` on runs already turned into arrays (see :func:`evaluate`)."""
    preds = [model.predict(r.o, r.u) if r.yhat is None else r.yhat for r in runs]
    speeds = sorted({r.speed_mps for r in runs}, key=lambda v: (not np.isfinite(v), v))
    per_speed = {}
    for v in speeds:
        idx = [
            i
            for i, r in enumerate(runs)
            if r.speed_mps == v or (np.isnan(v) and np.isnan(r.speed_mps))
        ]
        group = _group([runs[i] for i in idx], [preds[i] for i in idx])
        stages = sorted({runs[i].stage for i in idx if runs[i].stage is not None})
        group["per_stage"] = {
            s: _group(
                [runs[i] for i in idx if runs[i].stage == s],
                [preds[i] for i in idx if runs[i].stage == s],
            )
            for s in stages
        }
        per_speed[speed_key(v)] = group
    base, shifted = (per_speed.get(speed_key(v)) for v in reference)
    return {
        "model": model.name,
        "channels": list(WRENCH),
        "speeds_mps": [float(v) for v in speeds],
        "per_speed": per_speed,
        "overall": _group(runs, preds),
        "degradation_pct": None
        if base is None or shifted is None
        else {
            "from_mps": float(reference[0]),
            "to_mps": float(reference[1]),
            **degradation(base, shifted),
        },
    }


def evaluate(
    model,
    campaign: Campaign,
    *,
    calibration: FlowCalibration | None = None,
    role: str = "validation",
    reference=REFERENCE_SPEEDS_MPS,
) -> dict:
    """Evaluate ``model`` on the campaign's runs of ``role`` (default ``validation``).

    Parameters
    ----------
    model : a :class:`~tusk.learning.WrenchModel` (or anything with ``predict``, ``name`` and
        ``taps``).
    campaign : any campaign in the run format.
    calibration : the probe calibration; default the one the model carries.
    role : which runs to evaluate on.
    reference : (in-distribution, shifted) speeds [m/s] for ``degradation_pct``.

    Returns
    -------
    A JSON-ready dict: ``per_speed`` (keyed by :func:`speed_key`) with the metrics of the module
    docstring, ``runs`` and ``per_stage``; ``overall``; ``degradation_pct`` (None unless both
    reference speeds are present); ``speeds_mps``; ``channels``; ``model``; ``campaign``.
    """
    cal = calibration if calibration is not None else getattr(model, "calibration", None)
    purpose = f"evaluating model '{model.name}'"
    if callable(getattr(model, "run_arrays", None)):  # a model that predicts whole runs
        if calibration is not None:
            model.calibration = calibration
        runs = [model.run_arrays(r) for r in runs_with_role(campaign, role, purpose)]
    else:
        own = getattr(model, "observation", None)  # the model contract's observation
        runs = campaign_arrays(
            campaign,
            cal,
            role=role,
            taps=model.taps,
            purpose=purpose,
            observe=None if own is None else (lambda run: own(run, cal, invalid="nan")),
        )
    out = evaluate_arrays(model, runs, reference=reference)
    out["campaign"] = campaign.name
    out["role"] = role
    return out

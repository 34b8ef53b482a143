"""Error statistics of calibrated flow against truth: rms and max, angles in deg, q and V in %."""

from __future__ import annotations

import numpy as np


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def _max(e: np.ndarray) -> float:
    return float(np.max(np.abs(e))) if e.size else float("nan")


def flow_errors(
    alpha_deg,
    beta_deg,
    alpha_true_deg,
    beta_true_deg,
    *,
    q_pa=None,
    q_true_pa=None,
    speed_mps=None,
    speed_true_mps=None,
) -> dict[str, float]:
    """rms and max errors: ``alpha_rms_deg``, ``alpha_max_deg``, ``beta_*_deg``, and where given
    ``q_rms_pct``, ``q_max_pct`` (of the true q) and ``speed_rms_pct``, ``speed_max_pct``.

    Samples with a NaN estimate (flagged invalid) are left out and counted in ``n_invalid``.
    """
    pairs = {"alpha": (alpha_deg, alpha_true_deg), "beta": (beta_deg, beta_true_deg)}
    if q_pa is not None:
        pairs["q"] = (q_pa, q_true_pa)
    if speed_mps is not None:
        pairs["speed"] = (speed_mps, speed_true_mps)
    est = {k: np.asarray(v[0], dtype=float).ravel() for k, v in pairs.items()}
    ok = np.logical_and.reduce([np.isfinite(e) for e in est.values()])
    out: dict[str, float] = {"n": int(ok.sum()), "n_invalid": int((~ok).sum())}
    for name, (_, truth) in pairs.items():
        truth = np.asarray(truth, dtype=float).ravel()[ok]
        err = est[name][ok] - truth
        if name in ("q", "speed"):
            err = 100.0 * err / truth
            unit = "pct"
        else:
            unit = "deg"
        out[f"{name}_rms_{unit}"] = _rms(err)
        out[f"{name}_max_{unit}"] = _max(err)
    return out

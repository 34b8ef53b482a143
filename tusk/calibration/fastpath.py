"""The neural calibrator's single-sample path: what the onboard loop calls every tick.

The same arithmetic as :meth:`ProbeCalibrator.predict` for one sample, on scalars and small
vectors, with the constants (monomial powers, masks, inverse scales, calibrated range) computed
once per fitted calibrator.
"""

from __future__ import annotations

import numpy as np

from . import neural, polynomial
from .nn_design import OUTPUTS, POLY_SCALE

_NAN3 = (float("nan"), float("nan"), float("nan"))


def constants(cal) -> dict:
    """Constants of :func:`nn_predict_one` for fitted calibrator ``cal``, cached on it."""
    cache = getattr(cal, "_fast_cache", None)
    if cache is None:
        k = cal.params_["w_skip"].shape[1]
        degree = max(int(d) for d in cal.skip_degree_.values())
        powers = [(t - j, j) for t in range(degree + 1) for j in range(t + 1)][:k]
        mask = np.zeros((k, len(OUTPUTS)))
        for o, name in enumerate(OUTPUTS):
            mask[: polynomial.n_terms(int(cal.skip_degree_[name])), o] = 1.0
        cache = {
            "pu": np.array([a for a, _ in powers], dtype=float),
            "pv": np.array([b for _, b in powers], dtype=float),
            "mask": mask,
            "inv_std": 1.0 / cal.y_std_,
            "inv_x_std": 1.0 / cal.x_std_,
            "offset0": -cal.y_mean_ / cal.y_std_,
            "lo": cal.range_[0],
            "hi": cal.range_[1],
            "depth": int(cal.depth),
        }
        cal._fast_cache = cache
    return cache


def nn_predict_one(cal, p: np.ndarray) -> tuple[float, float, float]:
    """``(q_pa, alpha_deg, beta_deg)`` of one sample ``p`` (5,) [Pa]; NaNs when unusable."""
    p_max = p.max()
    dp = p_max - p.min()
    if not dp >= cal.min_dp_pa:
        return _NAN3
    cp = (p_max - p) / dp
    e = 0.25 * (cp[1] + cp[2] + cp[3] + cp[4]) - cp[0]
    if not e * dp >= cal.min_dp_pa:
        return _NAN3
    fast = constants(cal)
    u, v = (cp[1] - cp[2]) / (e * POLY_SCALE), (cp[3] - cp[4]) / (e * POLY_SCALE)
    if cal.out_of_range != "extrapolate":
        lo, hi = fast["lo"], fast["hi"]
        if not (lo[0] <= u <= hi[0] and lo[1] <= v <= hi[1]):
            if cal.out_of_range == "nan":
                return _NAN3
            u, v = min(max(u, lo[0]), hi[0]), min(max(v, lo[1]), hi[1])
    phi = (u ** fast["pu"] * v ** fast["pv"])[:, None] * fast["mask"]
    if cal.inputs == "cp+cs":
        cs = p_max / dp
        x = np.append(cp, cs)
        phi[:, 0] *= -e
        offset = fast["offset0"].copy()
        offset[0] += (cs - cp[0]) * fast["inv_std"][0]
    else:
        x = cp
        phi[:, 0] *= e
        offset = fast["offset0"]
    y = neural.forward_one(
        cal.params_,
        (x - cal.x_mean_) * fast["inv_x_std"],
        phi * fast["inv_std"],
        offset,
        fast["depth"],
    )
    y = y * cal.y_std_ + cal.y_mean_
    return float(y[0] * dp), float(y[1]), float(y[2])

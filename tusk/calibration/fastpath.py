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
            "stacked": neural.stack_members(cal.params_),
        }
        st = cache["stacked"]
        # the skip term folded into one (K, n_out) matrix: skip = monomials @ skip_w, its first
        # output then times the sign of the c_p input and e (what phi[:, 0] carried)
        cache["skip_w"] = mask * cache["inv_std"][None, :] * st["w_skip"]
        # the input normalization folded into the first layer: (x s + t) w0 + b0 = x (s w0) + ...
        x_shift = -np.asarray(cal.x_mean_) * cache["inv_x_std"]
        cache["w0"] = cache["inv_x_std"][:, None] * st["w0"]
        cache["b0"] = x_shift @ st["w0"] + st["b0"]
        cache["hidden"] = st["hidden"]
        cache["w_out"] = st["w_out"]
        # the three outputs end in Python floats: (h w_out + b_out + skip + offset) y_std + y_mean
        cache["out_const"] = (np.asarray(st["b_out"]).ravel() + cache["offset0"]).tolist()
        cache["y_std_list"] = np.asarray(cal.y_std_, dtype=float).ravel().tolist()
        cache["y_mean_list"] = np.asarray(cal.y_mean_, dtype=float).ravel().tolist()
        cache["inv_std0"] = float(cache["inv_std"][0])
        cal._fast_cache = cache
    return cache


def nn_predict_one(cal, p: np.ndarray) -> tuple[float, float, float]:
    """``(q_pa, alpha_deg, beta_deg)`` of one sample ``p`` (5,) [Pa]; NaNs when unusable.

    Scalars in plain Python floats (numpy's per-call overhead dominates on five numbers),
    the network in numpy.
    """
    p1, p2, p3, p4, p5 = map(float, p)
    p_max = max(p1, p2, p3, p4, p5)
    dp = p_max - min(p1, p2, p3, p4, p5)
    if not dp >= cal.min_dp_pa:
        return _NAN3
    c1, c2, c3, c4, c5 = ((p_max - v) / dp for v in (p1, p2, p3, p4, p5))
    e = 0.25 * (c2 + c3 + c4 + c5) - c1
    if not e * dp >= cal.min_dp_pa:
        return _NAN3
    fast = constants(cal)
    u, v = (c2 - c3) / (e * POLY_SCALE), (c4 - c5) / (e * POLY_SCALE)
    if cal.out_of_range != "extrapolate":
        lo, hi = fast["lo"], fast["hi"]
        if not (lo[0] <= u <= hi[0] and lo[1] <= v <= hi[1]):
            if cal.out_of_range == "nan":
                return _NAN3
            u, v = min(max(u, lo[0]), hi[0]), min(max(v, lo[1]), hi[1])
    s0, s1, s2 = ((u ** fast["pu"] * v ** fast["pv"]) @ fast["skip_w"]).tolist()  # the skip term
    k0, k1, k2 = fast["out_const"]  # b_out + offset
    if cal.inputs == "cp+cs":
        cs = p_max / dp
        x = np.array((c1, c2, c3, c4, c5, cs))
        s0 *= -e
        k0 += (cs - c1) * fast["inv_std0"]
    else:
        x = np.array((c1, c2, c3, c4, c5))
        s0 *= e
    h = np.tanh(x @ fast["w0"] + fast["b0"])
    for w, b in fast["hidden"]:
        h = np.tanh(h @ w + b)
    h0, h1, h2 = (h @ fast["w_out"]).tolist()
    (d0, d1, d2), (m0, m1, m2) = fast["y_std_list"], fast["y_mean_list"]
    return (
        ((h0 + k0 + s0) * d0 + m0) * dp,
        (h1 + k1 + s1) * d1 + m1,
        (h2 + k2 + s2) * d2 + m2,
    )


def polynomial_predict_one(cal, p: np.ndarray) -> tuple[float, float, float]:
    """The polynomial baseline's ``(q_pa, alpha_deg, beta_deg)`` of one sample ``p`` (5,)."""
    p1, p2, p3, p4, p5 = map(float, p)
    d = p1 - 0.25 * (p2 + p3 + p4 + p5)
    if not d >= cal.min_dp_pa:
        return _NAN3
    u, v = (p3 - p2) / (d * POLY_SCALE), (p5 - p4) / (d * POLY_SCALE)
    lo, hi = cal.range_
    if cal.out_of_range != "extrapolate" and not (lo[0] <= u <= hi[0] and lo[1] <= v <= hi[1]):
        if cal.out_of_range == "nan":
            return _NAN3
        u, v = min(max(u, lo[0]), hi[0]), min(max(v, lo[1]), hi[1])
    cache = getattr(cal, "_fast_cache", None)
    if cache is None:
        degree = max(int(d) for d in cal.degree_.values())
        powers = [(t - j, j) for t in range(degree + 1) for j in range(t + 1)]
        coef = np.zeros((len(powers), 3))
        for o, name in enumerate(("ct", "alpha_deg", "beta_deg")):
            coef[: len(cal.coef_[name]), o] = cal.coef_[name]
        cache = cal._fast_cache = {
            "pu": np.array([a for a, _ in powers], dtype=float),
            "pv": np.array([b for _, b in powers], dtype=float),
            "coef": coef,
        }
    ct, alpha, beta = (u ** cache["pu"] * v ** cache["pv"]) @ cache["coef"]
    return p1 - float(ct) * d, float(alpha), float(beta)

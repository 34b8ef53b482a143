"""``control-nonlinearity``: control effectiveness depends on the deflection itself.

Features, common to the six channels with coefficients per channel, all scaled by a dynamic
pressure proxy (loads scale with q): v_j^2, |v_j| v_j, v_j^3 for each surface and v_i v_j for
each pair, v = u / 20 deg. The proxy is the mean of the probes' centre ports (at small flow
angles a centre port reads about q), relative to its mean; without probe columns, the norm of
the model's B. The affine part (u times functions of o) is in the nuisance basis, so only what an
affine model cannot represent counts.

For the estimate, the effective deflection per surface is fitted through the model's B:
g_j(u) = (1 + e) u + a u|u|/20 + b u^3/400 + c u^2/20, and reported as the effectiveness at
+-20 deg relative to small deflections, g_j(+-20) / (+-20 (1 + e)).
"""

from __future__ import annotations

import numpy as np

from ..selection.nulltest import fit_coefficients
from .common import MODEL_TERM, Context, Finding, RunView, smooth

FAMILY = "control-nonlinearity"
U_REF_DEG = 20.0
CENTRE_PORTS = ("probe0_p1_pa", "probe1_p1_pa")
SURFACES = ("la", "ra", "el", "ru")


def q_proxy(view: RunView) -> np.ndarray:
    """Dynamic pressure proxy, low-passed at 1 Hz (it must not carry the sensor noise of the
    instant, which the residual carries through the model)."""
    if all(c in view.run for c in CENTRE_PORTS):
        q = np.clip(np.mean([view.run[c] for c in CENTRE_PORTS], axis=0), 0.0, None)
    else:
        q = np.linalg.norm(view.b, axis=(1, 2))
    return smooth(view.t, q, cutoff_hz=1.0)


def term_features(view: RunView, term: dict) -> tuple[np.ndarray, bool]:
    v = view.u / U_REF_DEG
    q = q_proxy(view)[:, None] / term["q_ref"]
    cols = [v**2, np.abs(v) * v, v**3]
    cols += [v[:, [i]] * v[:, [j]] for i in range(4) for j in range(i + 1, 4)]
    return q * np.hstack(cols), False


def _effectiveness(ctx: Context, r: np.ndarray) -> dict:
    """Per surface: g(+-20 deg) relative to the small-deflection slope, through B."""
    def per_run(view):
        u = view.u
        basis = [u, u * np.abs(u) / U_REF_DEG, u**3 / U_REF_DEG**2, u**2 / U_REF_DEG]
        return np.concatenate([view.b * k[:, None, :] for k in basis], axis=2)

    x = ctx.standardized(ctx.concat(per_run))
    coef = fit_coefficients(x, ctx.rs, shared=True, ridge=ctx.ridge).reshape(4, 4)
    e, a, b, c = coef
    out = {}
    for j, name in enumerate(SURFACES):
        base = 1.0 + e[j]
        out[name] = {"at_plus_20deg": float((base + a[j] + b[j] + c[j]) / base),
                     "at_minus_20deg": float((base + a[j] + b[j] - c[j]) / base)}
    return out


def test(ctx: Context, r: np.ndarray) -> Finding:
    q_ref = float(np.mean(ctx.concat(q_proxy, weighted=False))) or 1.0
    term = {"q_ref": q_ref}
    x = ctx.perp(FAMILY, lambda: ctx.concat(lambda v: term_features(v, term)[0]))
    res = ctx.shift_test(lambda g: x, 1, r, perp=True)
    coef = fit_coefficients(np.asarray(x, float), r, ridge=ctx.ridge)  # (6, 18)
    names = ([f"q*u_{s}^2" for s in SURFACES] + [f"q*|u_{s}|u_{s}" for s in SURFACES]
             + [f"q*u_{s}^3" for s in SURFACES]
             + [f"q*u_{SURFACES[i]}*u_{SURFACES[j]}" for i in range(4) for j in range(i + 1, 4)])
    weight = np.sqrt(np.mean(np.asarray(x, float) ** 2, axis=0)) * np.abs(coef).sum(axis=0)
    top = [names[i] for i in np.argsort(weight)[::-1][:3]]
    params = {"effectiveness": _effectiveness(ctx, r), "leading_terms": top,
              "fix": "add the nonlinear control terms to the model (retrain with them, or a "
                     "model that is not affine in u over the range used)"}
    return Finding(FAMILY, MODEL_TERM, res.share, res.share_per_channel, res.p_value, res.null,
                   params, ctx.fitted(x, r, perp=True), term)

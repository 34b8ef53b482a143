"""``control-nonlinearity``: control effectiveness depends on the deflection itself.

Two feature sets, the better one picked on each fold's fitting runs (the pick is in the null):
``q-poly``, common to the six channels with coefficients per channel, scaled by a dynamic
pressure proxy (loads scale with q): v_j^2, |v_j| v_j, v_j^3 for each surface and v_i v_j for
each pair, v = u / 20 deg; ``through-B``, the effective deflection bent by the same terms and
seen through the model's own control matrix: B[:, j] (v_j^2, |v_j| v_j, v_j^3, v_j v_i).
The q proxy is the mean of the probes' centre ports (at small flow angles a centre port reads
about q), relative to its mean; without probe columns, the norm of the model's B. The affine
part (u times functions of o) is in the nuisance basis, so only what an affine model cannot
represent counts.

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
    """``q-poly``: (n, 18) q-scaled monomials; ``through-B``: (n, 6, 24) B's columns times
    each surface's own nonlinear terms and its products with the others."""
    v = view.u / U_REF_DEG
    if term.get("kind", "q-poly") == "through-B":
        cols = []
        for j in range(4):
            own = (v[:, j] ** 2, np.abs(v[:, j]) * v[:, j], v[:, j] ** 3)
            cross = tuple(v[:, j] * v[:, i] for i in range(4) if i != j)
            cols += [view.b[:, :, j] * (U_REF_DEG * k)[:, None] for k in own + cross]
        return np.stack(cols, axis=2), False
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
    terms = [{"kind": "q-poly", "q_ref": q_ref}, {"kind": "through-B", "q_ref": q_ref}]

    def make(g: int) -> np.ndarray:
        return ctx.perp((FAMILY, g), lambda: ctx.standardized(
            ctx.concat(lambda v: term_features(v, terms[g])[0])))

    res = ctx.shift_test(make, len(terms), r, perp=True)
    term = terms[res.best]
    x = np.asarray(make(res.best), float)
    coef = fit_coefficients(x, r, ridge=ctx.ridge)  # (6, k)
    if term["kind"] == "q-poly":
        names = ([f"q*u_{s}^2" for s in SURFACES] + [f"q*|u_{s}|u_{s}" for s in SURFACES]
                 + [f"q*u_{s}^3" for s in SURFACES]
                 + [f"q*u_{SURFACES[i]}*u_{SURFACES[j]}" for i in range(4)
                    for j in range(i + 1, 4)])
        size = np.sqrt(np.mean(x**2, axis=0)) * np.abs(coef).sum(axis=0)
    else:
        names = [f"B_{s}*{k}" for j, s in enumerate(SURFACES)
                 for k in (f"u_{s}^2", f"|u_{s}|u_{s}", f"u_{s}^3",
                           *(f"u_{s}*u_{o}" for o in SURFACES if o != s))]
        size = np.sqrt(np.mean(x**2, axis=(0, 1))) * np.abs(coef).sum(axis=0)
    top = [names[i] for i in np.argsort(size)[::-1][:3]]
    params = {"effectiveness": _effectiveness(ctx, r), "leading_terms": top,
              "features": term["kind"],
              "fix": "add the nonlinear control terms to the model (retrain with them, or a "
                     "model that is not affine in u over the range used)"}
    return Finding(FAMILY, MODEL_TERM, res.share, res.share_per_channel, res.p_value, res.null,
                   params, ctx.fitted(x, r, perp=True), term)

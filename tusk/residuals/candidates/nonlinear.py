"""``control-nonlinearity``: control effectiveness depends on the deflection itself.

Terms (v = u / 20 deg) in two parts: *even*, v_j^2 and the products v_j v_i (control power
that differs between up and down, or depends on another surface: a symmetric surface has none
of it in lift and moments), and *odd*, |v_j| v_j and v_j^3 (control power that grows or fades
alike both ways). Each
part comes in two forms: ``q-poly``, the terms scaled by a dynamic pressure proxy (loads scale
with q), common to the channels with coefficients per channel; ``through-B``, the effective
deflection bent by the terms and seen through the model's own control matrix,
B[:, j] (terms of surface j). The best of the four sets is picked on each fold's fitting runs
(the pick is in the null). Every real surface fades at large deflection (tanh-like, about 10 %
at 20 deg): an odd finding must explain twice the materiality threshold (``ODD_FACTOR``).
Every real surface also adds profile drag that grows with the square of its deflection, even in
it, on drag and (through the flaperons' differential drag) on yaw: an even finding's share of
the Fx or Tz residual alone does not make it material (``DRAG_CHANNELS``); its aggregate share
and its share of the lift, side-force, roll and pitch residuals do.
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

from ...effects import CONTROL_NONLINEARITY
from ...runs import WRENCH
from ..selection.nulltest import fit_coefficients, fit_coefficients_runs, sum_squares
from .common import MODEL_TERM, Context, Finding, RunView, smooth

FAMILY = CONTROL_NONLINEARITY
U_REF_DEG = 20.0
CENTRE_PORTS = ("probe0_p1_pa", "probe1_p1_pa")
SURFACES = ("la", "ra", "el", "ru")


def q_proxy(view: RunView) -> np.ndarray:
    """Dynamic pressure proxy, low-passed at 1 Hz (it must not carry the sensor noise of the
    instant, which the residual carries through the model)."""
    if all(c in view.run for c in CENTRE_PORTS):
        return centre_q(view.run, view.t)
    return smooth(view.t, np.linalg.norm(view.b, axis=(1, 2)), cutoff_hz=1.0)


def centre_q(run, t: np.ndarray | None = None) -> np.ndarray:
    """The q proxy [Pa] of a run's probe centre ports (low-passed at 1 Hz when ``t`` is
    given; one frame's value otherwise)."""
    q = np.clip(np.mean([np.asarray(run[c], float) for c in CENTRE_PORTS], axis=0), 0.0, None)
    return q if t is None else smooth(t, q, cutoff_hz=1.0)


def _monomials(v: np.ndarray, part: str) -> list[tuple[str, int, np.ndarray]]:
    """(name, surface, values) of the terms of one part: ``even`` (u_j^2 and products
    u_j u_i, which a symmetric surface does not have) or ``odd`` (|u_j| u_j and u_j^3: control
    power that grows or fades alike in both directions)."""
    out = []
    for j, s in enumerate(SURFACES):
        if part == "even":
            out.append((f"u_{s}^2", j, v[:, j] ** 2))
            out += [
                (f"u_{s}*u_{o}", j, v[:, j] * v[:, i]) for i, o in enumerate(SURFACES) if i != j
            ]
        else:
            out += [(f"|u_{s}|u_{s}", j, np.abs(v[:, j]) * v[:, j]), (f"u_{s}^3", j, v[:, j] ** 3)]
    return out


def term_names(term: dict) -> list[str]:
    fake = np.zeros((1, 4))
    terms = _monomials(fake, term["part"])
    if term["kind"] == "through-B":
        return [f"B_{SURFACES[j]}*{name}" for name, j, _ in terms]
    seen = []
    for name, _, _ in terms:  # q-poly: each product once
        key = "*".join(sorted(name.split("*")))
        if key not in seen:
            seen.append(key)
    return [f"q*{k}" for k in seen]


def term_features(view: RunView, term: dict) -> tuple[np.ndarray, bool]:
    """``through-B``: (n, 6, k), B's column of each surface times that surface's terms;
    ``q-poly``: (n, k) the terms scaled by the dynamic pressure proxy, coefficients per
    channel."""
    q = q_proxy(view) if term["kind"] == "q-poly" else None
    return features(view.u, view.b, q, term), False


def features(u: np.ndarray, b: np.ndarray, q: np.ndarray | None, term: dict) -> np.ndarray:
    """The term's features from commands u (n, 4) [deg], the model's B (n, 6, 4) and the q
    proxy (n,) [Pa] (``q-poly`` only): what :func:`term_features` computes for a run, for any
    samples (the augmented model evaluates it per sample)."""
    v = u / U_REF_DEG
    terms = _monomials(v, term["part"])
    if term["kind"] == "through-B":
        return np.stack([b[:, :, j] * (U_REF_DEG * x)[:, None] for _, j, x in terms], axis=2)
    scaled_q = np.asarray(q, dtype=float)[:, None] / term["q_ref"]
    seen, cols = set(), []
    for name, _, x in terms:
        key = "*".join(sorted(name.split("*")))
        if key not in seen:
            seen.add(key)
            cols.append(x)
    return scaled_q * np.column_stack(cols)


def _effectiveness(ctx: Context, r: np.ndarray) -> dict:
    """Per surface: g(+-20 deg) relative to the small-deflection slope, through B."""

    def per_run(view):
        u = view.u
        basis = [u, u * np.abs(u) / U_REF_DEG, u**3 / U_REF_DEG**2, u**2 / U_REF_DEG]
        return np.concatenate([view.b * k[:, None, :] for k in basis], axis=2)

    # (N, 6, 16) features: their moments summed run by run, never the whole float64 matrix
    coef = fit_coefficients_runs(
        lambda i: ctx.run_part(per_run, i),
        ctx.analysis.bounds,
        ctx.rs,
        shared=True,
        ridge=ctx.ridge,
    ).reshape(4, 4)
    e, a, b, c = coef
    out = {}
    for j, name in enumerate(SURFACES):
        base = 1.0 + e[j]
        out[name] = {
            "at_plus_20deg": float((base + a[j] + b[j] + c[j]) / base),
            "at_minus_20deg": float((base + a[j] + b[j] - c[j]) / base),
        }
    return out


# An odd finding (control power changing alike up and down) must explain this many times the
# materiality threshold: every real surface fades at large deflection (tanh-like, about 10 % at
# 20 deg), which an affine model misses; on clean tunnel data that alone explained up to 11 % of
# the residual, and the fitted size of the fading is too noisy to tell it from more (up to 18 %
# at 20 deg on clean data)
ODD_FACTOR = 2.0
# An even finding's share of these channels alone does not make it material: the surfaces' own
# deflection drag (Delta C_D ~ delta^2) is there on every airframe; on clean tunnel data it
# explained up to 28.6 % of Fx's residual and 11 % of Tz's (5-7 % of the aggregate)
DRAG_CHANNELS = (WRENCH.index("Fx_n"), WRENCH.index("Tz_nm"))


def test(ctx: Context, r: np.ndarray) -> Finding:
    q_ref = float(np.mean(ctx.concat(q_proxy, weighted=False))) or 1.0
    terms = [
        {"kind": kind, "part": part, "q_ref": q_ref}
        for part in ("even", "odd")
        for kind in ("q-poly", "through-B")
    ]

    def make(g: int) -> np.ndarray:  # built and freed of the nuisance run by run
        return ctx.perp_runs(
            (FAMILY, g), lambda i: ctx.run_part(lambda v: term_features(v, terms[g])[0], i)
        )

    res = ctx.shift_test(make, len(terms), r, perp=True)
    term = terms[res.best]
    x = make(res.best)  # float32, taken to float64 a block of rows at a time
    coef = fit_coefficients(x, r, ridge=ctx.ridge)  # (6, k)
    axes = (0,) if term["kind"] == "q-poly" else (0, 1)
    rms = np.sqrt(sum_squares(x, axes) / (x.size / x.shape[-1]))
    size = rms * np.abs(coef).sum(axis=0)
    names = term_names(term)
    top = [names[i] for i in np.argsort(size)[::-1][:3]]
    eff = _effectiveness(ctx, r)
    params = {
        "effectiveness": eff,
        "leading_terms": top,
        "features": term["kind"],
        "part": term["part"],
        "fix": "--augment: the fitted terms in u are added to the model (onboard too, "
        "linearized at the previous command); or retrain a model not affine in u",
    }
    finding = Finding.of_shift(FAMILY, MODEL_TERM, res, params, ctx.fitted(x, r, perp=True), term)
    if term["part"] == "odd":
        finding.min_share_factor = ODD_FACTOR
    else:
        finding.immaterial_channels = DRAG_CHANNELS
    return finding

"""``control-nonlinearity``: control effectiveness depends on the deflection itself.

Terms (v = u / 20 deg) in two parts: *even*, v_j^2 and the products v_j v_i (control power
that differs between up and down, or depends on another surface: a symmetric surface has none
of it in lift and moments), and *odd*, |v_j| v_j and v_j^3 (control power that grows or fades
alike both ways). Each
part comes in two forms: ``q-poly``, the terms scaled by a dynamic pressure proxy (loads scale
with q), common to the channels with coefficients per channel; ``through-B``, the effective
deflection bent by the terms and seen through the model's own control matrix,
B[:, j] (terms of surface j). The best of the four sets is picked on each fold's fitting runs
(the pick is in the null). Every real surface fades at large deflection, alike up and down
(tanh-like, about 10 % at 20 deg), which a model affine in u cannot hold: an odd finding whose
effectiveness at 20 deg is within that ordinary fading (``ORDINARY_FADING``) is set aside and
the even part tested on its own.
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


# The ordinary fading of a surface: the effectiveness at 20 deg (relative to small
# deflections, the odd part: the mean of +20 and -20 deg, median over the surfaces) that every
# real control surface has. A plain flap's control power is nearly linear to about 10-15 deg and
# fades beyond as the flow separates on the deflected flap; the virtual tunnel's surfaces follow
# s tanh(d / s) with s = 35 deg (0.90 at 20 deg, 0.86 at 25 deg). A model affine in u cannot
# hold that fading, so it is always in the residual of a well-fitted model (on clean tunnel data
# it explained 15-22 % of the residual of Fy, Ty or Tz, estimated at 0.90-0.94); an odd finding
# is an effect when the surfaces keep less than 85 % of their control power at 20 deg or gain
# any: a fading larger than ordinary (a stalled or damaged surface), or control power growing
ORDINARY_FADING = (0.85, 1.0)
# An even finding's share of these channels alone does not make it material: the surfaces' own
# deflection drag (Delta C_D ~ delta^2) is there on every airframe; on clean tunnel data it
# explained up to 28.6 % of Fx's residual and 11 % of Tz's (5-7 % of the aggregate)
DRAG_CHANNELS = (WRENCH.index("Fx_n"), WRENCH.index("Tz_nm"))


def test(ctx: Context, r: np.ndarray) -> Finding:
    """The best of the four term sets (the pick in the null). When that is the odd part and
    its estimate is the surfaces' ordinary fading, the even part is tested on its own (the pick
    of its two sets in the null), so that the fading does not hide an asymmetry or an
    interaction; the set-aside fading is named in ``parameters["set_aside"]``."""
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

    eff = _effectiveness(ctx, r)
    fading = odd_effectiveness(eff)
    finding = _finding(ctx, r, terms, make, list(range(len(terms))), eff)
    lo, hi = ORDINARY_FADING
    if finding.parameters["part"] == "odd" and lo <= fading <= hi:
        odd_share, odd_p = finding.share, finding.p_value
        finding = _finding(
            ctx, r, terms, make, [g for g, t in enumerate(terms) if t["part"] == "even"], eff
        )
        finding.parameters["set_aside"] = (
            f"the odd part (held-out share {100 * odd_share:.1f} %, p {odd_p:.3g}) is the "
            f"surfaces' ordinary fading: {fading:.2f} of their small-deflection control power "
            "at 20 deg (median), "
            f"within {lo:g}-{hi:g}, which every surface has and a model affine in u cannot hold "
            "(--augment would add it); the even part is tested on its own"
        )
        finding.parameters["set_aside_share"] = odd_share
    finding.parameters["odd_effectiveness_at_20deg"] = fading
    return finding


def _finding(
    ctx: Context, r: np.ndarray, terms: list, make, sets: list[int], eff: dict
) -> Finding:
    """The shift test over the term ``sets`` (indices into ``terms``) and its finding."""
    res = ctx.shift_test(lambda i: make(sets[i]), len(sets), r, perp=True)
    term = terms[sets[res.best]]
    x = make(sets[res.best])  # float32, taken to float64 a block of rows at a time
    coef = fit_coefficients(x, r, ridge=ctx.ridge)  # (6, k)
    axes = (0,) if term["kind"] == "q-poly" else (0, 1)
    rms = np.sqrt(sum_squares(x, axes) / (x.size / x.shape[-1]))
    size = rms * np.abs(coef).sum(axis=0)
    names = term_names(term)
    top = [names[i] for i in np.argsort(size)[::-1][:3]]
    params = {
        "effectiveness": eff,
        "leading_terms": top,
        "features": term["kind"],
        "part": term["part"],
        "fix": "--augment: the fitted terms in u are added to the model (onboard too, "
        "linearized at the previous command); or retrain a model not affine in u",
    }
    finding = Finding.of_shift(FAMILY, MODEL_TERM, res, params, ctx.fitted(x, r, perp=True), term)
    if term["part"] == "even":
        finding.immaterial_channels = DRAG_CHANNELS
    return finding


def odd_effectiveness(effectiveness: dict) -> float:
    """The odd part of the effectiveness at 20 deg (the mean of +20 and -20 deg, where the even
    part cancels), median over the surfaces: 1 is linear, below 1 fading."""
    return float(
        np.median([(v["at_plus_20deg"] + v["at_minus_20deg"]) / 2 for v in effectiveness.values()])
    )

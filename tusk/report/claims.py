"""The paper's claims, checked against the numbers the virtual tunnel gave.

Each check pairs the models seed by seed (estimation) or round by round (tracking: same tunnel
seeds, model seed = round), so what is compared is one difference per seed. The verdict is
computed, never written by hand:

- ``holds``: the difference has the paper's sign in every seed and its mean is within the
  paper's range widened by half on each side (``[0.5 lo, 1.5 hi]``);
- ``holds in direction only``: the sign agrees in every seed, the size does not;
- ``reversed``: the opposite sign in every seed;
- ``mixed``: the sign changes between seeds (not resolved with this many seeds).

A claim without a number in the paper (smoother inputs) is judged on the sign alone.
"""

from __future__ import annotations

import numpy as np

from ..learning.comparison import IN_DISTRIBUTION_MPS
from ..learning.evaluate import speed_key
from ..tracking import paired_reduction

SHIFTED_MPS = 14.0
FZ = 2
SIZE_BAND = (0.5, 1.5)
PAPER_TRACKING = (("affine", "Affine", 27.0), ("unstructured", "Unstructured", 34.0))  # Fz, 14 m/s


def _sign(values) -> str:
    v = np.asarray(values, dtype=float)
    if np.all(v > 0):
        return "consistent"
    if np.all(v < 0):
        return "reversed"
    return "mixed"


def verdict(values, paper_range=None) -> str:
    """The verdict (module docstring) of per-seed differences against the paper's range."""
    sign = _sign(values)
    if sign != "consistent":
        return sign
    if paper_range is None:
        return "holds"
    lo, hi = paper_range
    mean = float(np.mean(values))
    return "holds" if SIZE_BAND[0] * lo <= mean <= SIZE_BAND[1] * hi else "holds in direction only"


def _claim(cid, claim, paper, values, unit, text, paper_range=None, **numbers) -> dict:
    v = np.asarray(values, dtype=float)
    if len(v) == 1:  # one seed: no spread to show
        text = text.replace(" ± {std:.1f}", "")
    return {
        "id": cid,
        "claim": claim,
        "paper": paper,
        "tunnel": text.format(mean=v.mean(), std=v.std(), n=len(v), unit=unit, **numbers),
        "values": v.tolist(),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "verdict": verdict(v, paper_range),
        **{k: float(x) for k, x in numbers.items()},
    }


def _per_seed(comparison: dict, model: str, *path) -> list[float]:
    out = []
    for s in comparison["models"][model]["per_seed"]:
        x = s
        for p in path:
            x = x[p]
        out.append(float(x))
    return out


def estimation_claims(comparison: dict) -> list[dict]:
    """Wing taps, robustness to the speed shift and the B balance (the estimation claims)."""
    claims = []
    key = speed_key(IN_DISTRIBUTION_MPS)
    taps = comparison.get("tap_reduction_pct", {})
    for pair, name in (
        ("affine_vs_affine-nows", "Affine"),
        ("unstructured_vs_unstructured-nows", "Unstructured"),
    ):
        if pair in taps:
            claims.append(
                _claim(
                    f"taps-{name.lower()}",
                    f"wing taps cut the estimation error ({name})",
                    "25-30 % lower 6-D RMSE",
                    taps[pair]["rmse"]["values"],
                    "%",
                    "{mean:.1f} ± {std:.1f} {unit} lower 6-D RMSE at " + key + " m/s (n = {n})",
                    (25.0, 30.0),
                )
            )
    models = comparison["models"]
    if {"affine-sym", "unstructured"} <= set(models):
        path = ("evaluation", "degradation_pct", "rmse")
        try:
            sym, uns = (
                _per_seed(comparison, "affine-sym", *path),
                _per_seed(comparison, "unstructured", *path),
            )
        except (KeyError, TypeError):  # a speed missing: no degradation
            sym = uns = None
        if sym is not None:
            gap = np.subtract(uns, sym)
            c = _claim(
                "speed-shift",
                "Affine Sym degrades less than Unstructured from 10 to 14 m/s",
                "+12 % vs +44 % 6-D RMSE",
                gap,
                "points",
                "Affine Sym {sym:+.1f} %, Unstructured {uns:+.1f} % (gap {mean:.1f} ± {std:.1f} "
                "{unit}, n = {n})",
                (32.0, 32.0),
                sym=np.mean(sym),
                uns=np.mean(uns),
            )
            claims.append(c)
    if {"affine-sym", "affine"} <= set(models):
        sym = np.abs(np.log(_per_seed(comparison, "affine-sym", "b_10", "ratio_fz")))
        aff = np.abs(np.log(_per_seed(comparison, "affine", "b_10", "ratio_fz")))
        claims.append(
            _claim(
                "b-balance",
                "the symmetry prior restores a balanced B (abs(B_Fz,la) / abs(B_Fz,ra))",
                "3.8 without the prior, about 1 with it",
                aff - sym,
                "",
                "ratio {r_sym:.2f} with the prior, {r_aff:.2f} without (n = {n}; verdict on "
                "abs(log ratio) without minus with)",
                r_sym=np.mean(np.exp(sym)),
                r_aff=np.mean(np.exp(aff)),
            )
        )
    return claims


def tracking_claims(tracking: dict) -> list[dict]:
    """Fz tracking at 14 m/s against Affine and Unstructured, and the smoothness of the inputs."""
    models = tracking["models"]
    if "affine-sym" not in models:
        return []
    sym = models["affine-sym"]["per_round"]
    key = speed_key(SHIFTED_MPS)
    claims = []
    at14 = all(key in r["per_speed"] for m in models.values() for r in m["per_round"])
    for other, label, paper in PAPER_TRACKING:
        if other not in models:
            continue
        if at14:
            red = paired_reduction(
                sym, models[other]["per_round"], "rmse_per_channel", index=FZ, speed=key
            )
            claims.append(
                _claim(
                    f"tracking-{other}",
                    f"Fz tracking error at 14 m/s lower than {label}",
                    f"{paper:.0f} % lower Fz RMSE",
                    red["values"],
                    "%",
                    "{mean:.1f} ± {std:.1f} {unit} lower Fz RMSE (n = {n} rounds)",
                    (paper, paper),
                )
            )
        smooth = paired_reduction(sym, models[other]["per_round"], "rmssd_mean_deg")
        claims.append(
            _claim(
                f"rmssd-{other}",
                f"smoother inputs than {label} (lower mean RMSSD)",
                "lower RMSSD",
                smooth["values"],
                "%",
                "{mean:.1f} ± {std:.1f} {unit} lower mean RMSSD, all speeds (n = {n} rounds)",
            )
        )
    return claims


def _fmt_range(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.2f}" if abs(hi - lo) < 5e-3 else f"{lo:.2f}-{hi:.2f}"


def context_notes(comparison: dict, tracking: dict) -> list[str]:
    """Computed notes that put the claims in context (what else the same numbers show)."""
    notes = []
    base, shifted = speed_key(IN_DISTRIBUTION_MPS), speed_key(SHIFTED_MPS)
    deg = [
        m["summary"]["degradation_pct"]["rmse"]["mean"]
        for m in comparison["models"].values()
        if m["summary"]["degradation_pct"] is not None
    ]
    if deg:
        q_ratio = (SHIFTED_MPS / IN_DISTRIBUTION_MPS) ** 2
        notes.append(
            f"Every model's 6-D estimation error changes by {min(deg):+.0f} to {max(deg):+.0f} % "
            f"from {base} to {shifted} m/s, where the dynamic pressure is {q_ratio:.2f} times "
            "the training speed's"
            + (
                "; every model extrapolates poorly there, so the tracking claims at 14 m/s "
                "compare degrees of extrapolation error."
                if min(deg) > 100
                else "."
            )
        )
    models = tracking["models"]
    learned = {n: m for n, m in models.items() if n != "oracle"}

    def fz(m, key):
        g = m["summary"]["per_speed"].get(key)
        return None if g is None else g["rmse_per_channel"]["mean"][FZ]

    if "oracle" in models and learned and fz(models["oracle"], shifted) is not None:
        at14 = [fz(m, shifted) for m in learned.values()]
        oracle14 = fz(models["oracle"], shifted)
        notes.append(
            f"At {shifted} m/s the oracle (the tunnel's own quasi-steady A, B with the same "
            f"allocator) tracks Fz to {oracle14:.2f} N RMSE, the learned models to "
            f"{_fmt_range(at14)} N"
            + (
                ": most of their tracking error there is model error, not the loop's."
                if oracle14 < 0.5 * min(at14)
                else "."
            )
        )
    if "affine-sym" in models:
        sym = models["affine-sym"]["per_round"]
        for other in ("affine", "unstructured"):
            if other in models and all(base in r["per_speed"] for r in sym):
                red = paired_reduction(
                    sym, models[other]["per_round"], "rmse_per_channel", index=FZ, speed=base
                )
                notes.append(
                    f"In distribution ({base} m/s) Affine Sym's Fz tracking RMSE is "
                    f"{red['mean']:.1f} ± {red['std']:.1f} % lower than {other.capitalize()}'s "
                    "(negative: higher)."
                )
    if "oracle" in models and learned:
        r_or = models["oracle"]["summary"]["overall"]["rmssd_mean_deg"]["mean"]
        r_l = [m["summary"]["overall"]["rmssd_mean_deg"]["mean"] for m in learned.values()]
        sat = [m["summary"]["overall"]["saturated_share"]["mean"] for m in learned.values()]
        notes.append(
            f"Mean RMSSD: {_fmt_range(r_l)} deg per tick for the learned models, "
            f"{r_or:.2f} for the oracle with the same allocator; the learned models have a "
            f"bound active in {100 * min(sat):.0f}-{100 * max(sat):.0f} % of the ticks."
        )
    return notes

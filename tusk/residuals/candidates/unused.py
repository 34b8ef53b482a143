"""``unused-channel``: a logged column the model does not read explains the residual.

Candidates: every column present in all runs except the model's inputs, time, the wrench, the
tracking targets (set points, not measurements), columns that hold simulator truth
(``applied_*``, ``true_*``, ``truth_*``) or what a tracking loop derives from the model
(``pred_*``, ``alloc_*``), and columns the user excludes. Features per column:
z and z^2 (z standardized), coefficients per channel. The nuisance basis (what the model's own
inputs explain) is removed from the features too, so a column that repeats what o says (a
tunnel speed beside the probe airspeed, a rig angle beside the probe angle) adds nothing; per-run
means are in that basis, so a column constant within each run cannot be tested (say so).
The best column is picked on each fold's fitting runs, and the pick is part of the null.
"""

from __future__ import annotations

import numpy as np

from ...effects import UNUSED_CHANNEL
from ...runs import RIG_ATTITUDE, TARGETS, TIME, TUNNEL_SPEED, WRENCH
from ..selection.nulltest import fit_coefficients
from .common import MODEL_TERM, Context, Finding, RunView, not_applicable

FAMILY = UNUSED_CHANNEL
# simulator truth, and what a tracking loop derives from the model (its prediction, the
# allocator's own deflection and status): none of it is an independent measurement
TRUTH_PREFIXES = ("applied_", "true_", "truth_", "pred_", "alloc_")
# The run format's references of the flow state the probes measure (calibration truth): they
# carry the same information as o without its sensor noise, so they would "explain" the noise
# the model inherits from its sensors. Tested only when asked for (``include``).
REFERENCE_COLUMNS = (RIG_ATTITUDE[0], RIG_ATTITUDE[1], TUNNEL_SPEED)


def candidate_columns(ctx: Context) -> list[str]:
    skip = {
        TIME,
        *WRENCH,
        *TARGETS,
        *ctx.model.input_columns,
        *ctx.exclude_columns,
        *(c for c in REFERENCE_COLUMNS if c not in ctx.include_columns),
    }
    common = [c for c in ctx.views[0].run.columns if all(c in v.run for v in ctx.views)]
    out = []
    for c in common:
        if c in skip or c.startswith(TRUTH_PREFIXES):
            continue
        within = np.concatenate([v.run[c] - v.run[c].mean() for v in ctx.views])
        if within.std() > 1e-9 * (np.abs(within).max() + np.abs(ctx.data.column(c)).max()):
            out.append(c)
    return out


def term_features(view: RunView, term: dict) -> tuple[np.ndarray, bool]:
    z = (view.run[term["column"]] - term["center"]) / term["scale"]
    return np.column_stack([z, z**2 - 1.0]), False


def test(ctx: Context, r: np.ndarray) -> Finding:
    cols = candidate_columns(ctx)
    if not cols:
        return not_applicable(
            FAMILY, MODEL_TERM, "no logged column beyond the model's inputs", len(r)
        )
    terms = []
    for c in cols:
        z = ctx.data.column(c)
        terms.append({"column": c, "center": float(z.mean()), "scale": float(z.std() or 1.0)})

    def make(g: int) -> np.ndarray:
        t = terms[g]
        return ctx.perp(
            (FAMILY, t["column"]), lambda: ctx.concat(lambda v: term_features(v, t)[0])
        )

    res = ctx.shift_test(make, len(terms), r, perp=True)
    term = terms[res.best]
    x = make(res.best)
    coef = fit_coefficients(x, r, ridge=ctx.ridge) * ctx.data.scale[:, None]
    params = {
        "column": term["column"],
        "columns_tested": cols,
        "coefficients": {
            "per_unit": (coef[:, 0] / term["scale"]).tolist(),
            "per_unit_squared": (coef[:, 1] / term["scale"] ** 2).tolist(),
        },
        "held_out_share_per_column": dict(zip(cols, res.grid_share.tolist(), strict=True)),
        "fix": f"--augment adds its terms; better, retrain with it: tusk train --inputs "
        f"+{term['column']} (onboard the frame must then carry it)",
    }
    return Finding.of_shift(FAMILY, MODEL_TERM, res, params, ctx.fitted(x, r, perp=True), term)

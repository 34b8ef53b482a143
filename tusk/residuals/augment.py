"""Add the effects: the base model plus each effect's term or fix, and the errors before and
after on held-out data.

Every sample of the diagnosis runs is used, and every correction is fitted on data other than
the data it is scored on: model terms (actuator, sensor, control nonlinearity, unused channel)
are fitted on the other folds' runs; per-run nuisances (drift: a re-tare and trend per run,
periodic: a sinusoid per run) on the other half of the run's blocks; the measurement-delay fix
is the wrench compared at t + d (samples within |d| of a run's ends are left out of both errors).
The RMSE is in physical units: per channel, and the 6-D aggregate over all channels (which mixes
N and N m, as the paper's aggregate does).

:func:`augmented_model` gives the base model with the fixes applied
(:class:`~tusk.residuals.augmented.AugmentedModel`, a wrench model itself).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runs import WRENCH
from .augmented import AugmentedModel, data_record
from .candidates import actuator, delay, drift, nonlinear, periodic, sensor, unused
from .candidates.common import RunView
from .selection.blocks import block_fitted
from .selection.nulltest import apply_coefficients, fit_coefficients, out_of_fold
from .threads import single_blas_thread

KIND = "tusk-augmented-model"
MODEL_TERMS = {
    actuator.FAMILY: actuator.term_features,
    sensor.FAMILY: sensor.term_features,
    nonlinear.FAMILY: nonlinear.term_features,
    unused.FAMILY: unused.term_features,
}
PER_RUN = (drift.FAMILY, periodic.FAMILY)


def rmse(r: np.ndarray) -> dict:
    """{'aggregate', 'per_channel', 'channels'} of a residual (N, 6) [N, N m]."""
    return {
        "aggregate": float(np.sqrt(np.mean(r**2))),
        "per_channel": np.sqrt(np.mean(r**2, axis=0)).tolist(),
        "channels": list(WRENCH),
    }


def term_design(family: str, term: dict, views: list[RunView], scale: np.ndarray):
    """Features of a model term on every sample, standardized like the residual."""
    parts, shared = [], False
    for v in views:
        x, shared = MODEL_TERMS[family](v, term)
        parts.append(x)
    x = np.concatenate(parts)
    return (x / scale[:, None] if x.ndim == 3 else x), shared


def per_run_basis(family: str, term: dict, t: np.ndarray, design):
    """Basis of a per-run fix on each segment: a re-tare and trend, or a sinusoid."""
    if family == drift.FAMILY:

        def basis(s, idx):
            sl = design.segment(s)
            tt = t[sl]
            full = np.column_stack([np.ones(len(tt)), drift.legendre_basis(tt, term["order"])])
            return full[idx - sl.start]

        return basis
    return periodic.sinusoid_basis(t, term["frequency_hz"])


@dataclass
class BeforeAfter:
    """Held-out errors of the base model and of the model with the effects added."""

    rmse_before: dict
    rmse_after: dict
    steps: list[dict]  # after each effect in turn: {"family", "rmse"}
    residual_before: np.ndarray  # (N, 6) [N, N m]
    residual_after: np.ndarray
    valid: np.ndarray  # (N,) samples the errors are taken over


def before_after(diagnosis) -> BeforeAfter:
    """Apply the diagnosis' effects in order and score them on held-out data."""
    with single_blas_thread():
        return effects_before_after(diagnosis.context, diagnosis.effects)


def effects_before_after(ctx, effects) -> BeforeAfter:
    """:func:`before_after` for a list of effects (the diagnosis checks each candidate with it:
    an effect that raises the held-out error is not claimed)."""
    data, design = ctx.data, ctx.design_full
    scale = data.scale
    valid = np.ones(len(data.t), bool)
    y = data.y
    for e in effects:
        if e.family == delay.FAMILY:
            d = e.finding.term["delay_s"]
            y = delay.shifted_wrench(data, d)
            valid &= delay.edge_mask(data, abs(d) + 2 * data.dt(0))
    r = (y - data.yhat) / scale
    w = ctx.full_weight()  # the diagnosis' run weights: fits weigh every run alike
    steps = []
    for e in effects:
        fam, term = e.family, e.finding.term
        if fam in MODEL_TERMS:
            x, shared = term_design(fam, term, ctx.views, scale)
            xw = x * w.reshape((-1,) + (1,) * (x.ndim - 1))
            r = (
                r
                - out_of_fold(xw, r * w[:, None], design, shared=shared, ridge=ctx.ridge)
                / w[:, None]
            )
        elif fam in PER_RUN:
            r = r - block_fitted(per_run_basis(fam, term, data.t, design), r, design)
        steps.append({"family": fam, "rmse": rmse((r * scale)[valid])})
    before = data.r
    return BeforeAfter(
        rmse(before[valid]), rmse((r * scale)[valid]), steps, before, r * scale, valid
    )


def augmented_model(
    diagnosis, *, base_path: str | None = None, data_name: str = ""
) -> AugmentedModel:
    """The diagnosed model with the effects' fixes: the model terms fitted on all diagnosis runs
    (after the fixes), in selection order (:class:`~tusk.residuals.augmented.AugmentedModel`).
    ``base_path``: the base model's file, recorded with its SHA-256 (else the base is written
    next to the augmented model when it is saved); ``data_name``: the data's name."""
    ctx = diagnosis.context
    data = ctx.data
    shift = 0.0
    y = data.y
    for e in diagnosis.effects:
        if e.family == delay.FAMILY:
            shift = float(e.finding.term["delay_s"])
            y = delay.shifted_wrench(data, shift)
    r = (y - data.yhat) / data.scale
    keep = delay.edge_mask(data, abs(shift) + 2 * data.dt(0)) if shift else None
    w = ctx.full_weight()
    terms, per_run = [], []
    for e in diagnosis.effects:
        fam, term = e.family, e.finding.term
        if fam in MODEL_TERMS:
            x, shared = term_design(fam, term, ctx.views, data.scale)
            xw = x * w.reshape((-1,) + (1,) * (x.ndim - 1))
            coef = fit_coefficients(xw, r * w[:, None], keep, shared=shared, ridge=ctx.ridge)
            r = r - apply_coefficients(x, coef)
            terms.append({"family": fam, "term": term, "coef": coef, "shared": shared})
        elif fam in PER_RUN:
            per_run.append({"family": fam, "term": term})
    return AugmentedModel(
        ctx.model,
        terms,
        data.scale.copy(),
        shift,
        per_run,
        base_path=base_path,
        data=data_record(data, data_name),
    )

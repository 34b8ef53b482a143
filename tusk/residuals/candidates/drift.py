"""``drift``: a slow trend with time within each run (balance tare drift, thermal drift).

Basis per segment: Legendre polynomials P1..P3 of the time scaled to [-1, 1] (no constant: the
per-run mean is in the nuisance basis), with coefficients per run and channel. Scored by
even/odd block cross-fitting within the run; null: the residual circularly shifted within each
run against the basis (:mod:`tusk.residuals.selection.blocks`), which keeps its slow colour. A
per-run nuisance: the fix is per run (re-tare before each run, or detrend each run's residual),
not a model term.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre

from ...effects import DRIFT
from ...runs import WRENCH
from ..selection.blocks import block_coefficients, block_fitted, block_test
from ..selection.nulltest import p_value
from .common import NUISANCE, Context, Finding

FAMILY = DRIFT
ORDER = 3
N_BLOCKS = 16


def legendre_basis(t: np.ndarray, order: int = ORDER) -> np.ndarray:
    """(n, order) P1..P_order of t scaled to [-1, 1]."""
    x = 2 * (t - t[0]) / max(t[-1] - t[0], 1e-12) - 1
    return np.column_stack([legendre.legval(x, np.eye(order + 1)[k]) for k in range(1, order + 1)])


def make_basis(ctx: Context):
    """Per-segment Legendre basis with the nuisance basis removed (so that its coefficients are
    those of the joint fit with the nuisance, Frisch-Waugh-Lovell), each kept on its segment."""
    t, design = ctx.t, ctx.design
    full = np.zeros((len(t), design.n_segments, ORDER))
    for s in range(design.n_segments):
        sl = design.segment(s)
        full[sl, s] = legendre_basis(t[sl])
    full *= ctx.weight[:, None, None]
    perp = ctx.remove(full.reshape(len(t), -1)).reshape(full.shape)

    def basis(s: int, idx: np.ndarray) -> np.ndarray:
        return perp[idx, s]

    return basis


def test(ctx: Context, r: np.ndarray) -> Finding:
    basis = make_basis(ctx)
    share, per_ch, null, null_ch = block_test(
        basis, r, ctx.design, ctx.total_ss, n_blocks=N_BLOCKS, shifts=ctx.shifts
    )
    coef = block_coefficients(basis, r, ctx.design)  # (S, 3, C)
    durations = np.array(
        [np.ptp(ctx.t[ctx.design.segment(s)]) for s in range(ctx.design.n_segments)]
    )
    slope = coef[:, 0, :] * 2 / durations[:, None] * ctx.data.scale  # d/dt of P1 term
    rate = np.median(np.abs(slope), axis=0)
    params = {
        "rate_per_s": dict(zip(WRENCH, rate.tolist(), strict=True)),
        "unit": "N/s for forces, N m/s for moments (median |slope| over runs)",
        "fix": "--augment: each run's re-tare and trend is fitted and removed from the "
        "recorded wrench (not onboard: a correction of recorded data); re-tare the balance "
        "before each run",
    }
    top = per_ch / ctx.total_ss_per_channel
    channel_null = (null_ch / ctx.total_ss_per_channel).max(axis=1)
    return Finding(
        FAMILY,
        NUISANCE,
        share,
        top,
        p_value(share, null),
        null,
        params,
        block_fitted(basis, r, ctx.design, n_blocks=N_BLOCKS),
        {"order": ORDER},
        p_channel=p_value(top.max(), channel_null),
        channel_null=channel_null,
    )

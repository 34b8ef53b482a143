"""Within-run cross-fitting and the block-permutation null, for per-run effects.

Per-run effects (a tare drift, a periodic disturbance with its own phase in each run) have
coefficients of their own in every run, so they cannot be fitted on some runs and scored on
others. Instead each segment is cut into ``n_blocks`` equal blocks; the effect's basis is fitted
on the even blocks and scored on the odd ones, and the other way round. The statistic is the
summed held-out reduction of the squared residual over the total sum of squares.

Null for slow effects: the residual's blocks are permuted within each segment (the basis stays
in place). This keeps the residual's short-range colour and destroys any trend longer than a
block. Because only whole blocks move, every draw is a sum over a block-by-block table of inner
products, so the null is vectorized over the draws.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .nulltest import Design

Basis = Callable[[int, np.ndarray], np.ndarray]  # (segment, sample index) -> (n, k)


def _layout(design: Design, s: int, n_blocks: int) -> np.ndarray:
    """(n_blocks, L) sample indices of equal blocks covering segment s (the tail is left out)."""
    sl = design.segment(s)
    n = sl.stop - sl.start
    length = n // n_blocks
    return sl.start + np.arange(n_blocks * length).reshape(n_blocks, length)


def _solve(g: np.ndarray, h: np.ndarray, ridge: float) -> np.ndarray:
    k = g.shape[-1]
    lam = ridge * np.trace(g, axis1=-2, axis2=-1)[..., None, None] / k + 1e-12
    return np.linalg.solve(g + lam * np.eye(k), h)


def block_test(basis: Basis, r: np.ndarray, design: Design, total_ss: float, *,
               n_blocks: int = 16, n_null: int = 0, rng: np.random.Generator | None = None,
               ridge: float = 1e-6) -> tuple[float, np.ndarray, np.ndarray]:
    """Held-out share of a per-segment basis by even/odd block cross-fitting.

    Returns
    -------
    share : the real statistic.
    per_channel : (C,) held-out reduction per channel (not yet divided).
    null : (n_null,) the statistic with the residual's blocks permuted within each segment.
    """
    n_ch = r.shape[1]
    stats = np.zeros(n_null + 1)
    per_channel = np.zeros(n_ch)
    even = np.arange(n_blocks) % 2 == 0
    for s in range(design.n_segments):
        idx = _layout(design, s, n_blocks)
        pb = basis(s, idx.ravel()).reshape(n_blocks, idx.shape[1], -1)  # (B, L, k)
        rb = r[idx]  # (B, L, C)
        ip = np.einsum("blk,slc->bskc", pb, rb)  # basis at block b, residual from block s
        pp = np.einsum("blk,blj->bkj", pb, pb)
        perms = np.tile(np.arange(n_blocks), (n_null + 1, 1))
        if n_null:
            perms[1:] = np.argsort(rng.random((n_null, n_blocks)), axis=1)
        pos = np.arange(n_blocks)
        h = ip[pos[None, :], perms]  # (M+1, B, k, C)
        for fit_set in (even, ~even):
            g_fit, g_sc = pp[fit_set].sum(axis=0), pp[~fit_set].sum(axis=0)
            h_fit, h_sc = h[:, fit_set].sum(axis=1), h[:, ~fit_set].sum(axis=1)  # (M+1, k, C)
            beta = _solve(g_fit, h_fit, ridge)  # (M+1, k, C)
            gain = 2 * np.sum(beta * h_sc, axis=1) - np.einsum("mkc,kj,mjc->mc", beta, g_sc, beta)
            stats += gain.sum(axis=1)
            per_channel += gain[0]
    stats /= total_ss
    return float(stats[0]), per_channel, stats[1:]


def block_fitted(basis: Basis, r: np.ndarray, design: Design, *, n_blocks: int = 16,
                 ridge: float = 1e-6) -> np.ndarray:
    """(N, C) cross-fitted prediction of ``r``: odd blocks from the even ones and back; samples
    outside the equal blocks (a segment's tail) are predicted from all blocks."""
    out = np.zeros_like(r)
    even = np.arange(n_blocks) % 2 == 0
    for s in range(design.n_segments):
        sl = design.segment(s)
        idx = _layout(design, s, n_blocks)
        all_idx = np.arange(sl.start, sl.stop)
        p_all = basis(s, all_idx)
        rel = idx - sl.start
        for fit_set in (even, ~even):
            fi, si = rel[fit_set].ravel(), rel[~fit_set].ravel()
            beta = _solve(p_all[fi].T @ p_all[fi], p_all[fi].T @ r[sl][fi], ridge)
            out[sl.start + si] = p_all[si] @ beta
        tail = np.setdiff1d(np.arange(len(all_idx)), rel.ravel())
        if len(tail):
            beta = _solve(p_all.T @ p_all, p_all.T @ r[sl], ridge)
            out[sl.start + tail] = p_all[tail] @ beta
    return out


def block_coefficients(basis: Basis, r: np.ndarray, design: Design, *,
                       ridge: float = 1e-6) -> np.ndarray:
    """(S, k, C) in-sample coefficients per segment (for the parameter estimate)."""
    out = []
    for s in range(design.n_segments):
        sl = design.segment(s)
        p = basis(s, np.arange(sl.start, sl.stop))
        out.append(_solve(p.T @ p, p.T @ r[sl], ridge))
    return np.stack(out)

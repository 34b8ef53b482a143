"""Within-run cross-fitting and its circular-shift null, for per-run effects.

Per-run effects (a tare drift, a periodic disturbance with its own phase in each run) have
coefficients of their own in every run, so they cannot be fitted on some runs and scored on
others. Instead each segment is cut into ``n_blocks`` equal blocks; the effect's basis is fitted
on the even blocks and scored on the odd ones, and the other way round. The statistic is the
summed held-out reduction of the squared residual over the total sum of squares, in all and
per channel.

Null for slow effects: the residual circularly shifted within each segment by a random offset
(the basis stays in place), with the same cross-fitting. A shift keeps the residual's colour at
every time scale, slow model misfit included, and breaks only its alignment with the basis (a
trend becomes a sawtooth with its jump at a random place). Permuting the residual's blocks
instead would destroy every slow component, so that a residual with slow misfit and no trend
would look like a trend (measured: on clean tunnel data the permuted null's 95 % quantile was
several per cent below the real, trend-free share). The basis' cross-products with the
shifted residual for every draw come from one FFT per segment.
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


def block_test(
    basis: Basis,
    r: np.ndarray,
    design: Design,
    total_ss: float,
    *,
    n_blocks: int = 16,
    shifts: np.ndarray | None = None,
    ridge: float = 1e-6,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Held-out share of a per-segment basis by even/odd block cross-fitting, and its null.

    Parameters
    ----------
    shifts : (M + 1, S) circular shifts of the residual per segment and draw, row 0 zero
        (:func:`~tusk.residuals.selection.nulltest.draw_shifts`); None: no null.

    Returns
    -------
    share : the real statistic.
    per_channel : (C,) held-out reduction per channel of the real fit (not yet divided).
    null : (M,) the statistic with the residual shifted.
    null_channel : (M, C) the per-channel reductions of the null draws (not yet divided).
    """
    n_ch = r.shape[1]
    shifts = np.zeros((1, design.n_segments), int) if shifts is None else shifts
    gains = np.zeros((shifts.shape[0], n_ch))
    even = np.arange(n_blocks) % 2 == 0
    for s in range(design.n_segments):
        sl = design.segment(s)
        n = sl.stop - sl.start
        idx = _layout(design, s, n_blocks)
        p = basis(s, np.arange(sl.start, sl.stop))  # (n, k) on the whole segment
        fr = np.fft.rfft(r[sl], axis=0)  # (nf, C)
        for fit_set in (even, ~even):
            masks = []
            for blocks in (fit_set, ~fit_set):
                m = np.zeros(n, bool)
                m[idx[blocks].ravel() - sl.start] = True
                masks.append(m)
            (pf, ps) = (p * m[:, None] for m in masks)
            g_fit, g_sc = pf.T @ pf, ps.T @ ps
            # h(shift) = sum_l p(l) r(l + shift), every shift at once: (n, k, C)
            h_fit, h_sc = (
                np.fft.irfft(
                    np.conj(np.fft.rfft(q, axis=0))[:, :, None] * fr[:, None, :], n, axis=0
                )[shifts[:, s] % n]
                for q in (pf, ps)
            )
            beta = _solve(g_fit, h_fit, ridge)  # (M+1, k, C)
            gains += 2 * np.sum(beta * h_sc, axis=1) - np.einsum(
                "mkc,kj,mjc->mc", beta, g_sc, beta
            )
    stats = gains.sum(axis=1) / total_ss
    return float(stats[0]), gains[0], stats[1:], gains[1:]


def block_fitted(
    basis: Basis, r: np.ndarray, design: Design, *, n_blocks: int = 16, ridge: float = 1e-6
) -> np.ndarray:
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


def block_coefficients(
    basis: Basis, r: np.ndarray, design: Design, *, ridge: float = 1e-6
) -> np.ndarray:
    """(S, k, C) in-sample coefficients per segment (for the parameter estimate)."""
    out = []
    for s in range(design.n_segments):
        sl = design.segment(s)
        p = basis(s, np.arange(sl.start, sl.stop))
        out.append(_solve(p.T @ p, p.T @ r[sl], ridge))
    return np.stack(out)

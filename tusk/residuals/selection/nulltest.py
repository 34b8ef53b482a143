"""Held-out explained share and its circular-shift null, for a family of feature sets.

A candidate effect is a list of feature sets X_g (one per point of its parameter grid). For each
fold, every X_g is fitted to the residual on the other folds by ridge least squares, the grid
point with the largest in-sample gain is kept, and the reduction of the squared residual on the
fold is scored. The statistic is the summed held-out reduction over all folds divided by the
residual's total sum of squares: the share of residual variance the candidate explains on runs
it was not fitted on.

The null: the same procedure (grid search included) with every X_g circularly shifted within each
segment by one random offset per segment and draw. Shifting keeps each feature's own colour and
the residual's, and breaks only their alignment. Because a circular shift leaves X_g' X_g of a
segment unchanged, a draw needs only the cross-correlation of X_g with the residual at its shift,
and one FFT per segment gives all of them: the whole null costs about as much as one fit.

Shapes: N samples, C = 6 channels, k features, M null draws (row 0 of every null array is the
real, unshifted fit). Features are either common to all channels, (N, k), with coefficients per
channel, or per channel, (N, C, k), with coefficients per channel (``shared=False``) or shared by
all channels (``shared=True``, e.g. one lag for every channel).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import DimensionError
from .runrows import as_rows


@dataclass
class Design:
    """Segments of the concatenated samples and their folds.

    Attributes
    ----------
    bounds : (S + 1,) sample offsets; segment s is ``bounds[s]:bounds[s + 1]``.
    fold : (S,) fold of each segment.
    run : (S,) run index of each segment.
    """

    bounds: np.ndarray
    fold: np.ndarray
    run: np.ndarray

    @property
    def n_segments(self) -> int:
        return len(self.fold)

    @property
    def n_folds(self) -> int:
        return int(self.fold.max()) + 1

    def segment(self, s: int) -> slice:
        return slice(int(self.bounds[s]), int(self.bounds[s + 1]))

    def fold_mask(self, f: int) -> np.ndarray:
        """Boolean (N,) mask of the samples in fold ``f``."""
        mask = np.zeros(int(self.bounds[-1]), dtype=bool)
        for s in np.flatnonzero(self.fold == f):
            mask[self.segment(s)] = True
        return mask


def draw_shifts(
    design: Design, n_null: int, rng: np.random.Generator, *, min_frac: float = 0.1
) -> np.ndarray:
    """(n_null + 1, S) circular shifts [samples]; row 0 is zero (the real fit).

    Shifts avoid the ``min_frac`` of the segment length nearest zero, where a smooth feature
    would still line up with itself.
    """
    lengths = np.diff(design.bounds)
    lo = np.maximum(1, np.round(min_frac * lengths)).astype(int)
    hi = np.maximum(lo + 1, lengths - lo)
    shifts = np.zeros((n_null + 1, len(lengths)), dtype=int)
    shifts[1:] = rng.integers(lo, hi, size=(n_null, len(lengths)))
    return shifts


@dataclass
class Tables:
    """Per-segment Gram matrices and shifted cross-products of one feature set."""

    gram: np.ndarray  # (S, C, k, k)
    cross: np.ndarray  # (S, M + 1, C, k) per channel (summed over channels for a shared fit)
    cross0: np.ndarray  # (S, C, k) at zero shift, per channel
    shared: bool
    scale: np.ndarray  # (k,) the column scale the features were divided by


def _gram(x: np.ndarray) -> np.ndarray:
    """(C, k, k) per-channel Gram matrices of (n, C, k) features, by BLAS, one channel at a
    time (a contiguous copy of one channel's columns, not of the whole segment)."""
    out = np.empty((x.shape[1], x.shape[2], x.shape[2]))
    for c in range(x.shape[1]):
        xc = np.ascontiguousarray(x[:, c, :])
        out[c] = xc.T @ xc
    return out


FFT_BLOCK_BYTES = 64e6  # working memory of one block of feature columns' correlations


def tables(
    x: np.ndarray,
    r: np.ndarray,
    design: Design,
    shifts: np.ndarray,
    *,
    shared: bool = False,
    project: Callable[[np.ndarray], np.ndarray] | None = None,
    r_fft: list | None = None,
) -> Tables:
    """Gram matrices and cross-products at ``shifts`` of features ``x`` with residual ``r``.

    Parameters
    ----------
    x : (N, k) common or (N, C, k) per-channel features (float32 or float64).
    r : (N, C) residual (standardized).
    shifts : (M + 1, S) from :func:`draw_shifts`.
    shared : coefficients shared by the channels (needs per-channel features).
    project : optional map removing a nuisance basis from the features (applied before
        scaling), e.g. :meth:`Nuisance.remove`.
    r_fft : optional cached conjugate FFTs of ``r`` per segment (:func:`residual_ffts`).

    Memory: the features are taken to float64 and scaled one segment at a time, and the
    correlations at every shift are computed for a block of feature columns at a time (only
    the M + 1 shifts drawn are kept), so the working memory is that of one segment, never a
    float64 copy of the whole feature matrix or of its correlations.
    """
    x = as_rows(x)  # RunRows: read a segment at a time, never whole
    if x.dtype not in (np.float32, np.float64):
        x = x.astype(float)
    common = x.ndim == 2
    if x.shape[0] != r.shape[0] or (not common and x.shape[1] != r.shape[1]):
        raise DimensionError(f"features of shape {x.shape} do not match residual {r.shape}")
    if shared and common:
        raise DimensionError("shared coefficients need per-channel features (N, C, k)")
    if project is not None:
        x = project(x)
    axes = (0,) if common else (0, 1)
    scale = np.sqrt(sum_squares(x, axes) / (x.size / x.shape[-1])) + 1e-300
    n_ch, k = r.shape[1], x.shape[-1]
    n_seg = design.n_segments
    r_fft = r_fft if r_fft is not None else residual_ffts(r, design)
    gram = np.empty((n_seg, n_ch, k, k))
    cross = np.empty((n_seg, shifts.shape[0], n_ch, k))
    cross0 = np.empty((n_seg, n_ch, k))
    xs = None
    for s in range(n_seg):
        sl = design.segment(s)
        del xs  # the last segment's copy goes before the next is made (a long run's is large)
        xs, rs = x[sl].astype(float), r[sl]
        xs /= scale  # in place: one float64 copy of the segment, not two
        n = len(rs)
        fr = np.ascontiguousarray(r_fft[s].T)  # (C, nf)
        if common:
            gram[s] = xs.T @ xs
            cross0[s] = rs.T @ xs
        else:
            gram[s] = _gram(xs)
            cross0[s] = np.einsum("nck,nc->ck", xs, rs)
        # the transforms along the last axis of contiguous copies: the same values as along
        # axis 0 of the segment, at less than half the cost on a long run (no strided reads)
        cols = max(1, int(FFT_BLOCK_BYTES // (n * n_ch * 8 * 4)))
        for a in range(0, k, cols):
            b = min(a + cols, k)
            if common:
                fx = np.fft.rfft(np.ascontiguousarray(xs[:, a:b].T), axis=-1)  # (kb, nf)
                corr = np.fft.irfft(fx[None] * fr[:, None, :], n, axis=-1)  # (C, kb, n)
            else:
                xt = np.ascontiguousarray(xs[..., a:b].transpose(1, 2, 0))  # (C, kb, n)
                fx = np.fft.rfft(xt, axis=-1)
                del xt
                corr = np.fft.irfft(fx * fr[:, None, :], n, axis=-1)
            del fx
            cross[s, :, :, a:b] = corr[:, :, shifts[:, s] % n].transpose(2, 0, 1)
            del corr
    return Tables(gram, cross, cross0, shared, scale)


def sum_squares(x: np.ndarray, axes: tuple[int, ...], rows: int = 32768) -> np.ndarray:
    """Sum of squares of ``x`` over ``axes`` in float64, a block of rows at a time."""
    total = 0.0
    for lo in range(0, len(x), rows):
        total = total + np.sum(np.square(x[lo : lo + rows], dtype=float), axis=axes)
    return total


def residual_ffts(r: np.ndarray, design: Design) -> list[np.ndarray]:
    """Conjugate FFT of the residual of every segment (shared by all feature sets)."""
    return [np.conj(np.fft.rfft(r[design.segment(s)], axis=0)) for s in range(design.n_segments)]


@dataclass
class FoldFit:
    """Fits of one feature set on every fold's complement, real and null."""

    fit_gain: np.ndarray  # (M + 1, F) in-sample reduction on the fitting folds
    score_gain: np.ndarray  # (M + 1, F) held-out reduction on the fold, all channels
    score_channel: np.ndarray  # (M + 1, F, C) the same per channel
    score0: np.ndarray  # (F, C) held-out reduction of the real fit, per channel
    coef: np.ndarray  # (F, C or 1, k) real fit per fold (in scaled feature units)


def _ridge_solve(g: np.ndarray, h: np.ndarray, ridge: float) -> np.ndarray:
    """Solve (g + lam I) beta = h; g (C', k, k), h (M+1, C', k) -> (M+1, C', k)."""
    k = g.shape[-1]
    lam = ridge * np.trace(g, axis1=1, axis2=2) / k + 1e-12
    a = g + lam[:, None, None] * np.eye(k)
    inv = np.linalg.inv(a)
    return np.einsum("ckl,mcl->mck", inv, h)


def fold_fits(tab: Tables, design: Design, *, ridge: float = 1e-3) -> FoldFit:
    """Ridge fits on each fold's complement and their held-out gains, for every draw, in all
    and per channel."""
    n_folds = design.n_folds
    g_f = np.stack([tab.gram[design.fold == f].sum(axis=0) for f in range(n_folds)])  # (F,C,k,k)
    h_f = np.stack([tab.cross[design.fold == f].sum(axis=0) for f in range(n_folds)], axis=1)
    if tab.shared:  # one coefficient vector for all channels: fit on the channel sums
        gs_f, hs_f = g_f.sum(axis=1, keepdims=True), h_f.sum(axis=2, keepdims=True)
    else:
        gs_f, hs_f = g_f, h_f
    gs_tot, h_tot = gs_f.sum(axis=0), hs_f.sum(axis=1)  # (C',k,k), (M+1,C',k)
    m1, n_ch = h_f.shape[0], h_f.shape[2]
    fit_gain = np.empty((m1, n_folds))
    score_ch = np.empty((m1, n_folds, n_ch))
    coefs = []
    for f in range(n_folds):
        g_fit = gs_tot - gs_f[f]
        h_fit = h_tot - hs_f[:, f]
        beta = _ridge_solve(g_fit, h_fit, ridge)  # (M+1, C', k)
        fit_gain[:, f] = np.sum(
            2 * beta * h_fit - beta * np.einsum("ckl,mcl->mck", g_fit, beta), axis=(1, 2)
        )
        b = np.broadcast_to(beta, (m1, n_ch, beta.shape[2]))
        score_ch[:, f] = np.sum(
            2 * b * h_f[:, f] - b * np.einsum("ckl,mcl->mck", g_f[f], b), axis=2
        )
        coefs.append(beta[0])
    return FoldFit(fit_gain, score_ch.sum(axis=2), score_ch, score_ch[0], np.stack(coefs))


@dataclass
class ShiftResult:
    """Outcome of a candidate's held-out fit and its null."""

    share: float  # held-out explained share (real)
    share_per_channel: np.ndarray  # (C,)
    null: np.ndarray  # (M,) the same statistic under shifted features
    p_value: float
    chosen: np.ndarray  # (F,) grid index chosen on each fold's complement (real)
    best: int  # grid index with the largest in-sample gain on all data
    coef: list  # per fold, (C', k) real coefficients (scaled units) of the chosen grid point
    grid_share: np.ndarray  # (G,) held-out share of each grid point on its own (real)
    grid_gain: np.ndarray  # (G,) in-sample gain of each grid point on all data (real)
    channel_null: np.ndarray | None = None  # (M,) the largest per-channel share per draw
    p_channel: float = 1.0  # p-value of the largest per-channel share (channel pick in the null)


def p_value(stat: float, null: np.ndarray) -> float:
    """(1 + #{null >= stat}) / (1 + M): never zero, exact under exchangeability."""
    return float((1 + np.sum(null >= stat)) / (1 + len(null)))


def shift_test(
    make_features: Callable[[int], np.ndarray],
    n_grid: int,
    r: np.ndarray,
    design: Design,
    shifts: np.ndarray,
    total_ss: float,
    *,
    shared: bool = False,
    ridge: float = 1e-3,
    total_ss_per_channel=None,
    project=None,
    executor=None,
) -> ShiftResult:
    """Held-out share of the best grid point, with the grid search repeated in every null draw.

    Parameters
    ----------
    make_features : g -> features of grid point g (see :func:`tables`).
    n_grid : number of grid points.
    r : (N, C) standardized residual (after any nuisance removal).
    total_ss : the denominator, sum of squares of the residual before nuisance removal.
    total_ss_per_channel : (C,) the same per channel, for the per-channel shares.
    executor : a :class:`tusk.executor.Executor` to run the grid points' tables and fits on
        (:func:`grid_fit`, a task per grid point, as many in flight as it has workers; the
        features are built here); None: in this process. The null draws are ``shifts``, drawn
        before, so the result does not depend on where or in how many workers it ran.
    """
    r_fft = residual_ffts(r, design)

    def task(g: int) -> tuple:
        x = make_features(g)
        return (x if project is None else project(x), r, r_fft, design, shifts, shared, ridge)

    if executor is None:
        done = [grid_fit(task(g)) for g in range(n_grid)]
    else:  # a wave of tasks at a time: only that many feature sets are held
        wave = max(1, int(executor.workers))
        done = []
        for lo in range(0, n_grid, wave):
            todo = [task(g) for g in range(lo, min(lo + wave, n_grid))]
            done += list(executor.map(grid_fit, todo))
            del todo
    fits = [fit for fit, _ in done]
    full_gain = np.array([gain for _, gain in done], dtype=float)
    fit_gain = np.stack([f.fit_gain for f in fits])  # (G, M+1, F)
    chosen = np.argmax(fit_gain, axis=0)  # (M+1, F)
    score = np.stack([f.score_gain for f in fits])  # (G, M+1, F)
    score_ch = np.stack([f.score_channel for f in fits])  # (G, M+1, F, C)
    m_idx, f_idx = np.meshgrid(
        np.arange(chosen.shape[0]), np.arange(chosen.shape[1]), indexing="ij"
    )
    per_draw = score[chosen, m_idx, f_idx].sum(axis=1) / total_ss
    per_draw_ch = score_ch[chosen, m_idx, f_idx].sum(axis=1)  # (M+1, C)
    if total_ss_per_channel is not None:
        per_draw_ch = per_draw_ch / np.asarray(total_ss_per_channel)
    per_channel = per_draw_ch[0]
    top = per_draw_ch.max(axis=1)
    coef = [fits[chosen[0, f]].coef[f] for f in range(chosen.shape[1])]
    grid_share = score[:, 0].sum(axis=1) / total_ss
    return ShiftResult(
        float(per_draw[0]),
        per_channel,
        per_draw[1:],
        p_value(per_draw[0], per_draw[1:]),
        chosen[0],
        int(np.argmax(full_gain)),
        coef,
        grid_share,
        full_gain,
        top[1:],
        p_value(top[0], top[1:]),
    )


def grid_fit(task: tuple) -> tuple[FoldFit, float]:
    """One grid point of :func:`shift_test`: its tables (every null draw) and fold fits, and
    its in-sample gain; ``task`` = (features with any nuisance removed, r, r's FFTs, design,
    shifts, shared, ridge). A module-level function of arrays: what an executor runs."""
    x, r, r_fft, design, shifts, shared, ridge = task
    tab = tables(x, r, design, shifts, shared=shared, r_fft=r_fft)
    return fold_fits(tab, design, ridge=ridge), _full_gain(tab, ridge)


def _full_gain(tab: Tables, ridge: float) -> float:
    """In-sample gain of the real fit on all segments (to pick the parameter estimate)."""
    g = tab.gram.sum(axis=0)
    h = tab.cross0.sum(axis=0)
    if tab.shared:
        g, h = g.sum(axis=0, keepdims=True), h.sum(axis=0, keepdims=True)
    k = g.shape[-1]
    lam = ridge * np.trace(g, axis1=1, axis2=2) / k + 1e-12
    beta = np.linalg.solve(g + lam[:, None, None] * np.eye(k), h[..., None])[..., 0]
    return float(np.sum(beta * h))


def fit_coefficients(
    x: np.ndarray,
    r: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    shared: bool = False,
    ridge: float = 1e-3,
) -> np.ndarray:
    """Ridge coefficients of features ``x`` for residual ``r`` on the rows in ``mask``.

    Returns (C, k) (per-channel) or (k,) (shared), in the units of ``x``. ``x`` may be float32;
    the moments are summed in float64 a block of rows at a time (no copy of ``x``).
    """
    if mask is None:  # slices: ``x`` may be RunRows
        blocks = _slices(0, len(x))
    else:
        rows = np.flatnonzero(mask)
        blocks = [rows[i : i + _ROWS] for i in range(0, len(rows), _ROWS)]
    return _fit_moments(_moments(x, r, blocks), x.ndim == 2, r.shape[1], shared, ridge)


_ROWS = 32768  # rows of features taken to float64 at a time


def fit_coefficients_runs(
    part: Callable[[int], np.ndarray],
    bounds: np.ndarray,
    r: np.ndarray,
    *,
    shared: bool = False,
    ridge: float = 1e-3,
) -> np.ndarray:
    """:func:`fit_coefficients` of the concatenation of ``part(i)`` (rows ``bounds[i]:bounds[i
    + 1]`` of ``r``), its moments summed part by part: one part's features held at a time."""
    total, common = None, True
    for i in range(len(bounds) - 1):
        x = part(i)
        common = x.ndim == 2
        lo = int(bounds[i])
        m = _moments(x, r[lo : lo + len(x)], _slices(0, len(x)))
        total = m if total is None else tuple(a + b for a, b in zip(total, m, strict=True))
        del x
    return _fit_moments(total, common, r.shape[1], shared, ridge)


def _moments(x: np.ndarray, r: np.ndarray, blocks) -> tuple:
    """Sums over the rows in ``blocks`` (index arrays or slices) of the squares (k,), Gram
    (C or 1, k, k) and cross (C, k) of unscaled features with ``r``, and the row count."""
    common = x.ndim == 2
    axes = (0,) if common else (0, 1)
    ss, g, h, n = 0.0, 0.0, 0.0, 0
    for rows in blocks:
        xb, rb = np.asarray(x[rows], dtype=float), r[rows]
        ss = ss + np.sum(xb**2, axis=axes)
        if common:
            g = g + (xb.T @ xb)[None]
            h = h + (xb.T @ rb).T
        else:
            g = g + _gram(xb)
            h = h + np.einsum("nck,nc->ck", xb, rb)
        n += xb.size // xb.shape[-1]
    return ss, g, h, n


def _fit_moments(m: tuple, common: bool, n_ch: int, shared: bool, ridge: float) -> np.ndarray:
    """:func:`fit_coefficients` from :func:`_moments`: the columns scaled to unit mean square
    on the fitting rows, ridge relative to the Gram matrix's trace."""
    ss, g, h, n = m
    scale = np.sqrt(ss / n) + 1e-300
    g = g / scale[:, None] / scale[None, :]
    h = h / scale
    k = len(scale)
    if common:
        g = np.broadcast_to(g, (n_ch, k, k))
    if shared:
        g, h = g.sum(axis=0, keepdims=True), h.sum(axis=0, keepdims=True)
    lam = ridge * np.trace(g, axis1=1, axis2=2) / k + 1e-12
    beta = np.linalg.solve(g + lam[:, None, None] * np.eye(k), h[..., None])[..., 0] / scale
    return beta[0] if shared else beta


def apply_coefficients(x: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """(N, C) contribution of features ``x`` with coefficients from :func:`fit_coefficients`."""
    if beta.ndim == 1:  # shared: per-channel features, one coefficient vector
        return x @ beta
    if x.ndim == 2:
        return x @ beta.T
    return np.einsum("nck,ck->nc", x, beta)


def moment_gain(
    g: np.ndarray, h: np.ndarray, *, shared: bool = False, ridge: float = 1e-3
) -> float:
    """Reduction of the sum of squares by a ridge fit, from Gram (C, k, k) and cross (C, k)."""
    if shared:
        g, h = g.sum(axis=0, keepdims=True), h.sum(axis=0, keepdims=True)
    d = np.sqrt(np.maximum(np.einsum("ckk->ck", g), 1e-300))  # column scales per channel
    gs = g / d[:, :, None] / d[:, None, :]
    beta = _ridge_solve(gs, (h / d)[None], ridge)[0]
    return float(np.sum(2 * beta * (h / d) - beta * np.einsum("ckl,cl->ck", gs, beta)))


def in_sample_gain(
    x: np.ndarray, r: np.ndarray, *, shared: bool = False, ridge: float = 1e-3
) -> float:
    """Reduction of the sum of squares of ``r`` by a ridge fit of ``x`` on all rows."""
    beta = fit_coefficients(x, r, shared=shared, ridge=ridge)
    fitted = apply_coefficients(x, beta)
    return float(np.sum(r**2) - np.sum((r - fitted) ** 2))


def out_of_fold(
    x: np.ndarray, r: np.ndarray, design: Design, *, shared: bool = False, ridge: float = 1e-3
) -> np.ndarray:
    """(N, C) prediction of ``r`` from ``x``, each fold predicted by a fit on the others.

    The moments of every segment are summed once (a block of rows at a time, ``x`` float32 or
    float64, never copied whole); a fold's fit is the sum over the other folds' segments.
    """
    common = x.ndim == 2
    per_seg = []
    for s in range(design.n_segments):
        sl = design.segment(s)
        per_seg.append(_moments(x, r, _slices(sl.start, sl.stop)))
    out = np.zeros_like(r)
    for f in range(design.n_folds):
        fit = [m for m, fold in zip(per_seg, design.fold, strict=True) if fold != f]
        m = tuple(sum(parts) for parts in zip(*fit, strict=True))
        beta = _fit_moments(m, common, r.shape[1], shared, ridge)
        for s in np.flatnonzero(design.fold == f):
            for rows in _slices(int(design.bounds[s]), int(design.bounds[s + 1])):
                out[rows] = apply_coefficients(np.asarray(x[rows], dtype=float), beta)
    return out


def _slices(lo: int, hi: int, rows: int = _ROWS) -> list[slice]:
    return [slice(a, min(a + rows, hi)) for a in range(lo, hi, rows)]


def stack_features(parts: Sequence[np.ndarray]) -> np.ndarray:
    """Concatenate feature blocks along the feature axis (all common or all per-channel)."""
    return np.concatenate(parts, axis=-1)

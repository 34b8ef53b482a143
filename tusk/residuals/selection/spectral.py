"""Residual spectra and a narrow-peak test with the peak picked on other runs.

Welch spectra per segment (Hann windows, 50 % overlap; segments with an uneven clock are first
interpolated onto a uniform one), averaged over a fold's segments. A peak is measured against its
neighbourhood: R(f) = P(f) / median of P over +-8 bins, leaving out +-2 bins (the window's main
lobe). The peak frequency is picked on each fold's complement and the ratio is read on the fold
itself; under the null of a smooth spectrum that ratio is distributed like the ratio at any
other frequency of the fold, which gives the null draws (random frequencies per fold). The
sensor noise may be coloured: only narrow peaks stand out against a local median.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import signal

from .nulltest import Design, p_value

HALF_WIDTH, GAP = 8, 2


def spectra(r: np.ndarray, t: np.ndarray, design: Design, *, df_hz: float | None = None):
    """Welch spectra of every segment on one frequency grid.

    Returns
    -------
    freqs : (K,) [Hz]; power : (S, K, C); weight : (S,) number of windows per segment.
    """
    lengths = np.diff(design.bounds)
    dts = np.array([np.median(np.diff(t[design.segment(s)])) for s in range(design.n_segments)])
    shortest = float(np.min(lengths * dts))
    df = max(df_hz or 0.25, 4.0 / shortest)
    fmax = 0.5 / dts.max()
    freqs = np.arange(0.0, fmax, df)
    power, weight = [], []
    for s in range(design.n_segments):
        sl = design.segment(s)
        ts, rs = t[sl], r[sl]
        dt = dts[s]
        if np.ptp(np.diff(ts)) > 0.01 * dt:
            tu = ts[0] + dt * np.arange(len(ts))
            rs = np.column_stack([np.interp(tu, ts, rs[:, c]) for c in range(rs.shape[1])])
        nper = min(len(rs), int(round(1.0 / (df * dt))))
        f, p = signal.welch(rs, fs=1.0 / dt, nperseg=nper, axis=0)
        power.append(np.column_stack([np.interp(freqs, f, p[:, c]) for c in range(p.shape[1])]))
        weight.append(max(1, 2 * len(rs) // nper - 1))
    return freqs, np.stack(power), np.array(weight, float)


def peak_ratio(p: np.ndarray) -> np.ndarray:
    """(K, C) log of power over its local median (see the module docstring)."""
    pad = np.pad(p, ((HALF_WIDTH, HALF_WIDTH), (0, 0)), mode="reflect")
    win = sliding_window_view(pad, 2 * HALF_WIDTH + 1, axis=0)  # (K, C, W)
    keep = np.r_[0 : HALF_WIDTH - GAP, HALF_WIDTH + GAP + 1 : 2 * HALF_WIDTH + 1]
    med = np.median(win[..., keep], axis=-1)
    return np.log(p / np.maximum(med, 1e-300))


def band(freqs: np.ndarray, *, f_min_hz: float = 1.0) -> np.ndarray:
    """Indices tested for peaks: above ``f_min_hz`` (slower is drift's) and clear of the ends."""
    k = np.arange(len(freqs))
    return k[(freqs >= f_min_hz) & (k >= HALF_WIDTH + GAP) & (k < len(freqs) - HALF_WIDTH - 1)]


def peak_test(
    r: np.ndarray, t: np.ndarray, design: Design, *, n_null: int, rng: np.random.Generator
):
    """Held-out peak statistic, its null and the peak frequency picked on all segments.

    Returns
    -------
    stat, null, p, f_peak_hz, freqs, mean spectrum (K, C)
    """
    freqs, power, weight = spectra(r, t, design)
    ks = band(freqs)
    if len(ks) < 8:
        return 0.0, np.zeros(n_null), 1.0, float("nan"), freqs, power.mean(axis=0)

    def mean_power(mask):
        w = weight[mask]
        return np.tensordot(w / w.sum(), power[mask], axes=1)

    stat = 0.0
    null = np.zeros(n_null)
    n_folds = design.n_folds
    for f in range(n_folds):
        in_fold = design.fold == f
        peak_fit = peak_ratio(mean_power(~in_fold)).max(axis=1)[ks]
        score = peak_ratio(mean_power(in_fold)).max(axis=1)[ks]
        k_star = int(np.argmax(peak_fit))
        stat += score[k_star] / n_folds
        others = np.flatnonzero(np.abs(np.arange(len(ks)) - k_star) > GAP + 1)
        null += score[rng.choice(others, size=n_null)] / n_folds
    all_power = mean_power(np.ones(design.n_segments, bool))
    f_peak = float(freqs[ks[int(np.argmax(peak_ratio(all_power).max(axis=1)[ks]))]])
    return float(stat), null, p_value(stat, null), f_peak, freqs, all_power


def refine_frequency(
    r: np.ndarray, t: np.ndarray, design: Design, f0_hz: float, width_hz: float, *, n: int = 81
) -> float:
    """The frequency near ``f0_hz`` with the most sinusoidal power, each segment with its own
    phase (a zero-padded periodogram summed over segments and channels)."""
    grid = np.linspace(f0_hz - width_hz, f0_hz + width_hz, n)
    total = np.zeros(n)
    chunk = 4096  # samples at a time: (n, chunk) complex stays small at any sample rate
    for s in range(design.n_segments):
        sl = design.segment(s)
        ts, rs = t[sl] - t[sl][0], r[sl]
        acc = np.zeros((n, rs.shape[1]), dtype=complex)
        for a in range(0, len(ts), chunk):
            acc += np.exp(-2j * np.pi * np.outer(grid, ts[a : a + chunk])) @ rs[a : a + chunk]
        total += np.sum(np.abs(acc) ** 2, axis=1)
    return float(grid[int(np.argmax(total))])

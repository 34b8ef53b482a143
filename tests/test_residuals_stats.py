"""The statistics of the diagnosis: exactness of the fast null, its calibration under coloured
noise, and detection of planted effects."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from tusk.residuals.selection.blocks import block_test
from tusk.residuals.selection.nulltest import (
    Design,
    draw_shifts,
    fit_coefficients,
    fold_fits,
    moment_gain,
    shift_test,
    tables,
)
from tusk.residuals.selection.spectral import peak_test


def ar(rng, shape, phi):
    """AR(1) noise of unit variance along axis 0."""
    x = signal.lfilter([1.0], [1.0, -phi], rng.normal(size=shape), axis=0)
    return x * np.sqrt(1 - phi**2)


def design(n_seg=6, n=600, n_folds=3):
    return Design(np.arange(n_seg + 1) * n, np.arange(n_seg) % n_folds, np.arange(n_seg))


def test_fft_cross_products_equal_shifted_dot_products():
    rng = np.random.default_rng(0)
    d = design(3, 200)
    x, r = rng.normal(size=(600, 6, 2)), rng.normal(size=(600, 6))
    shifts = draw_shifts(d, 5, rng)
    tab = tables(x, r, d, shifts)
    scale = np.sqrt(np.mean(x**2, axis=(0, 1)))
    for s in range(3):
        sl = d.segment(s)
        for m in range(6):
            xs = np.roll(x[sl], -shifts[m, s], axis=0) / scale
            np.testing.assert_allclose(
                tab.cross[s, m], np.einsum("nck,nc->ck", xs, r[sl]), rtol=1e-10, atol=1e-10
            )


def test_fold_scores_equal_explicit_ridge_fits():
    rng = np.random.default_rng(1)
    d = design(6, 300)
    x = rng.normal(size=(1800, 3))
    r = x @ rng.normal(size=(3, 6)) * 0.3 + rng.normal(size=(1800, 6))
    fit = fold_fits(tables(x, r, d, draw_shifts(d, 0, rng)), d, ridge=1e-12)
    for f in range(d.n_folds):
        test = d.fold_mask(f)
        beta = fit_coefficients(x, r, ~test, ridge=1e-12)
        pred = x[test] @ beta.T
        gain = np.sum(r[test] ** 2) - np.sum((r[test] - pred) ** 2)
        assert fit.score_gain[0, f] == pytest.approx(gain, rel=1e-8)


def test_null_is_calibrated_for_coloured_features_and_noise():
    # the sensor noise and the features are strongly coloured: a white-noise test would reject
    # nearly always; the circular-shift null must not
    rng = np.random.default_rng(2)
    d = design(6, 500)
    p = []
    for _ in range(60):
        x = ar(rng, (3000, 2), 0.98)
        r = ar(rng, (3000, 6), 0.9)
        res = shift_test(
            lambda g, x=x: x * (1 + 0.5 * g), 3, r, d, draw_shifts(d, 99, rng), float(np.sum(r**2))
        )
        p.append(res.p_value)
    p = np.array(p)
    assert 0.0 <= np.mean(p <= 0.05) <= 0.15  # nominal 0.05; 60 trials
    assert 0.3 < np.median(p) < 0.7


def test_planted_effect_is_found_with_its_share():
    rng = np.random.default_rng(3)
    d = design(6, 500)
    x = ar(rng, (3000, 1), 0.95)
    noise = ar(rng, (3000, 6), 0.9)
    r = noise + 0.5 * x  # explains 0.25 / 1.25 = 20 % of the variance
    res = shift_test(lambda g: x, 1, r, d, draw_shifts(d, 199, rng), float(np.sum(r**2)))
    assert res.p_value == pytest.approx(1 / 200)
    assert res.share == pytest.approx(0.2, abs=0.04)
    assert np.all(res.null < 0.02)


def test_moment_gain_equals_fit_on_explicit_features():
    rng = np.random.default_rng(4)
    x, r = rng.normal(size=(500, 6, 2)), rng.normal(size=(500, 6))
    g = np.einsum("nck,ncl->ckl", x, x)
    h = np.einsum("nck,nc->ck", x, r)
    beta = fit_coefficients(x, r, ridge=0.0)
    explicit = np.sum(r**2) - np.sum((r - np.einsum("nck,ck->nc", x, beta)) ** 2)
    assert moment_gain(g, h, ridge=1e-12) == pytest.approx(explicit, rel=1e-6)


def test_block_null_keeps_slow_colour_and_finds_a_trend():
    rng = np.random.default_rng(5)
    d = design(4, 1600, 2)
    t = np.arange(1600) / 100.0
    shifts = draw_shifts(d, 199, rng)

    def basis(s, idx):
        tt = t[idx - d.segment(s).start]
        return np.column_stack([tt - tt.mean(), (tt - tt.mean()) ** 2 - np.var(tt)])

    def p_of(r):
        share, _, null, _ = block_test(basis, r, d, float(np.sum(r**2)), shifts=shifts)
        return share, float(np.mean(np.concatenate([[share], null]) >= share))

    # slow colour (a misfit that wanders over seconds, no trend): the null must keep it
    slow = signal.filtfilt(*signal.butter(2, 0.3 / 50), rng.normal(size=(6400, 6)), axis=0)
    ps = [
        p_of(signal.filtfilt(*signal.butter(2, 0.3 / 50), rng.normal(size=(6400, 6)), axis=0))[1]
        for _ in range(20)
    ]
    assert np.mean(np.array(ps) <= 0.05) <= 0.15  # about 5 % under the null
    noise = ar(rng, (6400, 6), 0.9) + 0.5 * slow / slow.std()
    trend = noise + 0.15 * np.tile(t - t.mean(), 4)[:, None]  # variance 0.15^2 16^2 / 12
    share, p = p_of(trend)
    assert share == pytest.approx(0.48 / 1.73, abs=0.06)
    assert p == pytest.approx(1 / 200)


def test_peak_is_found_on_other_runs_and_coloured_noise_is_not_a_peak():
    rng = np.random.default_rng(6)
    d = design(6, 2000)
    t = np.tile(np.arange(2000) / 200.0, 6)
    noise = ar(rng, (12000, 6), 0.95)
    _, _, p, _, _, _ = peak_test(noise, t, d, n_null=199, rng=rng)
    assert p > 0.01
    phase = np.repeat(rng.uniform(0, 2 * np.pi, 6), 2000)
    tone = noise + 0.3 * np.sin(2 * np.pi * 7.3 * t + phase)[:, None] * [0, 0, 1, 0, 0, 0]
    _, _, p, f_peak, freqs, _ = peak_test(tone, t, d, n_null=199, rng=rng)
    assert p == pytest.approx(1 / 200)
    assert abs(f_peak - 7.3) <= freqs[1] - freqs[0]

"""``periodic``: a narrow spectral peak in the residual (a fan, a structural mode, mains pickup).

The peak is picked on some runs and tested on others (:mod:`tusk.residuals.selection.spectral`);
the nuisance basis has already removed what the model's inputs explain linearly, so a peak that
remains is one that the observations at the same instant do not explain. The share: sin and cos
at the refined frequency, with amplitude and phase per run, fitted on even blocks of each run and
scored on the odd ones. A measurement artefact: the fix is a notch at the frequency, or a
sinusoid fitted and removed per run.

A line that the model's observation carries too (``SENSOR_LINE_DB`` over its neighbourhood at
the same frequency) is not reported: the flow itself oscillates there (shed vortices, a gust),
the probes see it, and the residual's line is the part of that real load the model mispredicts
(the vortex reaches the wing later than the probes); a notch would remove real loads. A rig
vibration loads the balance and no sensor sees it.
"""

from __future__ import annotations

import numpy as np

from ...effects import PERIODIC
from ...runs import WRENCH
from ..selection.blocks import block_coefficients, block_fitted, block_test
from ..selection.spectral import peak_ratio, peak_test, refine_frequency, spectra
from .common import ARTEFACT, Context, Finding

FAMILY = PERIODIC
N_BLOCKS = 16
# a line this high over its neighbourhood in the observation says the flow oscillates (the
# height that makes a residual line clear, Settings.min_line_db's default)
SENSOR_LINE_DB = 10.0


def sinusoid_basis(t: np.ndarray, f_hz: float):
    def basis(s: int, idx: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * f_hz * t[idx]
        return np.column_stack([np.sin(w), np.cos(w)])

    return basis


def full_rate_residual(ctx: Context) -> np.ndarray:
    """Every sample of the standardized residual, each segment's mean removed (a spectrum needs
    the full rate; a narrow peak is not confused with the broadband nuisance)."""
    r = ctx.data.rs.copy()
    for s in range(ctx.design_full.n_segments):
        sl = ctx.design_full.segment(s)
        r[sl] -= r[sl].mean(axis=0)
    return r * ctx.full_weight()[:, None]


def test(ctx: Context, r_analysis: np.ndarray) -> Finding:
    """Tested on every sample of the base residual (the analysis samples may alias a peak);
    the fitted term is handed back on the analysis samples."""
    r = ctx.cache.get((FAMILY, "r"))
    if r is None:
        r = ctx.cache[(FAMILY, "r")] = full_rate_residual(ctx)
    t, design = ctx.data.t, ctx.design_full
    total = float(np.sum(r**2))
    stat, null, p, f_peak, freqs, power = peak_test(r, t, design, n_null=ctx.n_null, rng=ctx.rng)
    scan = {"freqs_hz": freqs.tolist(), "power": power.tolist(), "peak_log_ratio": stat}
    if not np.isfinite(f_peak):
        return Finding(
            FAMILY,
            ARTEFACT,
            0.0,
            np.zeros(6),
            1.0,
            null,
            {"not_tested": "runs too short for a spectrum"},
            np.zeros_like(r_analysis),
            {},
            scan,
            statistic=stat,
        )
    f_hat = refine_frequency(r, t, design, f_peak, 2 * (freqs[1] - freqs[0]), n=161)
    basis = sinusoid_basis(t, f_hat)
    share, per_ch, _, _ = block_test(basis, r, design, total, n_blocks=N_BLOCKS)
    coef = block_coefficients(basis, r, design)  # (S, 2, C)
    weights = ctx.run_weight[design.run][:, None]
    amp = np.median(np.hypot(coef[:, 0], coef[:, 1]) / weights, axis=0) * ctx.data.scale
    params = {
        "frequency_hz": f_hat,
        "amplitude": dict(zip(WRENCH, amp.tolist(), strict=True)),
        "fix": f"--augment: a {f_hat:.2f} Hz sinusoid is fitted and removed per run from "
        "the recorded wrench (not onboard: a correction of recorded data); or notch it",
    }
    fitted = ctx.thin(block_fitted(basis, r, design, n_blocks=N_BLOCKS))
    finding = Finding(
        FAMILY,
        ARTEFACT,
        share,
        per_ch / np.sum(r**2, axis=0),
        p,
        null,
        params,
        fitted,
        {"frequency_hz": f_hat},
        scan,
        statistic=stat,
    )
    finding.line_db = float(10 * np.log10(np.e) * stat)  # stat is a natural log power ratio
    params["line_height_db"] = finding.line_db
    key = (FAMILY, "observation line", f_hat)  # the same base residual in every step
    if key not in ctx.cache:
        ctx.cache[key] = sensor_line_db(ctx, f_hat)
    seen_db, column = ctx.cache[key]
    params["observation_line_db"] = seen_db
    if seen_db >= SENSOR_LINE_DB:
        finding.unresolved = (
            f"the model's observation carries the same {f_hat:.2f} Hz line ({seen_db:.1f} dB over "
            f"its neighbourhood, in {column}): the flow oscillates there (shed vortices, a "
            "gust) and the sensors see it, not a vibration of the balance; a notch would remove "
            "real loads"
        )
    return finding


def sensor_line_db(ctx: Context, f_hz: float) -> tuple[float, str]:
    """The height [dB] of the observation's spectrum at ``f_hz`` (+-1 bin) over its
    neighbourhood, the largest over its columns, and that column's name. One column at a time
    (the observation of a long campaign is large)."""
    o, t, design = ctx.data.o, ctx.data.t, ctx.design_full
    names = list(getattr(ctx.model, "obs_names", None) or [])
    best, where = -np.inf, ""
    for c in range(o.shape[1]):
        freqs, power, weight = spectra(o[:, c : c + 1], t, design)
        mean = np.tensordot(weight / weight.sum(), power, axes=1)
        k = int(np.argmin(np.abs(freqs - f_hz)))
        ratio = peak_ratio(mean)[max(k - 1, 0) : k + 2, 0].max()
        if ratio > best:
            best, where = float(ratio), names[c] if c < len(names) else f"observation {c}"
    return float(10 * np.log10(np.e) * best), where

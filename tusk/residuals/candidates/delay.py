"""``measurement-delay``: the wrench stream is shifted in time against the sensor and command
streams (a clock offset, a buffered balance).

If the balance reports y_true(t - d), the residual is about yhat(t - d) - yhat(t): the model's
own prediction, delayed. Features: that difference, one coefficient per channel, for every delay
d of a grid from -160 to +160 ms (d > 0: the wrench lags). The grid search is part of the null.
The fix is not a model term but preprocessing: compare the model with y(t + d).

This is the time-alignment check the diagnosis runs first: it shifts the wrench against every
other stream at once, while actuator dynamics shift the commands alone and sensor dynamics the
observations alone, so the three explanations compete on held-out runs.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

from ...effects import MEASUREMENT_DELAY
from ..actuator import delayed
from ..selection.nulltest import fit_coefficients
from .actuator import GAIN_RANGE, weighted_gain
from .common import ARTEFACT, Context, Finding

FAMILY = MEASUREMENT_DELAY
_STEPS_MS = (2.5, 5, 10, 15, 20, 30, 40, 60, 80, 120, 160)
GRID_S = tuple(sorted([-s / 1000 for s in _STEPS_MS] + [s / 1000 for s in _STEPS_MS]))


def features(view, delay_s: float) -> np.ndarray:
    """yhat_s(t - d) - yhat_s(t), (n, 6, 1) [N, N m], from the prediction at the low-passed
    observation (so that the feature does not carry the sensor noise of this instant)."""
    return (delayed(view.t, view.yhat_s, delay_s) - view.yhat_s)[:, :, None]


def shifted_wrench(data, delay_s: float) -> np.ndarray:
    """The measured wrench at t + d, run by run, every sample (N, 6) [N, N m]."""
    parts = [
        delayed(data.t[data.run_slice(i)], data.y[data.run_slice(i)], -delay_s)
        for i in range(data.n_runs)
    ]
    return np.concatenate(parts)


def edge_mask(data, margin_s: float) -> np.ndarray:
    """(N,) False within ``margin_s`` of each run's ends (where a shifted stream is held)."""
    keep = np.ones(len(data.t), bool)
    for i in range(data.n_runs):
        t = data.t[data.run_slice(i)]
        keep[data.run_slice(i)] = (t - t[0] >= margin_s) & (t[-1] - t >= margin_s)
    return keep


def scan(ctx: Context, r: np.ndarray, delays_s) -> np.ndarray:
    """Sum of squares of the residual when the wrench is compared at t + d (exact: no fit, no
    coefficient), what earlier selected effects explained taken off. Away from the run ends."""
    explained = ctx.remove(ctx.rs) - r
    keep = ctx.thin(edge_mask(ctx.data, float(np.max(np.abs(delays_s)))))
    yhat = ctx.thin(ctx.data.yhat) / ctx.data.scale
    w = ctx.weight[:, None]
    out = []
    for dly in delays_s:
        res = ctx.remove(w * (ctx.thin(shifted_wrench(ctx.data, dly)) / ctx.data.scale - yhat))
        res -= explained
        out.append(float(np.sum(res[keep] ** 2)))
    return np.array(out)


def estimate(ctx: Context, r: np.ndarray, grid) -> float:
    """The delay that minimizes the direct scan, refined between grid neighbours."""
    grid = np.asarray(grid)
    full = np.concatenate([grid, [0.0]])
    sse = scan(ctx, r, full)
    g = int(np.argmin(sse[:-1]))
    lo, hi = grid[max(g - 1, 0)], grid[min(g + 1, len(grid) - 1)]
    if sse[-1] <= sse[g]:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    opt = minimize_scalar(
        lambda d: scan(ctx, r, [d])[0], bounds=(lo, hi), method="bounded", options={"xatol": 2e-4}
    )
    return float(opt.x)


def sensor_alignment(ctx: Context, *, max_s: float = 0.16, step_s: float = 0.0025) -> dict:
    """How well the sensors alone (the model's observation, high-passed at 0.5 Hz) explain the
    high-passed wrench compared at t + d, for d on a fine grid: a clock offset of the balance
    moves the best d away from zero, servo dynamics do not (the taps and the wrench both follow
    the applied deflection). Least squares per channel on the analysis samples, run-weighted.
    """
    if "alignment" in ctx.cache:
        return ctx.cache["alignment"]
    from .common import smooth

    d = ctx.data
    o_parts, y_full = [], []
    for i, v in enumerate(ctx.views):
        k = ctx.analysis.strides[i]
        o_hp = v.o - smooth(v.t, v.o, cutoff_hz=0.5)
        o_parts.append(o_hp[::k])
        y = d.y[d.run_slice(i)] / d.scale
        # a channel's samples contiguous: what np.interp reads, once, not at every delay
        y_full.append(np.ascontiguousarray((y - smooth(v.t, y, cutoff_hz=0.5)).T))
    w = ctx.weight[:, None]
    o = np.concatenate(o_parts) * w
    o = o / (o.std(axis=0) + 1e-12)
    g = o.T @ o
    g[np.diag_indices_from(g)] += 1e-6 * np.trace(g) / len(g)
    g_inv = np.linalg.inv(g)
    grid = np.arange(-max_s, max_s + step_s / 2, step_s)
    keep = ctx.thin(edge_mask(d, max_s))
    ok = o[keep]  # the same rows at every delay
    r2 = []
    for dly in grid:
        parts = []
        for i, v in enumerate(ctx.views):
            k = ctx.analysis.strides[i]
            ts = v.t[::k]
            parts.append(
                np.column_stack([np.interp(ts + dly, v.t, y_full[i][c]) for c in range(6)])
            )
        y = np.concatenate(parts) * w
        y = y[keep]
        h = ok.T @ y
        r2.append(float(np.sum(h * (g_inv @ h)) / np.sum(y**2)))
    r2 = np.array(r2)
    out = {
        "delay_s": grid.tolist(),
        "r2": r2.tolist(),
        "best_s": float(grid[int(np.argmax(r2))]),
        "r2_at_zero": float(r2[np.argmin(np.abs(grid))]),
        "r2_best": float(r2.max()),
    }
    ctx.cache["alignment"] = out
    return out


def test(ctx: Context, r: np.ndarray, *, grid=GRID_S) -> Finding:
    grid = np.asarray(grid)

    def make(g: int) -> np.ndarray:
        d = float(grid[g])
        return ctx.perp(
            (FAMILY, d),
            lambda: ctx.standardized(ctx.concat(lambda v: features(v, d)), in_place=True),
        )

    res = ctx.shift_test(make, len(grid), r, perp=True)
    d_hat = estimate(ctx, r, grid)
    finding = Finding.of_shift(
        FAMILY,
        ARTEFACT,
        res,
        _parameters(d_hat),
        ctx.fitted(make(res.best), r, perp=True),
        {"delay_s": d_hat},
        scan={
            "delay_s": grid.tolist(),
            "held_out_share": res.grid_share.tolist(),
            "sensor_alignment": sensor_alignment(ctx),
        },
    )
    dt = ctx.sample_period_s
    if abs(d_hat) < dt:
        # a shift of less than one sample is the balance's bandwidth, not a shifted stream
        finding.unresolved = (
            f"delay {1000 * d_hat:.2f} ms is under one sample period ({1000 * dt:.2f} ms)"
        )
    else:
        # a shifted stream shifts the whole wrench: the feature's coefficient is near 1
        x = ctx.standardized(ctx.concat(lambda v: features(v, d_hat)))
        finding.refined_share = ctx.held_out_share(x, r)
        gain = fit_coefficients(ctx.remove(x), r, ridge=ctx.ridge)[:, 0]
        g = weighted_gain(gain, res.share_per_channel)
        finding.parameters["gain_per_channel"] = gain.tolist()
        if not GAIN_RANGE[0] <= g <= GAIN_RANGE[1]:
            finding.unresolved = (
                f"the shifted part is {g:.2f} of the predicted wrench, not all "
                "of it: a dynamic of part of the load, not a shifted stream"
            )
    return finding


def _parameters(d: float) -> dict:
    direction = "wrench lags the other streams" if d > 0 else "wrench leads the other streams"
    return {
        "delay_s": d,
        "direction": direction,
        "fix": f"--augment: the model's wrench is delayed by {d * 1000:.1f} ms to match the "
        "balance stream (recorded runs; onboard nothing to fix: the loop does not read the "
        "balance); or shift the balance stream",
    }

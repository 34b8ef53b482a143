"""``sensor-dynamics``: the observations lag the flow (tubing lag in the pressure lines).

A first-order lag with time constant tau on a pressure line is undone exactly by
p_true = p + tau dp/dt, so the residual is about sum_i tau_i J_i dp_i/dt, J_i the model's
sensitivity to pressure column i. Features: for each pressure column the model reads, its
sensitivity d yhat / d p_i (finite differences through the model's own probe calibration, so
any observation pipeline works) times dp_i/dt, with one coefficient per column shared by the six
channels: the coefficients are the per-column lags [s]. dp/dt is taken after a zero-phase
low-pass, which adds no lag of its own; its cutoff (3-24 Hz) is searched by the test.
"""

from __future__ import annotations

import numpy as np

from ...effects import SENSOR_DYNAMICS
from ...runs import PROBE_PORTS, TAPS
from ..base import predict_run
from ..selection.nulltest import fit_coefficients
from .common import MODEL_TERM, Context, Finding, RunView, not_applicable, smooth

FAMILY = SENSOR_DYNAMICS
# dp/dt is taken after a zero-phase low-pass; the cutoff trades noise (which biases the lags
# low, errors in variables) against bandwidth, so it is a grid the test searches (null included)
CUTOFFS_HZ = (3.0, 6.0, 12.0, 24.0)


def smooth_derivative(t: np.ndarray, x: np.ndarray, *, cutoff_hz: float = 20.0) -> np.ndarray:
    """dx/dt after a zero-phase low-pass: an odd kernel, so it is uncorrelated with the noise of
    the same instant."""
    return np.gradient(smooth(t, x, cutoff_hz=cutoff_hz), t, axis=0)


def pressure_columns(ctx: Context) -> list[str]:
    cols = [c for c in (*PROBE_PORTS, *TAPS) if c in ctx.model.input_columns]
    return [c for c in cols if all(c in v.run for v in ctx.views)]


def sensitivity(view: RunView, cols: list[str], stride: int = 1) -> np.ndarray:
    """d yhat / d p_c (n / stride, 6, k) by finite differences through the model's own
    observation, on every ``stride``-th sample (the observation is taken per sample), kept in
    float32: 408 bytes a sample for 17 columns, the largest array a run's view keeps, and the
    features it makes are kept in float32 after the nuisance removal anyway."""
    key = ("sensitivity", tuple(cols), stride)
    if key not in view._cache:
        thin = view.run.slice(slice(None, None, stride))
        base, u = view.yhat[::stride], view.u[::stride]
        out = np.empty((len(base), 6, len(cols)), np.float32)
        for j, c in enumerate(cols):
            h = 1e-3 * (float(np.std(view.run[c])) + 1.0)  # [Pa]
            moved = thin.with_columns(**{c: thin[c] + h})
            out[:, :, j] = (predict_run(view.model, moved, u=u) - base) / h
        view._cache[key] = out
    return view._cache[key]


def rates(view: RunView, cols: list[str], cutoff_hz: float, stride: int = 1) -> np.ndarray:
    """(n / stride, k) smoothed rates dp/dt [Pa/s] of the columns (taken at the full rate)."""
    return rates_of(view.run, cols, cutoff_hz)[::stride]


def rates_of(run, cols: list[str], cutoff_hz: float) -> np.ndarray:
    """(n, k) smoothed rates dp/dt [Pa/s] of a run's columns (what the de-lag multiplies)."""
    # all columns in one filter pass (the same arithmetic per column as one at a time)
    return smooth_derivative(run["t_s"], run.matrix(cols), cutoff_hz=cutoff_hz)


def term_features(view: RunView, term: dict, *, stride: int = 1) -> tuple[np.ndarray, bool]:
    """(n / stride, 6, k): the model's sensitivity to each column times the column's rate,
    coefficients (the lags [s]) shared by the channels."""
    cols = term["columns"]
    x = sensitivity(view, cols, stride) * rates(view, cols, term["cutoff_hz"], stride)[:, None, :]
    return x, True


def test(ctx: Context, r: np.ndarray) -> Finding:
    cols = pressure_columns(ctx)
    if not cols:
        return not_applicable(FAMILY, MODEL_TERM, "the model reads no pressure columns", len(r))
    terms = [{"columns": cols, "cutoff_hz": f} for f in CUTOFFS_HZ]

    b = ctx.analysis.bounds

    def part(g: int, i: int) -> np.ndarray:  # run i, standardized (as r is) and weighted
        x = term_features(ctx.views[i], terms[g], stride=ctx.analysis.strides[i])[0]
        x /= ctx.data.scale[:, None]
        x *= ctx.weight[b[i] : b[i + 1], None, None]
        return x

    def make(g: int) -> np.ndarray:
        return ctx.perp_runs((FAMILY, g), lambda i: part(g, i))

    res = ctx.shift_test(make, len(terms), r, shared=True, perp=True)
    term = terms[res.best]
    x = make(res.best)
    lags = fit_coefficients(x, r, shared=True, ridge=ctx.ridge)
    per_port = dict(zip(cols, (float(v) for v in lags), strict=True))
    groups = {}
    for name, members in (
        ("probe0", PROBE_PORTS[:5]),
        ("probe1", PROBE_PORTS[5:]),
        ("taps", TAPS),
    ):
        vals = [per_port[c] for c in members if c in per_port]
        if vals:
            groups[name] = float(np.median(vals))
    params = {
        "lag_s": float(
            np.median([per_port[c] for c in cols if c in PROBE_PORTS] or list(per_port.values()))
        ),
        "lag_s_per_group": groups,
        "lag_s_per_column": per_port,
        "derivative_cutoff_hz": term["cutoff_hz"],
        "fix": "--augment: the pressures are de-lagged, p + lag dp/dt per column (recorded "
        "runs; not per onboard frame, which has no history); shorter or wider tubing",
    }
    finding = Finding.of_shift(
        FAMILY, MODEL_TERM, res, params, ctx.fitted(x, r, shared=True, perp=True), term
    )
    _release_sensitivities(ctx, cols)
    if params["lag_s"] <= 0:
        # a tube delays the pressure, it cannot lead the flow: a negative lag says the wrench
        # lags the pressures (unsteady lift, the balance's own dynamics, a shifted stream)
        finding.unresolved = (
            f"the tubing lag comes out negative ({1000 * params['lag_s']:.1f}"
            " ms): the wrench lags the pressures, not the pressures the flow"
        )
    return finding


def _release_sensitivities(ctx: Context, cols: list[str]) -> None:
    """Keep the runs' sensitivities for the next selection step only if they fit in the
    context's feature budget (they are 8 bytes x 6 x columns per sample); else free them."""
    keys = [("sensitivity", tuple(cols), int(k)) for k in ctx.analysis.strides]
    if (FAMILY, "sensitivity kept") in ctx.cache:
        return
    size = sum(v._cache[k].nbytes for v, k in zip(ctx.views, keys, strict=True) if k in v._cache)
    if ctx.cached_bytes + size <= ctx.cache_bytes:
        ctx.cached_bytes += size
        ctx.cache[(FAMILY, "sensitivity kept")] = True
        return
    for v, k in zip(ctx.views, keys, strict=True):
        v._cache.pop(k, None)

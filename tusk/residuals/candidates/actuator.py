"""``actuator-dynamics``: the applied deflection is a delayed, lagged, rate-limited or backlashed
copy of the command.

If the surfaces sit at u_a = servo(u) rather than u, the residual is about B(o) (u_a - u), with
B the base model's control matrix. Feature: B(o) (u_a - u) per channel (summed over the
surfaces, which share one servo model), one coefficient per channel (near 1; a model trained on
the same lagged data has a smaller B, so it comes out a little above 1). That is the same
structure as the measurement-delay feature, so the two compete on equal terms. Grid: delay x lag
(48 points), rate limits on a coarser delay x lag subset (48 points) and backlash (4 points);
the grid search is part of the null.

After the test the estimate is refined on all runs: delay and lag continuously, then rate limit
and backlash on a joint grid; rate limit and backlash are kept only when they raise the held-out
share (a servo model no more complex than the data supports).
"""

from __future__ import annotations

import numpy as np

from ...allocation.servo import ServoModel
from ...effects import ACTUATOR_DYNAMICS
from ..actuator import delayed, first_order_lag, rate_and_backlash_runs, servo_response
from ..selection.nulltest import fit_coefficients
from .common import MODEL_TERM, Context, Finding, RunView

FAMILY = ACTUATOR_DYNAMICS
DELAYS_S = (0.0, 0.01, 0.02, 0.035, 0.055, 0.085, 0.13)
LAGS_S = (0.0, 0.015, 0.03, 0.05, 0.08, 0.13, 0.2)
# rate limits and backlash on a coarser (delay, lag) subset: slow servos are often all three
LOOP_DELAYS_S = (0.0, 0.02, 0.055, 0.13)
LOOP_LAGS_S = (0.0, 0.03, 0.08, 0.2)
LOOP_RATES_DPS = (150.0, 60.0, 25.0)
LOOP_BACKLASH = ((0.0, 0.0, 1.0), (0.0, 0.0, 3.0), (0.02, 0.03, 1.0), (0.02, 0.03, 3.0))
REFINE_RATES = (600.0, 400.0, 300.0, 220.0, 160.0, 120.0, 90.0, 65.0, 45.0, 30.0)
REFINE_BACKLASH = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0)


def grid() -> list[ServoModel]:
    pts = [ServoModel(d, lag) for d in DELAYS_S for lag in LAGS_S if d or lag]
    pts += [
        ServoModel(d, lag, rate)
        for d in LOOP_DELAYS_S
        for lag in LOOP_LAGS_S
        for rate in LOOP_RATES_DPS
    ]
    return pts + [ServoModel(d, lag, np.inf, bl) for d, lag, bl in LOOP_BACKLASH]


def features_from_applied(view: RunView, applied: np.ndarray) -> np.ndarray:
    """B(o) (u_applied - u): (n, 6, 1) [N, N m]."""
    return np.einsum("ncj,nj->nc", view.b, applied - view.u)[:, :, None]


def term_features(view: RunView, term: dict) -> tuple[np.ndarray, bool]:
    """B (u_applied - u) of the estimated servo, (n, 6, 1), a coefficient per channel."""
    model = ServoModel.from_dict(term["actuator"])
    return features_from_applied(view, servo_response(model, view.t, view.u)), False


def applied_runs(
    views: list[RunView], models: list[ServoModel], strides
) -> list[list[np.ndarray]]:
    """Applied deflections [run][model] (n_i / stride_i, 4); the sequential servo stages of all
    runs and models run in one pass per distinct delay."""
    out = [[None] * len(models) for _ in views]
    loop: dict[float, list[int]] = {}
    for g, mdl in enumerate(models):
        if np.isfinite(mdl.rate_dps) or mdl.backlash_deg > 0:
            loop.setdefault(mdl.delay_s, []).append(g)
            continue
        for i, (v, k) in enumerate(zip(views, strides, strict=True)):
            out[i][g] = first_order_lag(v.t, delayed(v.t, v.u, mdl.delay_s), mdl.lag_s)[::k]
    k_min = int(np.gcd.reduce(np.asarray(strides, dtype=int)))
    for d, idx in loop.items():
        res = rate_and_backlash_runs(
            [v.t for v in views],
            [delayed(v.t, v.u, d) for v in views],
            [models[g].rate_dps for g in idx],
            [models[g].backlash_deg for g in idx],
            [models[g].lag_s for g in idx],
            stride=k_min,
        )
        for i, k in enumerate(strides):
            for j, g in enumerate(idx):
                out[i][g] = res[i][j][:: int(k) // k_min]
    return out


class _Features:
    """Features of many actuator models, built per run, a chunk of models at a time."""

    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx

    def of(self, models: list[ServoModel]) -> list[np.ndarray]:
        """Features of each model on the analysis samples (servo simulated at the full rate)."""
        views, strides = self.ctx.views, self.ctx.analysis.strides
        per_run = applied_runs(views, models, strides)
        thin = [(v.b[::k], v.u[::k]) for v, k in zip(views, strides, strict=True)]
        w = self.ctx.weight[:, None, None]
        out = []
        for g in range(len(models)):
            x = np.concatenate(
                [
                    np.einsum("ncj,nj->nc", b, per_run[i][g] - u)[:, :, None]
                    for i, (b, u) in enumerate(thin)
                ]
            )
            x = self.ctx.standardized(x, in_place=True)
            x *= w
            out.append(x)
            for i in range(len(thin)):  # the applied deflections are not needed again
                per_run[i][g] = None
        return out

    def one(self, model: ServoModel) -> np.ndarray:
        return self.of([model])[0]

    def chunk(self) -> int:
        """Models to simulate at once: what fits the context's feature budget (applied
        deflections of every run and the features of every model of the chunk)."""
        n_max = max(len(v.t) for v in self.ctx.views)
        per_model = 8 * (4 * n_max * len(self.ctx.views) + 6 * len(self.ctx.rs))
        return self.ctx.feature_budget(per_model)

    def gains(self, models: list[ServoModel], r: np.ndarray) -> np.ndarray:
        """In-sample gain of each model's features (for the estimate, not the test)."""
        chunk = self.chunk()
        out = []
        for i in range(0, len(models), chunk):
            out += [self.ctx.gain(x, r, shared=False) for x in self.of(models[i : i + chunk])]
        return np.array(out)


def refine(ctx: Context, r: np.ndarray, start: ServoModel) -> ServoModel:
    """The estimate: delay and lag on local grids around ``start``; then a joint grid of rate
    limits and backlash widths with the delay and lag at, half of and without their values
    (a rate limit or backlash also looks like delay and lag, so all must move together); the
    richer model is kept only if it raises the held-out share."""
    feats = _Features(ctx)
    d, lag = start.delay_s, start.lag_s
    # delay and lag trade against each other along a shallow valley: a local grid, twice
    for step in (0.005, 0.0015):
        ds = np.clip(d + step * np.arange(-3, 4), 0.0, 0.3)
        ls = np.clip(lag + step * np.arange(-3, 4), 0.0, 0.5)
        models = sorted(
            {ServoModel(float(a), float(b)) for a in ds for b in ls},
            key=lambda m: (m.delay_s, m.lag_s),
        )
        gains = feats.gains(models, r)
        d, lag = models[int(np.argmax(gains))].delay_s, models[int(np.argmax(gains))].lag_s
    best = ServoModel(d, lag)
    pairs = sorted({(d, lag), (d, 0.5 * lag), (0.5 * d, lag), (0.0, lag), (d, 0.0), (0.0, 0.0)})
    rate_models = [ServoModel(dd, ll, rate) for dd, ll in pairs for rate in REFINE_RATES]
    bl_models = [ServoModel(dd, ll, np.inf, bl) for dd, ll in pairs for bl in REFINE_BACKLASH]
    g_rate, g_bl = feats.gains(rate_models, r), feats.gains(bl_models, r)
    best_rate, best_bl = rate_models[int(np.argmax(g_rate))], bl_models[int(np.argmax(g_bl))]
    lead = best_rate if g_rate.max() >= g_bl.max() else best_bl
    both = ServoModel(lead.delay_s, lead.lag_s, best_rate.rate_dps, best_bl.backlash_deg)
    options = [best_rate, best_bl, both]
    top = options[int(np.argmax(feats.gains(options, r)))]
    # finer: the grids above are ~30 % apart in rate and 0.25-1 deg in backlash
    fine = (
        [
            ServoModel(top.delay_s, top.lag_s, top.rate_dps * f, top.backlash_deg)
            for f in (0.8, 0.87, 0.93, 1.0, 1.07, 1.15, 1.25)
        ]
        if np.isfinite(top.rate_dps)
        else []
    )
    fine += (
        [
            ServoModel(top.delay_s, top.lag_s, top.rate_dps, top.backlash_deg * f)
            for f in (0.8, 0.9, 1.0, 1.1, 1.2)
        ]
        if top.backlash_deg > 0
        else []
    )
    if fine:
        top = fine[int(np.argmax(feats.gains(fine, r)))]
    if (
        ctx.held_out_share(feats.one(top), r, shared=False)
        > ctx.held_out_share(feats.one(best), r, shared=False) + 0.002
    ):
        best = top
    return best


def weighted_gain(gain: np.ndarray, share_per_channel: np.ndarray) -> float:
    """The per-channel coefficients averaged with the channels' held-out shares as weights."""
    weight = np.maximum(np.asarray(share_per_channel), 0.0)
    if weight.sum() <= 0:
        return float(np.median(gain))
    return float(np.sum(np.asarray(gain) * weight) / weight.sum())


GAIN_RANGE = (0.5, 2.0)


def _unresolved(finding: Finding, ctx: Context, est: ServoModel, share_pc) -> str:
    """Why the estimate is not servo dynamics the data resolve, or "".

    The coefficient of B (u_applied - u) is the share of the control effect that lags. A servo
    delays the deflection itself, so the coefficient is near 1 (a little above: the model was
    trained on the lagged data); a coefficient far below says only part of the control effect
    lags (the unsteady aerodynamics of the surface, Wagner), and in the linear regime it scales
    the grid's time constant, so gain x (delay + lag) under one sample period resolves nothing.
    """
    g = weighted_gain(finding.parameters["gain_per_channel"], share_pc)
    dt = ctx.sample_period_s
    if not (np.isfinite(est.rate_dps) or est.backlash_deg):
        effective = g * (est.delay_s + est.lag_s)
        if effective < dt:
            return (
                f"servo delay + lag of about {1000 * effective:.2f} ms is under one sample "
                f"period ({1000 * dt:.2f} ms)"
            )
    if not GAIN_RANGE[0] <= g <= GAIN_RANGE[1]:
        return (
            f"the lagging part is {g:.2f} of the model's control effect, not all of it: a "
            f"lag of the surfaces' aerodynamics (unsteady lift), not of the servos "
            f"(delay {1000 * est.delay_s:.0f} ms, lag {1000 * est.lag_s:.0f} ms)"
        )
    return ""


def _finish(finding: Finding, ctx: Context, r: np.ndarray, est: ServoModel) -> None:
    """Set the estimate, its coefficients and its out-of-fold fit on ``finding``."""
    x = _Features(ctx).one(est)
    gain = fit_coefficients(ctx.remove(x), r, ridge=ctx.ridge)[:, 0]
    finding.parameters = {
        **est.to_dict(),
        "gain_per_channel": gain.tolist(),
        "fix": "--augment: the model sees the estimated applied deflection (recorded runs); "
        "onboard the controller uses the servo estimate (JSON servo: the MPC's plant, or "
        "tusk.residuals.LagAwareCommander)",
    }
    finding.term = {"actuator": est.to_dict()}
    finding.fitted = ctx.fitted(x, r, shared=False)


def test(ctx: Context, r: np.ndarray) -> Finding:
    pts = grid()
    feats = _Features(ctx)
    loop_idx = [i for i, m in enumerate(pts) if np.isfinite(m.rate_dps) or m.backlash_deg > 0]

    pending: dict[int, np.ndarray] = {}  # simulated in the current chunk, not kept

    def make(g: int) -> np.ndarray:
        if g in loop_idx:  # sequential servo stages: simulated a chunk of models at a time
            key = (FAMILY, g)
            if key not in ctx.cache and g not in pending:
                todo = [i for i in loop_idx[loop_idx.index(g) :] if (FAMILY, i) not in ctx.cache]
                todo = todo[: feats.chunk()]
                for i, x in zip(todo, feats.of([pts[i] for i in todo]), strict=True):
                    x = ctx.keep((FAMILY, i), x.astype(np.float32))  # while the budget lasts
                    if (FAMILY, i) not in ctx.cache:
                        pending[i] = x
            x = ctx.cache[key] if key in ctx.cache else pending.pop(g)
            return np.asarray(x, dtype=float)
        return feats.one(pts[g])

    res = ctx.shift_test(make, len(pts), r, shared=False)
    grid_best = pts[res.best]
    scan = {"grid": [m.to_dict() for m in pts], "held_out_share": res.grid_share.tolist()}
    finding = Finding.of_shift(FAMILY, MODEL_TERM, res, {}, np.zeros_like(r), {}, scan)
    _finish(finding, ctx, r, grid_best)

    def refine_finding() -> None:
        start = grid_best
        if np.isfinite(start.rate_dps) or start.backlash_deg:
            start = ServoModel(0.0, 0.0)
        est = refine(ctx, r, start)
        _finish(finding, ctx, r, est)
        finding.unresolved = _unresolved(finding, ctx, est, res.share_per_channel)
        finding.refined_share = ctx.held_out_share(feats.one(est), r)

    finding.refine = refine_finding
    return finding

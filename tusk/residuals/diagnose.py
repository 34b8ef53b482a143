"""The diagnosis: test every family, select effects forward, decide the verdict.

1. Residual of the base model on the diagnosis runs, standardized per channel; the nuisance basis
   (what the model's own inputs explain, per-run means included) is removed.
2. Every family is fitted on some runs and scored on the others, with its own null (grid search
   or peak picking included).
3. A family passes when the smaller of its two p-values (the aggregate share, the largest
   one-channel share) is at most alpha / 2m (Bonferroni over both statistics of the m families
   tested in that step) and it explains at least ``min_share`` of the residual variance on
   held-out data, in all or in one channel (not counting the channels where every airframe has
   the effect: a finding's ``immaterial_channels``). A family whose addition would raise the
   held-out RMSE in physical units is not claimed. Of the passing families the one that
   explains most is selected, its out-of-fold fit is removed, and the remaining families are
   tested again, up to ``max_effects``.
4. Time alignment: measurement-delay (the wrench shifted against every other stream) and
   actuator-dynamics (the commands alone delayed and lagged) are both tested in every step and
   compete on held-out share, so a clock offset is not taken for servo lag. When the loser still
   explains within 10 % of the winner's share, the data cannot tell them apart, and the effect
   says so (``ambiguous_with``).
5. The verdict is the first selected family, or ``none``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..progress import Progress
from ..runs import Run
from .base import BaseModel, as_base_model
from .candidates import actuator, delay, drift, nonlinear, periodic, sensor, unused
from .candidates.common import Context, Finding, channel_names
from .heap import large_arrays_on_heap
from .residual import Nuisance, ResidualData, analysis_grid, compute_residuals, make_design
from .selection.nulltest import draw_shifts
from .threads import single_blas_thread

FAMILY_TESTS = {
    delay.FAMILY: delay.test,
    actuator.FAMILY: actuator.test,
    sensor.FAMILY: sensor.test,
    nonlinear.FAMILY: nonlinear.test,
    unused.FAMILY: unused.test,
    periodic.FAMILY: periodic.test,
    drift.FAMILY: drift.test,
}
FAMILIES = tuple(FAMILY_TESTS)
COMPETING = {delay.FAMILY: actuator.FAMILY, actuator.FAMILY: delay.FAMILY}


@dataclass
class Settings:
    """Decision rules (documented in docs/diagnosis.md)."""

    alpha: float = 0.05
    min_share: float = 0.10
    n_null: int = 300
    max_effects: int = 3
    ridge: float = 1e-3
    nuisance: bool = True
    seed: int = 0
    families: tuple[str, ...] = FAMILIES
    ambiguity: float = 0.10
    channel_floor: float = 0.05
    analysis_rate_hz: float = 100.0
    min_line_db: float = 10.0
    cache_mb: float = 512.0  # features kept between steps; past it rebuilt (same values)

    def check(self) -> None:
        unknown = set(self.families) - set(FAMILIES)
        if unknown:
            raise ConfigError("families", f"unknown {sorted(unknown)}; known: {FAMILIES}")
        need = int(np.ceil(2 * len(self.families) / self.alpha))
        if self.n_null < need:
            raise ConfigError(
                "n_null",
                f"{self.n_null} null draws cannot reach p <= alpha / (2 m)"
                f" = {self.alpha / (2 * len(self.families)):.4f} (two statistics "
                f"per family); use at least {need}",
            )
        if not 0 < self.alpha < 1 or self.min_share < 0:
            raise ConfigError("alpha", "alpha must be in (0, 1) and min_share >= 0")


@dataclass
class Effect:
    """A selected effect."""

    finding: Finding
    channels: list[str]
    step: int
    ambiguous_with: str | None = None

    @property
    def family(self) -> str:
        return self.finding.family

    def __repr__(self) -> str:
        f = self.finding
        return (
            f"Effect({f.family!r}, share={100 * f.share:.1f} %, p={f.p_value:.3g}, "
            f"channels={self.channels})"
        )


@dataclass(repr=False)
class Diagnosis:
    """The outcome: verdict, selected effects, every test of every step, and the data."""

    verdict: str
    effects: list[Effect]
    steps: list[dict[str, Finding]]
    settings: Settings
    data: ResidualData
    context: Context
    notes: list[str] = field(default_factory=list)

    def __repr__(self) -> str:  # the data and the context hold megabytes: leave them out
        return (
            f"Diagnosis(verdict={self.verdict!r}, effects={self.effects!r}, "
            f"steps={len(self.steps)}, runs={self.data.n_runs}, samples={len(self.data.t)})"
        )

    @property
    def servo(self):
        """The actuator-dynamics estimate as a :class:`~tusk.allocation.servo.ServoModel`
        (``source`` "diagnosis"), or None."""
        from ..allocation.servo import ServoModel

        for e in self.effects:
            if e.family == actuator.FAMILY:
                return ServoModel.from_dict(e.finding.term["actuator"], source="diagnosis")
        return None


def significant(f: Finding, m: int, s: Settings) -> bool:
    """Significant and material, on held-out data.

    Two statistics per family, so Bonferroni over 2 m tests: the aggregate share (all channels,
    standardized) and the largest share of one channel's residual (the pick of the channel is in
    its null). Material: at least ``min_share`` of one channel's residual variance (an effect
    that explains a large part of one channel is material for that channel, however little it
    adds to the others), or a narrow line ``min_line_db`` above its neighbourhood (a line
    carries little broadband variance however clear it is).
    """
    p = min(f.p_value, f.p_channel if f.p_channel is not None else 1.0)
    if p > p_threshold(f, m, s):
        return False
    material = max(f.share, f.top_channel_share) >= s.min_share
    return material or (f.line_db is not None and f.line_db >= s.min_line_db and f.share > 0)


def materiality_rules(s: Settings) -> list[str]:
    """The rules that decided which findings are effects, in words (the report states them)."""
    m = len(s.families)
    return [
        f"significant: the smaller of the two p-values (aggregate share, largest one-channel "
        f"share) at most alpha / (2 m) = {s.alpha:g} / {2 * m} = {s.alpha / (2 * m):.4g} "
        f"({m} families in the first step; fewer in later ones)",
        f"material: at least {100 * s.min_share:g} % of the held-out residual variance, of all "
        f"channels together or of any one channel",
        f"a narrow line is material at {s.min_line_db:g} dB over its neighbourhood, unless "
        f"the model's observation carries it too ({periodic.SENSOR_LINE_DB:g} dB): that is flow "
        "the sensors see (shed vortices, a gust), not a vibration of the balance",
        "an odd control nonlinearity whose effectiveness at 20 deg is within ordinary surface "
        f"fading ({nonlinear.ORDINARY_FADING[0]:g}-{nonlinear.ORDINARY_FADING[1]:g} of the "
        "small-deflection control power, median over the surfaces) is not reported (every "
        "surface fades so, and a model affine in u cannot hold it); the even part is then "
        "tested on its own",
        "an even control nonlinearity's share of Fx or Tz alone does not count (every surface's "
        "deflection drag is even in it)",
        "an estimate the data do not resolve is not reported: a delay or servo lag under one "
        "sample period, a servo or delay coefficient outside "
        f"{actuator.GAIN_RANGE[0]:g}-{actuator.GAIN_RANGE[1]:g}, a negative tubing lag",
        "an effect whose addition raises the held-out RMSE (6-D, physical units) is not claimed",
        f"at most {s.max_effects} effects, the one that explains most first",
    ]


def p_threshold(f: Finding, m: int, s: Settings) -> float:
    """The p-value ``f`` must reach: alpha over the tests of the step (m families, two
    statistics each where the per-channel share was tested)."""
    return s.alpha / (2 * m if f.p_channel is not None else m)


def passes(f: Finding, m: int, s: Settings) -> bool:
    """:func:`significant`, and the estimate is one the data resolve (``f.unresolved`` empty;
    known only after ``f.refine``)."""
    return significant(f, m, s) and not f.unresolved


def _compared_share(f: Finding) -> float:
    return f.share if f.refined_share is None else f.refined_share


def _time_alignment(best: Finding, rival: Finding) -> tuple[Finding, Finding, str]:
    """Measurement delay and actuator dynamics explain about as much: decide by the alignment
    of the wrench with the sensor streams. A clock offset shifts the wrench against the sensors
    too; servo dynamics leave the wrench in step with the taps (both follow the applied
    deflection). The wrench is taken for shifted when the sensors fit it best at a shift of the
    same sign as the delay estimate and at least half its size."""
    dly = best if best.family == delay.FAMILY else rival
    act = rival if dly is best else best
    d_hat = float(dly.parameters["delay_s"])
    align = dly.scan.get("sensor_alignment", {})
    d_sensor = float(align.get("best_s", 0.0))
    shifted = (
        d_hat != 0 and np.sign(d_sensor) == np.sign(d_hat) and abs(d_sensor) >= 0.5 * abs(d_hat)
    )
    verdict = "the wrench stream is shifted" if shifted else "the wrench is in step with them"
    chosen, other = (dly, act) if shifted else (act, dly)
    note = (
        f"measurement-delay ({100 * dly.share:.1f} %) and actuator-dynamics "
        f"({100 * act.share:.1f} %) explain about as much; the sensors fit the wrench best "
        f"at {1000 * d_sensor:+.1f} ms against a delay estimate of {1000 * d_hat:+.1f} ms, "
        f"so {verdict}: {chosen.family}"
    )
    return chosen, other, note


def diagnose(
    model,
    runs: Sequence[Run],
    *,
    settings: Settings | None = None,
    exclude_columns: Sequence[str] = (),
    include_columns: Sequence[str] = (),
    quiet: bool = True,
    executor=None,
) -> Diagnosis:
    """Diagnose the residual of ``model`` on ``runs`` (runs it was not trained on).

    Parameters
    ----------
    model : a :class:`~tusk.residuals.base.BaseModel`, or a ``tusk.learning`` model.
    runs : the diagnosis runs (each with the model's input columns and the wrench).
    settings : decision rules; defaults of :class:`Settings`.
    exclude_columns : logged columns the unused-channel family must not consider.
    include_columns : reference columns (rig attitude, tunnel speed) it should consider.
    quiet : no progress display.
    executor : a :class:`tusk.executor.Executor` (left open) that runs the null tests of every
        family's parameter grid, a grid point per task; None: all in this process. The null
        draws are drawn from ``settings.seed`` before, so the diagnosis is the same on any
        executor and any number of workers.
    """
    with single_blas_thread(), large_arrays_on_heap():
        return _diagnose(
            model,
            runs,
            settings or Settings(),
            tuple(exclude_columns),
            tuple(include_columns),
            quiet,
            executor,
        )


def _diagnose(
    model,
    runs: Sequence[Run],
    s: Settings,
    exclude_columns: tuple,
    include_columns: tuple,
    quiet: bool,
    executor,
) -> Diagnosis:
    s.check()
    model: BaseModel = as_base_model(model)
    data = compute_residuals(model, runs)
    analysis = analysis_grid(data, rate_hz=s.analysis_rate_hz)
    design = make_design(analysis.bounds, seed=s.seed)
    rng = np.random.default_rng(s.seed)
    ctx = Context(
        model,
        data,
        analysis,
        design,
        make_design(data.bounds, seed=s.seed),
        None,
        draw_shifts(design, s.n_null, rng),
        rng,
        s.ridge,
        tuple(exclude_columns),
        tuple(include_columns),
        cache_bytes=s.cache_mb * 1e6,
        executor=executor,
    )
    if s.nuisance:
        ctx.nuisance = Nuisance(data, analysis, weight=ctx.weight)
    r = ctx.remove(ctx.rs)
    remaining = list(s.families)
    notes: list[str] = []
    noted: set = set()  # the families (and what they set aside) that have their note
    effects: list[Effect] = []
    steps: list[dict[str, Finding]] = []
    with Progress(s.max_effects * len(remaining), "diagnose", quiet=quiet) as bar:
        for step in range(s.max_effects):
            found = {}
            for fam in remaining:
                found[fam] = FAMILY_TESTS[fam](ctx, r)
                bar.update(detail=fam)
            steps.append(found)
            m = len(found)
            for f in found.values():  # the estimate decides whether the effect is resolved
                set_aside = f.parameters.get("set_aside")  # what a family set aside, and why
                if set_aside and (f.family, "set aside") not in noted:
                    noted.add((f.family, "set aside"))
                    notes.append(f"{f.family}: {set_aside}")
                if not significant(f, m, s):
                    continue
                if f.refine is not None:
                    f.refine()
                    f.refine = None
                if f.unresolved and f.family not in noted:
                    noted.add(f.family)
                    notes.append(
                        f"{f.family} (held-out share {100 * f.share:.1f} %, p "
                        f"{f.p_value:.3g}) is not reported: {f.unresolved}"
                    )
            passing = [f for f in found.values() if passes(f, m, s)]
            chosen = None
            while passing and chosen is None:
                best, ambiguous = _pick(passing, found, m, s, notes)
                candidate = Effect(
                    best,
                    channel_names(best.share_per_channel, floor=s.channel_floor),
                    step,
                    ambiguous,
                )
                harm = _raises_error(ctx, effects, candidate)
                if harm:
                    notes.append(harm)
                    best.unresolved = harm
                    passing = [f for f in passing if f is not best]
                    _drop(best, remaining, ctx)
                else:
                    chosen = candidate
            _release_fits(found, chosen)
            if chosen is None:
                break
            effects.append(chosen)
            r = r - chosen.finding.fitted
            _drop(chosen.finding, remaining, ctx)
            if not remaining:
                break
    verdict = effects[0].family if effects else "none"
    if s.nuisance:
        misfit = 1.0 - float(np.sum(ctx.remove(ctx.rs) ** 2)) / ctx.total_ss
        notes.append(
            f"the base model's own inputs (refit in its class, per-run means "
            f"included) explain {100 * misfit:.1f} % of the residual in-sample; "
            "effects are measured beyond that"
        )
    return Diagnosis(verdict, effects, steps, s, data, ctx, notes)


def _pick(
    passing: list[Finding], found: dict, m: int, s: Settings, notes: list[str]
) -> tuple[Finding, str | None]:
    """The passing family that explains most; measurement delay and actuator dynamics compared
    at their refined estimates and, when they explain about as much, by time alignment."""
    best = max(passing, key=lambda f: f.share)
    rival = found.get(COMPETING.get(best.family, ""), None)
    if rival is None or not any(rival is f for f in passing):
        return best, None
    # compare the two at their refined estimates (the grids differ in resolution)
    best, rival = sorted((best, rival), key=_compared_share, reverse=True)
    if _compared_share(rival) < (1 - s.ambiguity) * _compared_share(best):
        return best, None
    best, rival, note = _time_alignment(best, rival)
    notes.append(note)
    return best, rival.family


def _raises_error(ctx: Context, effects: list[Effect], candidate: Effect) -> str:
    """Why adding ``candidate`` after ``effects`` is not claimed, or "": the base model with the
    effect added must not have a larger held-out RMSE (6-D, physical units, every sample) than
    without it. The tests score the weighted, standardized residual; a term that helps there
    can still raise the physical error where the model compensates part of the effect."""
    from .augment import effects_before_after

    ba = effects_before_after(ctx, [*effects, candidate])
    before = ba.steps[-2]["rmse"]["aggregate"] if effects else ba.rmse_before["aggregate"]
    after = ba.steps[-1]["rmse"]["aggregate"]
    if after <= before:
        return ""
    f = candidate.finding
    return (
        f"{f.family} explains {100 * f.share:.1f} % of the weighted residual (p "
        f"{f.p_value:.3g}) but adding it raises the held-out RMSE from {before:.4g} to "
        f"{after:.4g}: not claimed"
    )


def _release_fits(found: dict[str, Finding], chosen: Effect | None) -> None:
    """Free the out-of-fold fits (N x 6 each) of the step's findings that were not selected:
    only a selected effect's fit is used again, and on a long campaign they add up."""
    for f in found.values():
        if chosen is None or f is not chosen.finding:
            f.fitted = None


def _drop(f: Finding, remaining: list[str], ctx: Context) -> None:
    """Take a selected (or rejected) family out of the next steps; for an unused channel only
    that column (another column may load the balance too)."""
    if f.family == unused.FAMILY and "column" in f.parameters:
        ctx.exclude_columns = (*ctx.exclude_columns, f.parameters["column"])
    elif f.family in remaining:
        remaining.remove(f.family)

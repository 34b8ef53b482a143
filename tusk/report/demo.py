"""``tusk demo``: the whole pipeline on the embedded default, and the report it writes.

Stages (each timed; progress on standard error):

1. generate the ``paper`` campaign in the virtual tunnel (written to ``DIR/campaign``);
2. calibrate the probes in vivo on its calibration runs and score them (Fig. 3 analog);
3. build the observations of the training and validation runs once, for every model;
4. train the five models for every seed and evaluate them (Tables I, II, the B analysis); the
   models go to ``DIR/models`` (``{name}_seed{seed}.safetensors``);
5. force tracking with Affine Sym, Affine and Unstructured (and the tunnel's own quasi-steady
   wrench, the oracle) on every tracking set-up, one round per seed (round r uses the models of
   seed r); round 0's runs go to ``DIR/tracking_runs`` as a campaign (Tables III, IV);
6. the residual-diagnosis section: Affine Sym tracking with servos slower than in its training
   data, diagnosed by :mod:`tusk.residuals` (see :mod:`tusk.report.diagnosis`);
7. the MPC section: one-step against MPC allocation on fast targets through slow servos
   (:mod:`tusk.report.mpc`);
8. figures, ``DIR/report.md`` and ``DIR/results.json``.

Computations are shared: one campaign, one calibration, one set of observations for all models
(:func:`tusk.learning.comparison.compare_arrays`), one set of tracking set-ups.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path

from .. import __version__
from ..controller import ControllerSetup
from ..errors import ConfigError
from ..executor import using
from ..progress import stage
from ..runs import write_campaign, write_json

TRACKED = ("affine-sym", "affine", "unstructured")
CONTROLLER_FILE = "controller.toml"  # the controller set-up the demo flew, in its folder
ORACLE_LABEL = "oracle"
MPC_FULL_S, MPC_QUICK_S = 10.0, 4.0  # the MPC section's set-up length [s]


@dataclass(frozen=True)
class DemoPlan:
    """What the demo runs: ``quick`` (the small campaign, short training, one seed) or full.

    ``track_s``: the tracking set-ups are tracked for their first 20 s in the full demo: one
    whole cycle of the target (the four 5 s Fz steps 0, +, 0, -, two periods of the 0.1 Hz
    sinusoid) where the 30 s set-up would add half a cycle more, and a third less tracking time.
    ``controller``: the controller set-up every model flies (:class:`ControllerSetup`; its
    target rule is ``attitude`` or ``setup``); the demo writes it to ``DIR/controller.toml``.
    """

    quick: bool = False
    seeds: int = 3
    workers: int = 2
    campaign_seed: int = 0
    max_epochs: int = 200
    patience: int = 20
    oracle: bool = True
    track_s: float | None = 20.0
    controller: ControllerSetup = field(default_factory=ControllerSetup)

    @classmethod
    def make(
        cls,
        *,
        quick: bool = False,
        seeds: int | None = None,
        workers: int = 2,
        campaign_seed: int = 0,
        controller: ControllerSetup | None = None,
    ) -> DemoPlan:
        if seeds is not None and seeds < 1:
            raise ConfigError("seeds", f"must be at least 1, got {seeds}")
        controller = controller or ControllerSetup()
        if controller.target_rule == "file":
            raise ConfigError(
                "target.rule",
                'the demo tracks its own campaign\'s set-ups: use "attitude" or "setup"',
            )
        return cls(
            quick=quick,
            seeds=seeds or (1 if quick else 3),
            workers=max(1, workers),
            campaign_seed=campaign_seed,
            max_epochs=60 if quick else 200,
            patience=10 if quick else 20,
            track_s=None if quick else 20.0,
            controller=controller,
        )

    def as_dict(self) -> dict:
        """JSON-ready (the controller as its file's sections)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "controller"}
        return {**d, "controller": self.controller.to_dict(), "controller_file": CONTROLLER_FILE}

    def train_config(self):
        from ..learning import TrainConfig

        return TrainConfig(max_epochs=self.max_epochs, patience=self.patience)


@dataclass
class Stages:
    """Stage headings with their wall time, and the total."""

    total: int
    quiet: bool = False
    times_s: dict = field(default_factory=dict)
    _start: float = field(default_factory=time.perf_counter)

    def begin(self, name: str) -> None:
        self._name, self._t0 = name, time.perf_counter()
        stage(f"[{len(self.times_s) + 1}/{self.total}] {name}", quiet=self.quiet)

    def end(self) -> None:
        self.times_s[self._name] = time.perf_counter() - self._t0

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self._start


def _load() -> list[float]:
    try:
        return list(os.getloadavg())
    except OSError:
        return []


def run_demo(out, *, plan: DemoPlan | None = None, quiet: bool = False, executor=None) -> dict:
    """Run the demo into folder ``out``; returns what ``results.json`` holds.

    ``executor``: a :class:`tusk.executor.Executor` for the campaign, the fits and the tracking
    rounds (left open); default a local pool of ``plan.workers`` processes. The results do not
    depend on it (``results["executor"]`` records it)."""
    from ..calibration import calibrate_campaign, evaluate_campaign
    from ..calibration.figures import plot_campaign_evaluation
    from ..learning import MODEL_NAMES, campaign_arrays
    from ..learning.comparison import compare_arrays
    from ..tracking import (
        campaign_setups,
        tracking_experiment,
        truncated,
        with_target,
        write_tracking_runs,
    )
    from ..tunnel import simulate_campaign
    from .diagnosis import QUICK_TARGETS, diagnosis_section
    from .markdown import paper_claims, report_markdown
    from .mpc import mpc_section_or_note
    from .plots import make_figures

    plan = plan or DemoPlan.make()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan.controller.to_toml(out / CONTROLLER_FILE)  # the set-up every model flies, for reuse
    stages = Stages(7, quiet)
    load_start = _load()
    with using(executor, plan.workers) as pool, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stages.begin("generate the paper campaign in the virtual tunnel")
        campaign = simulate_campaign(
            "paper", seed=plan.campaign_seed, quick=plan.quick, quiet=quiet, executor=pool
        )
        write_campaign(campaign, out / "campaign")
        stages.end()

        stages.begin("calibrate the probes (in vivo, calibration runs)")
        calibration = calibrate_campaign(campaign, seed=0, quiet=quiet)
        cal_eval = evaluate_campaign(calibration, campaign)
        cal_figures = plot_campaign_evaluation(cal_eval, out)
        stages.end()

        stages.begin("observations of the training and validation runs (once for all models)")
        train, val = (
            campaign_arrays(campaign, calibration, role=role, taps=True, purpose="tusk demo")
            for role in ("training", "validation")
        )
        stages.end()

        stages.begin(f"train and evaluate {len(MODEL_NAMES)} models x {plan.seeds} seed(s)")
        comparison = compare_arrays(
            train,
            val,
            seeds=tuple(range(plan.seeds)),
            models=MODEL_NAMES,
            config=plan.train_config(),
            executor=pool,
            model_dir=out / "models",
            calibration=calibration,
            quiet=quiet,
        )
        comparison["campaign"] = campaign.name
        stages.end()

        stages.begin("force tracking in the virtual tunnel")
        model_files = {
            n: [str(out / "models" / f"{n}_seed{s}.safetensors") for s in range(plan.seeds)]
            for n in TRACKED
        }
        sources = dict(model_files)
        if plan.oracle:  # a reference: one round is enough (a sixth less tracking than three)
            sources[ORACLE_LABEL] = [ORACLE_LABEL]
        setups = [
            truncated(s, plan.track_s)  # the target first: it needs the whole schedule
            for s in with_target(campaign_setups(campaign), plan.controller.target_rule)
        ]
        tracking = tracking_experiment(
            sources,
            setups,
            rounds=plan.seeds,
            executor=pool,
            controller=plan.controller,
            keep_runs=lambda label, r, run: r == 0,
            quiet=quiet,
        )
        kept = tracking.pop("runs")
        write_tracking_runs(kept, out / "tracking_runs", name="tracking-round0")
        stages.end()

        stages.begin("residual diagnosis of tracking with slower servos")
        diagnosis = diagnosis_section(
            out=out,
            setups=campaign_setups(campaign) if plan.quick else setups,
            model_file=model_files["affine-sym"][0],
            seed=plan.campaign_seed,
            targets=QUICK_TARGETS if plan.quick else plan.controller.target_rule,
        )
        stages.end()

        stages.begin("MPC allocation through slow servos")
        mpc = mpc_section_or_note(
            out=out,
            model_file=model_files["affine-sym"][0],
            controller=plan.controller,
            duration_s=MPC_QUICK_S if plan.quick else MPC_FULL_S,
        )
        stages.end()

        stages.begin("figures and report")
        results = {
            "tusk_version": __version__,
            "plan": plan.as_dict(),
            "campaign": _campaign_summary(campaign),
            "calibration": {name: r.stats for name, r in cal_eval.items()},
            "comparison": comparison,
            "tracking": tracking,
            "diagnosis": diagnosis["results"],
            "mpc": mpc["results"],
        }
        results["claims"], results["claim_notes"] = paper_claims(results)
        figures = make_figures(
            out,
            results,
            val_runs=campaign.by_role("validation"),
            tracking_runs=kept,
            model_files=model_files,
        )
        figures.update({p.stem: p for p in cal_figures})
        figures.update({p.stem: p for p in mpc["figures"]})
        stages.end()
    results.update(
        figures={k: p.name for k, p in figures.items()},
        notes=sorted(
            {
                f"{w.category.__name__}: {w.message}"
                for w in caught
                if issubclass(w.category, UserWarning)
            }
        ),
        executor=pool.describe(),
        timing_s={**stages.times_s, "total": stages.elapsed_s},
        load_average={"start": load_start, "end": _load()},
        cpu_count=os.cpu_count(),
    )
    (out / "report.md").write_text(
        report_markdown(results, diagnosis["markdown"], mpc["markdown"]), encoding="utf-8"
    )
    write_json(out / "results.json", results)
    if not quiet:
        for name, t in stages.times_s.items():
            stage(f"{t:7.1f} s  {name}")
        stage(f"tusk demo: done in {stages.elapsed_s:.1f} s; report: {out / 'report.md'}")
    return results


def _campaign_summary(campaign) -> dict:
    roles: dict[str, int] = {}
    samples: dict[str, int] = {}
    for r in campaign.runs:
        roles[r.role] = roles.get(r.role, 0) + 1
        samples[r.role] = samples.get(r.role, 0) + len(r)
    return {
        "name": campaign.name,
        "runs": len(campaign.runs),
        "runs_by_role": roles,
        "rows_by_role": samples,
        "seed": campaign.meta.get("seed"),
        "quick": campaign.meta.get("quick"),
    }

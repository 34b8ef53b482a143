"""The tracking experiment: several models, the same allocator, every set-up, several rounds.

Round r runs every set-up with the tunnel seed :func:`~tusk.tracking.loop.round_seed` (setup,
r), so the models of one round meet the same noise, turbulence and vortex shedding, and their
differences are paired. A model may be given one source per round (``tusk demo`` gives the model
trained with seed r to round r), so the spread over rounds covers both training and tunnel
seeds. Runs go to worker processes (``workers``); the results do not depend on their number.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..controller import ControllerSetup
from ..errors import ConfigError
from ..learning.evaluate import speed_key
from ..progress import Progress
from ..runs import CONTROLS, WRENCH, Campaign, Run, write_campaign
from .loop import round_seed, track_run
from .metrics import summarize_rounds, tracking_metrics
from .oracle import ORACLE
from .setups import setup_speed_mps
from .weights import reference_control_power

_MODELS: dict[str, object] = {}  # per process: model file -> loaded model


def _model(source):
    """A model from a source: the ``"oracle"`` name, a model file path or a model object."""
    if isinstance(source, str) and source == ORACLE:
        return ORACLE
    if isinstance(source, (str, Path)):
        key = str(source)
        if key not in _MODELS:
            from ..learning import load_model

            _MODELS[key] = load_model(key)
        return _MODELS[key]
    return source


def _job(args) -> tuple[str, int, Run]:
    label, r, source, setup, controller, config, target = args
    run = track_run(
        _model(source),
        setup,
        controller=controller,
        config=config,
        seed=round_seed(setup, r),
        target=target,
        label=label,
        name=f"{setup.name}_{label}_r{r}",
    )
    run.meta["tracking"]["round"] = r
    run.meta["tracking"]["source"] = str(source) if isinstance(source, (str, Path)) else label
    return label, r, run


def _sources(models: Mapping, rounds: int) -> dict[str, list]:
    """label -> one source per round: a list gives its own rounds, a single source ``rounds``."""
    out = {}
    for label, source in models.items():
        many = isinstance(source, (list, tuple))
        if many and not source:
            raise ConfigError(f"models.{label}", "an empty list of sources; give at least one")
        out[label] = list(source) if many else [source] * rounds
    return out


def tracking_experiment(
    models: Mapping,
    setups: list[Run],
    *,
    rounds: int = 3,
    controller: ControllerSetup | None = None,
    config=None,
    target=None,
    workers: int = 1,
    keep_runs=False,
    quiet: bool = False,
) -> dict:
    """Track every set-up with every model for ``rounds`` rounds and gather the metrics.

    Parameters
    ----------
    models : label -> source, or a list of sources (one per round: its length is that model's
        number of rounds). A source is a model file path (loaded once per worker), a model
        object, or ``"oracle"``.
    setups : tracking set-ups (:mod:`tusk.tracking.setups`).
    rounds : rounds of the models given one source (at least 3 for a mean and std).
    controller : the controller set-up, the same for every model (default
        :class:`~tusk.controller.ControllerSetup`: the ``coefficients`` weights rule).
    config : tunnel config for every run (default each set-up's own ``effects``).
    target : a :class:`~tusk.controller.WrenchTarget` replacing every set-up's own target.
    workers : processes (1: in this one).
    keep_runs : keep the recorded runs in the result's ``"runs"`` (not JSON): True, or a
        predicate ``(label, round, run) -> bool``.
    quiet : no progress display.

    Returns
    -------
    ``models`` -> label -> ``per_round`` (:func:`~tusk.tracking.metrics.tracking_metrics` with
    ``round``) and ``summary`` (mean/std over rounds); ``controller`` (the set-up), ``allocator``
    (speed key -> the W, l0, l1 used there), ``weights_reference`` (the rule's reference
    control power, or None), ``setups``, ``rounds``, ``channels``, ``controls``,
    ``wall_time_s``; and ``runs`` (label -> list) if kept.
    """
    if rounds < 1:
        raise ConfigError("rounds", f"{rounds}; give at least 1")
    start = time.perf_counter()
    controller = controller or ControllerSetup()
    sources = _sources(models, rounds)
    jobs = [
        (label, r, src, s, controller, config, target)
        for label, srcs in sources.items()
        for r, src in enumerate(srcs)
        for s in setups
    ]
    recorded: dict[tuple[str, int], list[Run]] = {}
    keep = keep_runs if callable(keep_runs) else (lambda *_: bool(keep_runs))
    with Progress(len(jobs), "tracking", quiet=quiet) as bar:
        if workers > 1:
            from ..learning.comparison import _pool_context

            with ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context()) as pool:
                for label, r, run in pool.map(_job, jobs):
                    recorded.setdefault((label, r), []).append(run)
                    bar.update(1, run.name)
        else:
            for job in jobs:
                label, r, run = _job(job)
                recorded.setdefault((label, r), []).append(run)
                bar.update(1, run.name)
    result = {"models": {}, "runs": {}}
    for label, srcs in sources.items():
        per_round = []
        for r in range(len(srcs)):
            runs = recorded[label, r]
            per_round.append({"round": r, **tracking_metrics(runs)})
            result["runs"].setdefault(label, []).extend(run for run in runs if keep(label, r, run))
        result["models"][label] = {"per_round": per_round, "summary": summarize_rounds(per_round)}
    if not keep_runs:
        del result["runs"]
    speeds = sorted({setup_speed_mps(s) for s in setups})
    result.update(
        controller=controller.to_dict(),
        allocator={speed_key(v): controller.resolved(v).to_dict() for v in speeds},
        weights_reference=(
            reference_control_power() if controller.weights_rule == "coefficients" else None
        ),
        rounds=rounds,
        setups=[
            {
                "name": s.name,
                "speed_mps": setup_speed_mps(s),
                "stage": s.meta.get("stage"),
                "duration_s": float(s["t_s"][-1] - s["t_s"][0]),
            }
            for s in setups
        ],
        channels=list(WRENCH),
        controls=list(CONTROLS),
        wall_time_s=time.perf_counter() - start,
    )
    return result


def write_tracking_runs(runs: Mapping[str, list[Run]], root, *, name: str = "tracking") -> Path:
    """Write recorded runs (label -> runs) as one campaign folder, for evaluation or diagnosis."""
    flat = [run for label_runs in runs.values() for run in label_runs]
    return write_campaign(Campaign(name, flat, {"generator": "tusk.tracking"}), root)

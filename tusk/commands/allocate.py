"""``tusk allocate bench``: every installed allocation backend on the same problems."""

from __future__ import annotations

import argparse
import importlib

from ..errors import AllocationError

BENCH_HELP = """\
Times every installed backend (or those given with --backends) on one set of problems and checks
it against the exact `box` solver. Problems: the documented random family `tusk-random-1`
(tusk.allocation.family: reference-airframe B, a third each with no bound, rate bounds and
position bounds active), or the terms of a model along recorded runs (--model FILE --data RUNS:
A(o), B(o) at each sample's observation, targets and previous commands by the family's recipe).
Reported per backend: median and p99 microseconds per stateful solve, batched solves per second
(where there is a batched solver), max |u - u_box|, max bound violation of the raw output,
failures, and the ratio to qpsolvers:daqp measured in the same run.

examples:
  tusk allocate bench                                   # 2000 problems, every backend
  tusk allocate bench --problems 5000 --backends box,osqp,qpsolvers:daqp --json bench.json
  tusk allocate bench --model affine_sym.safetensors --data paper-campaign
"""


def register(commands) -> None:
    from . import add_common

    commands.group("allocate", "control allocation: benchmarks of the QP backends")
    p = commands.add(
        "bench",
        "time and check every allocation backend on the same problems",
        group="allocate",
        description=BENCH_HELP,
    )
    p.add_argument(
        "--model",
        metavar="FILE|SPEC",
        help="problem source: a model file from `tusk train` (with --data), or an "
        "object path 'package.module:function' returning (A (N, 6), B (N, 6, 4))",
    )
    p.add_argument(
        "--data",
        metavar="RUNS",
        nargs="+",
        help="with a model file: a campaign folder or run files whose observations "
        "give the terms (default role: tracking runs with sensor columns, else "
        "validation runs)",
    )
    p.add_argument(
        "--problems", metavar="N", type=int, default=2000, help="number of problems (default 2000)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random family (default 0)")
    p.add_argument(
        "--backends", metavar="LIST", help="comma-separated backend names (default: all available)"
    )
    add_common(p)
    p.set_defaults(func=run_bench)


def _terms_from(spec: str, data, n_max: int):
    """``(A, B)``: a model file along recorded runs, or an object path ``module:function``."""
    from pathlib import Path

    if Path(spec).is_file():
        return _terms_along_runs(spec, data, n_max)
    module, _, attr = spec.partition(":")
    if not module or not attr:
        raise AllocationError(
            f"--model '{spec}': no such file, and not an object path 'package.module:function'"
        )
    try:
        source = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise AllocationError(f"--model '{spec}': cannot import ({exc})") from exc
    terms = source() if callable(source) else source
    try:
        A, B = terms
    except (TypeError, ValueError) as exc:
        raise AllocationError(
            f"--model '{spec}': returned {type(terms).__name__}, expected a pair (A, B)"
        ) from exc
    return A, B


def _terms_along_runs(path: str, data, n_max: int):
    """A model's ``affine_terms`` at the observations of recorded runs, evenly thinned to n_max."""
    import numpy as np

    from ..learning import load_model
    from ..runs import PROBE_PORTS, TAPS, read_runs

    if not data:
        raise AllocationError(
            f"--model {path}: a model file needs --data (a campaign or runs "
            "whose observations give A(o), B(o))"
        )
    campaign = read_runs(data[0] if len(data) == 1 else data)
    sensed = [r for r in campaign.runs if all(c in r for c in (*PROBE_PORTS, *TAPS))]
    runs = (
        [r for r in sensed if r.role == "tracking"]
        or [r for r in sensed if r.role == "validation"]
        or sensed
    )
    if not runs:
        raise AllocationError(f"--data: no run has the probe and tap columns ({data})")
    model = load_model(path)
    o = np.concatenate([model.observation(r, invalid="nan") for r in runs])
    o = o[np.isfinite(o).all(axis=1)]
    o = o[np.linspace(0, len(o) - 1, min(n_max, len(o))).astype(int)]
    return model.affine_terms(o)


def run_bench(args: argparse.Namespace) -> int:
    from ..allocation import available_backends
    from ..allocation.bench import bench_backends, format_report
    from ..allocation.family import problem_set_from_terms, random_family
    from ..progress import Progress
    from . import emit_json

    if args.problems < 2:
        raise AllocationError(f"--problems {args.problems}: need at least 2")
    if args.model:
        A, B = _terms_from(args.model, args.data, args.problems)
        problems = problem_set_from_terms(
            A[: args.problems], B[: args.problems], seed=args.seed, source=args.model
        )
    else:
        problems = random_family(args.problems, seed=args.seed)
    names = available_backends()
    if args.backends:
        wanted = [b.strip() for b in args.backends.split(",") if b.strip()]
        unknown = [b for b in wanted if b not in names]
        if unknown:
            raise AllocationError(
                f"--backends: not available here: {unknown} (available: {names})"
            )
        names = wanted
    with Progress(len(names), "allocate bench", quiet=args.quiet) as progress:
        report = bench_backends(problems, names, progress=progress)
    print(format_report(report))
    emit_json(args, report)
    failed = [r["backend"] for r in report["results"] if r["error"]]
    return 1 if failed else 0

"""``tusk demo``: the whole pipeline on the embedded default, and its report."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from . import add_common, emit_json
from .controller import add_controller_options, controller_from_args

EPILOG = """\
Generates the paper campaign in the virtual tunnel, calibrates the probes, trains the five
models (one per seed), evaluates them, runs force tracking with Affine Sym, Affine and
Unstructured (and the tunnel's own quasi-steady model as the reference), and writes
DIR/report.md (every table, the paper's claims checked), DIR/*.png and DIR/results.json, with
the campaign, the models, round 0's tracking runs and the controller set-up every model flew
(DIR/controller.toml: `tusk track/onboard --controller` it to fly the same) beside them.
Progress stage by stage on standard error, the total time at the end.

  tusk demo                      # full: 3 seeds, 2-4 minutes on two lightly loaded cores
                                 # (4 minutes of CPU; up to about 8 minutes under heavy load)
  tusk demo --quick --out demo-q # small campaign, short training, one seed: 1-2 minutes
"""


def register(commands) -> None:
    p = commands.add(
        "demo",
        "run the whole pipeline in the virtual tunnel and write a report",
        description=EPILOG,
    )
    p.add_argument(
        "--out", type=Path, default=Path("tusk-demo"), help="output folder (default tusk-demo)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="the small version: quick campaign, short training, one seed",
    )
    p.add_argument(
        "--seeds", type=int, help="training seeds = tracking rounds (default 3; 1 with --quick)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes for the campaign, training and tracking (default up to 2)",
    )
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument(
        "--target",
        choices=("attitude", "setup"),
        help="tracking target (default the controller's, attitude): attitude (the set-ups' "
        "program on the trim at each instant's rig attitude) or setup (their own target_* "
        "columns: the trim at the run's mean attitude)",
    )
    add_controller_options(p)
    add_common(p, json_help="also write results.json to this path")
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from ..report import DemoPlan, run_demo

    plan = DemoPlan.make(
        quick=args.quick,
        seeds=args.seeds,
        workers=args.workers,
        campaign_seed=args.seed,
        controller=controller_from_args(args, target=args.target),
    )
    results = run_demo(args.out, plan=plan, quiet=args.quiet)
    for c in results["claims"]:
        print(f"{c['verdict']:>24}  {c['claim']}: {c['tunnel']}")
    print(
        f"done in {results['timing_s']['total']:.0f} s; wrote {args.out / 'report.md'}, "
        f"{args.out / 'results.json'} and {len(results['figures'])} figures"
    )
    emit_json(args, results)
    return 0

"""``tusk sweep``: a study over models, training settings, seeds, tunnel configs and controller
set-ups, resumable, on the local pool or on Ray."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import add_common, emit_json, format_table
from .executor_options import add_executor_options, executor_from_args

EPILOG = """\
SPEC.toml names the cells: [grid] lists (every combination is a cell) and/or [[cell]] tables,
[training.NAME] tables of training options, and [sweep] options (campaign, quick, track, ...;
docs/sweep.md). Each cell trains one model on its tunnel config's campaign, evaluates it on the
validation runs and, with track = true, tracks with it (with the cell's controller set-up).
Finished cells are kept in OUT/cells (keyed by a hash of the cell's inputs): a rerun after an
interruption, or with cells added to the spec, computes only the cells not done yet. Results:
OUT/sweep.csv and OUT/sweep.json (mean and spread over seeds), OUT/sweep_AXIS.png per swept axis.

  tusk sweep examples/sweep_training.toml --out sweep-out
  tusk sweep spec.toml --out sweep-out --executor ray --ray-address head:6379
"""

COLUMNS = (
    ("val_rmse_10", "val RMSE 10"),
    ("val_rmse_14", "val RMSE 14"),
    ("degradation_pct", "degr. %"),
    ("track_rmse", "track RMSE"),
)


def register(commands) -> None:
    p = commands.add("sweep", "a resumable study over a grid of cells", description=EPILOG)
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the sweep spec")
    p.add_argument(
        "--out", type=Path, default=Path("sweep-out"), help="output folder (default sweep-out)"
    )
    p.add_argument(
        "--workers", type=int, default=None, help="processes or local Ray CPUs (default up to 2)"
    )
    add_executor_options(p)
    add_common(p, json_help="also write sweep.json to this path")
    p.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    from ..sweep import load_spec, run_sweep

    spec = load_spec(args.spec)  # checked before any executor starts
    with executor_from_args(args, args.workers) as executor:  # warnings: one line (tusk.cli)
        result = run_sweep(spec, args.out, executor=executor, quiet=args.quiet)
    print(_table(result))
    print(
        f"{result['computed']} cell(s) computed, {result['reused']} reused, in "
        f"{result['wall_time_s']:.1f} s on {result['executor']['executor']}; wrote "
        f"{args.out / 'sweep.csv'}, {args.out / 'sweep.json'} and "
        f"{len(result['figures'])} figure(s)"
    )
    emit_json(args, result)
    return 0


def _table(result: dict) -> str:
    from ..sweep.table import GROUP_AXES

    rows = result["groups"]
    axes = [a for a in GROUP_AXES if a in result["swept"]] or ["model"]
    present = [(k, h) for k, h in COLUMNS if any(k in r["numbers"] for r in rows)]
    body = []
    for r in rows:
        cells = [r[a] for a in axes] + [r["n_seeds"]]
        for k, _ in present:
            s = r["numbers"].get(k)
            cells.append("-" if s is None else f"{s['mean']:.4g} ± {s['std']:.2g}")
        body.append(cells)
    return "mean ± std over seeds\n" + format_table(
        [*axes, "seeds", *(h for _, h in present)], body
    )

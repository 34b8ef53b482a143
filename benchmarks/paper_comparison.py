"""The paper's wrench-model comparisons on the virtual tunnel's ``paper`` campaign.

    python benchmarks/paper_comparison.py [--campaign DIR] [--seeds 0 1 2] [--jobs 2] [--out DIR]

Generates the campaign (``tusk.tunnel.simulate_campaign("paper", seed=0)``) unless a campaign
folder is given, calibrates the probes on its calibration runs (tusk.calibration defaults, seed
0), trains the five models for every seed with the default training options, and writes
``comparison.json``, ``comparison.md``, ``b_heatmaps.png`` and ``rmse_by_speed.png`` to the
output folder (default ``paper-comparison``). Nothing here is tuned toward the paper's numbers.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from tusk.learning import MODEL_NAMES, default_calibration
from tusk.learning.comparison import comparison_markdown, paper_comparison, write_comparison
from tusk.progress import stage


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--campaign", type=Path, help="campaign folder (default: simulate paper)")
    parser.add_argument("--campaign-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--models", nargs="+", default=list(MODEL_NAMES))
    parser.add_argument("--jobs", type=int, default=2, help="parallel fits (default 2)")
    parser.add_argument("--out", type=Path, default=Path("paper-comparison"))
    parser.add_argument("--save-models", action="store_true", help="also save every model")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.campaign is not None:
        from tusk.runs import read_campaign

        stage(f"reading {args.campaign}", quiet=args.quiet)
        campaign = read_campaign(args.campaign)
    else:
        from tusk.tunnel import simulate_campaign

        stage("simulating the paper campaign", quiet=args.quiet)
        campaign = simulate_campaign("paper", seed=args.campaign_seed)
    stage("calibrating the probes", quiet=args.quiet)
    calibration = default_calibration(campaign, seed=0, quiet=args.quiet)
    stage(f"training {len(args.models)} models x {len(args.seeds)} seeds", quiet=args.quiet)
    result = paper_comparison(
        campaign,
        seeds=args.seeds,
        models=args.models,
        calibration=calibration,
        jobs=args.jobs,
        quiet=args.quiet,
        model_dir=args.out / "models" if args.save_models else None,
    )
    result["total_time_s"] = time.perf_counter() - t0
    paths = write_comparison(result, args.out)
    print(comparison_markdown(result))
    print(f"total {result['total_time_s']:.0f} s; wrote " + ", ".join(map(str, paths.values())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The paper's wrench-model comparisons on the virtual tunnel's ``paper`` campaign.

    python benchmarks/paper_comparison.py [--campaign DIR] [--seeds 0 1 2] [--jobs 2]
                                          [--diagnostics] [--out DIR]

Generates the campaign (``tusk.tunnel.simulate_campaign("paper", seed=0)``) unless a campaign
folder is given, calibrates the probes on its calibration runs (tusk.calibration defaults, seed
0), trains the five models for every seed with the default training options (dynamic-pressure
scaling) and the dimensional ablation (Affine Sym, Affine, Unstructured in scaling "none",
``--no-ablation`` leaves it out; the diagnostics have it too), and writes
``comparison.json``, ``comparison.md``, ``b_heatmaps.png`` and ``rmse_by_speed.png`` to the
output folder (default ``paper-comparison``). Nothing here is tuned toward the paper's numbers.

``--diagnostics`` adds experiments that change one thing each, to explain what the comparison
shows (they use the tunnel's ground-truth columns, so they need a tunnel campaign):

- ``applied``: the models get the deflections the servos applied instead of the commands
  (servo delay, lag, rate limit and backlash taken out of the problem);
- ``true_flow``: the observations get the true flow at the probes instead of the calibrated
  estimate (calibration error taken out);
- ``multispeed``: the training runs are replaced by as many runs at 8-12 m/s (the single
  training speed taken out of the data design).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from tusk.commands.executor_options import add_executor_options, executor_from_args
from tusk.learning import MODEL_NAMES, RunArrays, default_calibration
from tusk.learning.comparison import (
    ABLATION_MODELS,
    compare_arrays,
    comparison_markdown,
    labelled_models,
    paper_comparison,
    scaling_note,
    write_comparison,
)
from tusk.learning.dataset import campaign_arrays, run_speed_mps
from tusk.progress import stage
from tusk.runs import TAPS, WRENCH, Campaign, write_json

APPLIED = ("applied_la_deg", "applied_ra_deg", "applied_el_deg", "applied_ru_deg")
TRUE_FLOW = tuple(
    f"true_probe{p}_{q}" for p in (0, 1) for q in ("speed_mps", "alpha_deg", "beta_deg")
)
DIAGNOSTIC_MODELS = ("affine-sym", "affine", "affine-nows", "unstructured")
MULTISPEED_MPS = (8.0, 9.0, 10.0, 11.0, 12.0, 8.0, 10.0, 12.0)


def _replace(arrays: list[RunArrays], runs, *, applied=False, true_flow=False) -> list[RunArrays]:
    out = []
    for a, r in zip(arrays, runs, strict=True):
        rows = slice(None) if a.rows is None else a.rows  # the samples the arrays kept
        o = np.hstack([r.matrix(TRUE_FLOW), r.matrix(TAPS)])[rows] if true_flow else a.o
        u = r.matrix(APPLIED)[rows] if applied else a.u
        out.append(RunArrays(a.name, o, u, a.y, a.speed_mps, a.stage, a.n_dropped, a.rows))
    return out


def multispeed_training(campaign: Campaign, seed: int) -> Campaign:
    """The campaign with its training runs replaced by as many at 8-12 m/s (same schedules)."""
    from tusk.tunnel import TunnelConfig
    from tusk.tunnel.campaign import RunSpec, simulate_run

    cfg = TunnelConfig.coerce(None)
    n = len(campaign.by_role("training"))
    speeds = [MULTISPEED_MPS[i % len(MULTISPEED_MPS)] for i in range(n)]
    new = [
        simulate_run(
            RunSpec(
                f"train_ms_{i:03d}",
                "training",
                v,
                "training",
                60.0,
                500 + i,
                {"description": "training at 8-12 m/s (diagnostic)"},
            ),
            cfg,
            seed,
        )
        for i, v in enumerate(speeds)
    ]
    return Campaign(
        campaign.name + "-multispeed",
        new + [r for r in campaign.runs if r.role != "training"],
        dict(campaign.meta),
    )


def diagnostics(
    campaign,
    calibration,
    *,
    seeds,
    jobs,
    quiet,
    campaign_seed,
    ablation=ABLATION_MODELS,
    executor=None,
) -> dict:
    """The three one-change experiments of the module docstring."""
    train_runs, val_runs = campaign.by_role("training"), campaign.by_role("validation")
    train, val = (
        campaign_arrays(campaign, calibration, role=role, taps=True, purpose="diagnostics")
        for role in ("training", "validation")
    )
    kw = dict(
        seeds=seeds,
        models=DIAGNOSTIC_MODELS,
        jobs=jobs,
        quiet=quiet,
        ablation=ablation,
        executor=executor,
    )
    out = {}
    stage("diagnostic: applied deflections instead of commands", quiet=quiet)
    out["applied"] = compare_arrays(
        _replace(train, train_runs, applied=True), _replace(val, val_runs, applied=True), **kw
    )
    stage("diagnostic: true probe flow instead of the calibrated estimate", quiet=quiet)
    out["true_flow"] = compare_arrays(
        _replace(train, train_runs, true_flow=True), _replace(val, val_runs, true_flow=True), **kw
    )
    stage("diagnostic: training runs at 8-12 m/s", quiet=quiet)
    ms = multispeed_training(campaign, campaign_seed)
    ms_train = campaign_arrays(ms, calibration, role="training", taps=True, purpose="diagnostics")
    out["multispeed"] = compare_arrays(ms_train, val, **kw)
    out["multispeed"]["training_speeds_mps"] = sorted(
        {run_speed_mps(r) for r in ms.by_role("training")}
    )
    return out


def diagnostics_markdown(base: dict, diag: dict) -> str:
    """One table: 10 m/s RMSE, 14 m/s RMSE, degradation and B_Fz ratio per experiment, for the
    default models and the dimensional ablation's."""

    def cell(r, what):
        s = r["summary"]
        if what == "deg":
            d = s["degradation_pct"]["rmse"]
            return f"{d['mean']:+.0f} ± {d['std']:.0f} %"
        if what == "ratio":
            b = s["b_10"]["ratio_fz"]
            return f"{b['mean']:.2f} ± {b['std']:.2f}"
        g = s["per_speed"][what]["rmse"]
        return f"{g['mean']:.3f} ± {g['std']:.3f}"

    rows = [
        "| experiment | model | RMSE 10 m/s | RMSE 14 m/s | 10 -> 14 m/s "
        "| abs(B_Fz,la)/abs(B_Fz,ra) |",
        "|---|---|---|---|---|---|",
    ]
    experiments = [
        ("as the paper (baseline)", base),
        ("applied deflections", diag["applied"]),
        ("true probe flow", diag["true_flow"]),
        ("training at 8-12 m/s", diag["multispeed"]),
    ]
    for label, res in experiments:
        for name, r in labelled_models(res):
            rows.append(
                f"| {label} | {name} | {cell(r, '10')} | {cell(r, '14')} | "
                f"{cell(r, 'deg')} | {cell(r, 'ratio')} |"
            )
    taps = []
    for label, res in experiments:
        red = res["tap_reduction_pct"].get("affine_vs_affine-nows")
        if red is not None:
            taps.append(f"{label}: {red['rmse']['mean']:.1f} ± {red['rmse']['std']:.1f} %")
    rows.append("\nTaps cut the 10 m/s RMSE of Affine (vs Affine w/o WS): " + "; ".join(taps))
    return (
        "**Diagnostics: one change each (mean ± std over the seeds)**\n\n"
        + scaling_note(base)
        + "\n\n"
        + "\n".join(rows)
        + "\n"
    )


def channel_table(result: dict) -> str:
    """Normalized RMSE per channel at 10 and 14 m/s (mean over seeds)."""
    lines = [
        "| model | V [m/s] | " + " | ".join(WRENCH) + " |",
        "|---|---|" + "---|" * len(WRENCH),
    ]
    for label, r in labelled_models(result):
        for v in ("10", "14"):
            g = r["summary"]["per_speed"].get(v)
            if g is not None:
                lines.append(
                    f"| {label} | {v} | "
                    + " | ".join(f"{x:.3f}" for x in g["nrmse_per_channel"]["mean"])
                    + " |"
                )
    return (
        "**Normalized RMSE per channel (RMSE / spread of the measured channel)**\n\n"
        + "\n".join(lines)
        + "\n"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--campaign", type=Path, help="campaign folder (default: simulate paper)")
    parser.add_argument("--campaign-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--models", nargs="+", default=list(MODEL_NAMES))
    parser.add_argument("--jobs", type=int, default=2, help="parallel fits (default 2)")
    parser.add_argument("--diagnostics", action="store_true", help="also run the diagnostics")
    parser.add_argument("--out", type=Path, default=Path("paper-comparison"))
    parser.add_argument("--save-models", action="store_true", help="also save every model")
    parser.add_argument(
        "--no-ablation", action="store_true", help="no dimensional (scaling none) ablation"
    )
    parser.add_argument("--quiet", action="store_true")
    add_executor_options(parser)
    args = parser.parse_args(argv)
    with executor_from_args(args, args.jobs) as pool:
        return _main(args, pool)


def _main(args, pool) -> int:
    t0 = time.perf_counter()
    if args.campaign is not None:
        from tusk.runs import read_campaign

        stage(f"reading {args.campaign}", quiet=args.quiet)
        campaign = read_campaign(args.campaign)
    else:
        from tusk.tunnel import simulate_campaign

        stage("simulating the paper campaign", quiet=args.quiet)
        campaign = simulate_campaign(
            "paper", seed=args.campaign_seed, quiet=args.quiet, executor=pool
        )
    t_campaign = time.perf_counter() - t0
    stage("calibrating the probes", quiet=args.quiet)
    calibration = default_calibration(campaign, seed=0, quiet=args.quiet)
    t_cal = time.perf_counter() - t0 - t_campaign
    stage(f"training {len(args.models)} models x {len(args.seeds)} seeds", quiet=args.quiet)
    result = paper_comparison(
        campaign,
        seeds=args.seeds,
        models=args.models,
        calibration=calibration,
        jobs=args.jobs,
        executor=pool,
        quiet=args.quiet,
        model_dir=args.out / "models" if args.save_models else None,
        ablation=() if args.no_ablation else ABLATION_MODELS,
    )
    result["campaign_time_s"], result["calibration_time_s"] = t_campaign, t_cal
    markdown = comparison_markdown(result) + "\n" + channel_table(result)
    paths = write_comparison(result, args.out)  # written before the diagnostics, which add to it
    if args.diagnostics:
        diag = diagnostics(
            campaign,
            calibration,
            seeds=args.seeds,
            jobs=args.jobs,
            executor=pool,
            quiet=args.quiet,
            campaign_seed=args.campaign_seed,
            ablation=() if args.no_ablation else ABLATION_MODELS,
        )
        result["diagnostics"] = diag
        markdown += "\n" + diagnostics_markdown(result, diag)
    result["total_time_s"] = time.perf_counter() - t0
    paths["markdown"].write_text(markdown, encoding="utf-8")
    write_json(paths["json"], result)
    print(markdown)
    print(f"total {result['total_time_s']:.0f} s; wrote " + ", ".join(map(str, paths.values())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

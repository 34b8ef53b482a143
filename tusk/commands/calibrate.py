"""``tusk calibrate``: five-hole probe calibration of a campaign, runs or Aeroprobe PCF files."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import add_common, emit_json, format_table
from .executor_options import add_executor_options, executor_from_args

DESCRIPTION = """\
Calibrate five-hole probes and print the error table.

DATA is a campaign folder or run files (in-vivo calibration of the aircraft's two probes on the
runs with role 'calibration': fit on the holds without gust, score on held-out grid attitudes and
on the gust runs), or Aeroprobe .pcf files (fit each file's calibration points, score on its test
points). Errors: alpha and beta rms/max in deg, V (campaigns) or q (PCF files) rms/max in %.

  tusk calibrate campaign/ --out cal.safetensors --figures figs/
  tusk calibrate ../shared/data/aeroprobe/*.pcf --compare --jobs 2 --json pcf.json
"""

_COLUMNS = (
    ("alpha_rms_deg", "a rms deg"),
    ("alpha_max_deg", "a max deg"),
    ("beta_rms_deg", "b rms deg"),
    ("beta_max_deg", "b max deg"),
    ("q_rms_pct", "q rms %"),
    ("q_max_pct", "q max %"),
    ("speed_rms_pct", "V rms %"),
    ("speed_max_pct", "V max %"),
    ("out_of_range_pct", "out of range %"),
)


def error_table(rows: list[tuple[list, dict]], label_header: list[str]) -> str:
    """Plain-text table of error dicts; ``rows`` are (labels, errors) pairs."""
    present = [(k, h) for k, h in _COLUMNS if any(k in e for _, e in rows)]
    header = list(label_header) + [h for _, h in present]
    body = [list(labels) + [e.get(k, "-") for k, _ in present] for labels, e in rows]
    return format_table(header, body, floatfmt=".3f")


def register(commands) -> None:
    p = commands.add(
        "calibrate",
        "calibrate five-hole probes (campaign, runs or .pcf files)",
        description=DESCRIPTION,
    )
    p.add_argument(
        "data",
        nargs="+",
        type=Path,
        metavar="DATA",
        help="a campaign folder, run .csv files, or Aeroprobe .pcf files",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help="write the calibration here (several .pcf files: a folder, one file each)",
    )
    p.add_argument(
        "--method",
        choices=("nn", "polynomial"),
        default="nn",
        help="neural calibrator (default) or the Treaster-Yocum polynomial baseline",
    )
    p.add_argument(
        "--degree",
        type=int,
        metavar="N",
        help="polynomial degree, also of the nn skip term "
        "(default: chosen by 5-fold CV over 3..6 on the calibration points)",
    )
    p.add_argument(
        "--inputs",
        choices=("cp+cs", "cp"),
        default="cp+cs",
        help="nn inputs: Cp_1..Cp_5 and C_s = p_max/dp (default), or Cp only (the paper's)",
    )
    p.add_argument("--seed", type=int, default=0, help="fit seed (default 0)")
    p.add_argument(
        "--figures", type=Path, metavar="DIR", help="write figures (estimated vs true) here"
    )
    p.add_argument(
        "--compare",
        action="store_true",
        help=".pcf files: fit both methods; medians per Mach and the nn-vs-polynomial check",
    )
    p.add_argument(
        "--jobs", type=int, default=1, metavar="N", help=".pcf files: worker processes (default 1)"
    )
    p.add_argument(
        "--settle-s",
        type=float,
        default=None,
        metavar="S",
        help="campaigns: rig attitude and speed must be steady this long before a sample "
        "counts (default 0.3)",
    )
    p.add_argument(
        "--tol-deg",
        type=float,
        default=None,
        metavar="D",
        help="campaigns: rig attitude range allowed over that time (default 0.2)",
    )
    p.add_argument(
        "--holdout",
        type=float,
        default=None,
        metavar="F",
        help="campaigns: share of grid attitudes held out for evaluation (default 0.2)",
    )
    add_executor_options(p)
    add_common(p)
    p.set_defaults(func=run)


def _probe_options(args, method: str) -> dict:
    options = {} if args.degree is None else {"degree": args.degree}
    if method == "nn":
        options["inputs"] = args.inputs
    return options


def run(args: argparse.Namespace) -> int:
    from ..errors import CalibrationError

    pcf = [p for p in args.data if p.suffix.lower() == ".pcf"]
    if pcf and len(pcf) != len(args.data):
        raise CalibrationError(
            "DATA mixes .pcf files with other data; give either .pcf files or a "
            "campaign / run files"
        )
    return _run_pcf(args, pcf) if pcf else _run_campaign(args)


# -- PCF files ----------------------------------------------------------------------------------
def _pcf_out_path(args, path: Path, n_files: int) -> Path | None:
    if args.out is None:
        return None
    return args.out if n_files == 1 else args.out / f"{path.stem}.safetensors"


def _run_pcf(args, paths: list[Path]) -> int:
    import numpy as np

    from ..calibration import read_pcf
    from ..calibration.study import pcf_study
    from ..progress import Progress

    labels = ("nn", "polynomial") if args.compare else (args.method,)
    variants = {m: (m, _probe_options(args, m)) for m in labels}
    out_paths = {p: _pcf_out_path(args, p, len(paths)) for p in paths} if args.out else None
    keep = args.method if (args.out is not None or args.figures is not None) else None
    with Progress(len(paths), "pcf files", quiet=args.quiet) as bar:
        with executor_from_args(args, min(args.jobs, len(paths))) as executor:
            result = pcf_study(
                paths,
                variants=variants,
                seed=args.seed,
                executor=executor,
                keep=keep,
                out_paths=out_paths,
                progress=bar,
            )
    rows = [([r["file"], f"{r['mach']:g}", m], r[m]) for r in result["files"] for m in labels]
    print(error_table(rows, ["file", "Mach", "method"]))
    for r in result["files"]:
        if r["missing_test_rows"]:
            print(
                f"note: {r['file']} has {r['n_test']} test rows, "
                f"{r['missing_test_rows']} fewer than TstPts"
            )
    print()
    med = [
        ([mach, m, str(s["n_files"])], s["medians"][m])
        for mach, s in result["summary"].items()
        for m in labels
    ]
    print("medians over files")
    print(error_table(med, ["Mach", "method", "files"]))
    if args.compare:
        for mach, s in result["summary"].items():
            verdict = ", ".join(
                f"{k}: {'ok' if v else 'NOT met'}" for k, v in s["target_met"].items()
            )
            print(f"Mach {mach}: nn median <= polynomial median? {verdict}")
    estimates = {r["file"]: r.pop("_estimate") for r in result["files"] if "_estimate" in r}
    saved = [r["calibration_file"] for r in result["files"] if "calibration_file" in r]
    if saved:
        print(
            f"wrote {len(saved)} calibration file(s): {saved[0]}{' ...' if len(saved) > 1 else ''}"
        )
    if args.figures is not None:
        from ..calibration.calibrator import ProbeEstimate
        from ..calibration.figures import plot_pcf_errors

        for path in paths:
            test, e = read_pcf(path).test, estimates[path.name]
            est = ProbeEstimate(
                e["alpha_deg"],
                e["beta_deg"],
                e["q_pa"],
                e["q_pa"] * np.nan,
                np.isfinite(e["q_pa"]),
            )
            plot_pcf_errors(
                test,
                est,
                args.figures / f"{path.stem}_{args.method}.png",
                title=f"{path.name}: {args.method} calibration, test points",
            )
        print(f"wrote figures to {args.figures}")
    emit_json(
        args,
        {
            "mode": "pcf",
            "variants": {k: list(v) for k, v in variants.items()},
            "seed": args.seed,
            **result,
        },
    )
    return 0


# -- campaigns ------------------------------------------------------------------------------------
def _run_campaign(args) -> int:
    from ..calibration import AircraftCalibration, evaluate_campaign
    from ..runs import read_runs

    source = args.data[0] if len(args.data) == 1 else args.data
    campaign = read_runs(source)
    options = {}
    if args.settle_s is not None:
        options["settle_s"] = args.settle_s
    if args.holdout is not None:
        options["holdout_fraction"] = args.holdout
    if args.tol_deg is not None:
        options["tol_deg"] = args.tol_deg
    calibration = AircraftCalibration(
        args.method, probe_options=_probe_options(args, args.method), quiet=args.quiet, **options
    )
    calibration.fit_campaign(campaign, seed=args.seed)
    evaluation = evaluate_campaign(calibration, campaign)
    rows = []
    for name, result in evaluation.items():
        label = f"{name}{' (in-sample)' if result.in_sample else ''}"
        for probe in (0, 1):
            for kind in ("points", "samples"):
                rows.append(([label, str(probe), kind], result.stats[f"probe{probe}"][kind]))
    print(
        f"campaign '{campaign.name}': {calibration.n_points_} calibration points per probe "
        f"({args.method}), {len(calibration.heldout_attitudes_deg_)} attitudes held out"
    )
    print(error_table(rows, ["subset", "probe", "over"]))
    if args.out is not None:
        print(f"wrote {calibration.save(args.out)}")
    figures = []
    if args.figures is not None:
        from ..calibration.figures import plot_campaign_evaluation

        figures = [str(p) for p in plot_campaign_evaluation(evaluation, args.figures)]
        print(f"wrote {len(figures)} figure(s) to {args.figures}")
    payload = {
        "mode": "campaign",
        "campaign": campaign.name,
        "method": args.method,
        "seed": args.seed,
        "n_points": calibration.n_points_,
        "heldout_attitudes_deg": calibration.heldout_attitudes_deg_.tolist(),
        "evaluation": {
            name: {"in_sample": r.in_sample, **r.stats} for name, r in evaluation.items()
        },
        "calibration_file": str(args.out) if args.out else None,
        "figures": figures,
    }
    emit_json(args, payload)
    return 0

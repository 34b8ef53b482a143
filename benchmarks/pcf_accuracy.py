"""Accuracy of the probe calibrations on real five-hole probe files (the study of issue 3).

For every Aeroprobe PCF file: fit on its calibration points, score on its test points; alpha
and beta rms and max error [deg] and q rms and max error [% of q], for

- ``nn``: the neural calibrator with its defaults (inputs Cp_1..Cp_5 and C_s);
- ``polynomial``: Treaster-Yocum, degree 3..6 chosen per output by 5-fold CV on the
  calibration points (never on the test points);
- ``polynomial_deg6``: Treaster-Yocum of degree 6, to check against the independent reference
  reduction quoted in the issue;
- ``nn_cp`` (with ``--paper-inputs``): the neural calibrator on Cp_1..Cp_5 alone.

Then the medians per Mach number and whether the nn median is no worse than the polynomial's on
each of alpha, beta and q. One command, a few minutes on two cores:

    python benchmarks/pcf_accuracy.py --jobs 2 --json pcf_accuracy.json --markdown pcf_accuracy.md
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from tusk.calibration.study import pcf_study
from tusk.progress import Progress

DEFAULT_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "aeroprobe"
REFERENCE = {  # independent TY degree-6 reduction (issue 3): alpha rms, beta rms [deg], q rms [%]
    "0.036": (0.049, 0.055, 0.16),
    "0.05": (0.037, 0.039, 0.09),
    "0.08": (0.038, 0.040, 0.054),
}
COLS = ("alpha_rms_deg", "alpha_max_deg", "beta_rms_deg", "beta_max_deg", "q_rms_pct", "q_max_pct")


def markdown(result: dict, labels: list[str]) -> str:
    """Per-Mach medians, the target check and the per-file table as markdown."""
    lines = [
        "| Mach | method | files | a rms | a max | b rms | b max | q rms % | q max % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for mach, s in result["summary"].items():
        for label in labels:
            m = s["medians"][label]
            lines.append(
                f"| {mach} | {label} | {s['n_files']} | "
                + " | ".join(f"{m[c]:.3f}" for c in COLS)
                + " |"
            )
        if mach in REFERENCE:
            a, b, q = REFERENCE[mach]
            lines.append(f"| {mach} | reference TY deg 6 | | {a:.3f} | | {b:.3f} | | {q:.3f} | |")
    lines.append("")
    for mach, s in result["summary"].items():
        if "target_met" not in s:
            continue
        met = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in s["target_met"].items())
        lines.append(f"- Mach {mach}: nn median <= polynomial median: {met}")
        for k, files in s["files_nn_worse"].items():
            lines.append(
                f"  - {k}: nn worse than polynomial on {len(files)} of {s['n_files']} "
                f"files{': ' + ', '.join(files) if files else ''}"
            )
    lines += [
        "",
        "| file | Mach | method | a rms | a max | b rms | b max | q rms % | q max % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["files"]:
        for label in labels:
            e = r[label]
            lines.append(
                f"| {r['file']} | {r['mach']:g} | {label} | "
                + " | ".join(f"{e[c]:.3f}" for c in COLS)
                + " |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "dir",
        nargs="?",
        type=Path,
        default=DEFAULT_DIR,
        help="folder of .pcf files (default: ../shared/data/aeroprobe)",
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--paper-inputs",
        action="store_true",
        help="also fit the nn on Cp_1..Cp_5 alone (the paper's inputs)",
    )
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    args = parser.parse_args()
    files = sorted(args.dir.glob("*.pcf"))
    if not files:
        raise SystemExit(f"no .pcf files in {args.dir}")
    variants = {
        "nn": ("nn", {}),
        "polynomial": ("polynomial", {}),
        "polynomial_deg6": ("polynomial", {"degree": 6}),
    }
    if args.paper_inputs:
        variants["nn_cp"] = ("nn", {"inputs": "cp"})
    start = time.perf_counter()
    with Progress(len(files), "pcf accuracy") as bar:
        result = pcf_study(files, variants=variants, seed=args.seed, jobs=args.jobs, progress=bar)
    result["wall_time_s"] = time.perf_counter() - start
    result["variants"] = {k: list(v) for k, v in variants.items()}
    text = markdown(result, list(variants))
    print(text)
    print(f"wall time {result['wall_time_s']:.0f} s with {args.jobs} job(s)")
    if args.markdown:
        args.markdown.write_text(text)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()

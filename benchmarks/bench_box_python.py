"""The Python path of ``box`` against another checkout's, and against DAQP, in one process.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_box_python.py --baseline /work/main
        [--problems 900] [--sizes 3x8,6x16] [--json PATH]

For each size of :mod:`benchmarks.bench_box` (the ``tusk-sized-1`` family, warm-started
through the sequence): the median µs per ``solve_box_qp(..., path="python")`` of this checkout
and of the baseline's ``tusk/allocation/boxqp.py`` (loaded beside it, so both use this
checkout's kernel steps), and per ``qpsolvers:daqp`` ``backend.solve``, called in turns, best
of ``--repeats`` medians. Ratios from one run are what to compare: the machine is shared.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from tusk.allocation import boxqp, make_backend
from tusk.allocation.family import sized_family

SIZES = [(m, n) for m in (3, 6) for n in (4, 8, 12, 16)]


def _load_baseline(root: str):
    path = Path(root) / "tusk" / "allocation" / "boxqp.py"
    spec = importlib.util.spec_from_file_location("tusk.allocation._boxqp_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _median_us(fn, items) -> float:
    clock = time.perf_counter_ns
    wall = []
    for item in items:
        t0 = clock()
        fn(item)
        wall.append(clock() - t0)
    return float(np.median(wall)) / 1e3


def _python_path(module, n: int):
    state = [np.zeros(n, np.int8)]

    def solve(qp):
        _, state[0], _ = module.solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, state[0], path="python")

    return solve


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, help="root of the checkout to compare")
    parser.add_argument("--problems", type=int, default=900)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", type=str, help="e.g. 3x8,6x16 (m x n); default all")
    parser.add_argument("--json", type=str)
    args = parser.parse_args(argv)
    sizes = SIZES
    if args.sizes:
        sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    baseline = _load_baseline(args.baseline)
    report = {"baseline": args.baseline, "problems": args.problems, "load_before": os.getloadavg()}
    rows = []
    print("median us per solve (best of repeats): this, baseline, daqp; ratios to daqp")
    gc.disable()
    try:
        for m, n in sizes:
            qps = sized_family(args.problems, n=n, k=m, seed=0).qps()
            daqp = make_backend("qpsolvers:daqp", n)
            daqp.solve(qps[0])
            times = {"this": [], "baseline": [], "daqp": []}
            for _ in range(args.repeats):
                times["this"].append(_median_us(_python_path(boxqp, n), qps))
                times["baseline"].append(_median_us(_python_path(baseline, n), qps))
                times["daqp"].append(_median_us(daqp.solve, qps))
            best = {k: min(v) for k, v in times.items()}
            row = {"m": m, "n": n, **{f"{k}_us": v for k, v in best.items()}}
            row["this_vs_daqp"] = best["this"] / best["daqp"]
            row["baseline_vs_daqp"] = best["baseline"] / best["daqp"]
            rows.append(row)
            print(
                f"{m} x {n:2d}: {best['this']:6.1f} {best['baseline']:6.1f} {best['daqp']:6.1f}"
                f"   {row['this_vs_daqp']:.2f} {row['baseline_vs_daqp']:.2f}",
                flush=True,
            )
    finally:
        gc.enable()
    report["rows"] = rows
    report["load_after"] = os.getloadavg()
    print(f"load average {report['load_before'][0]:.1f} -> {report['load_after'][0]:.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()

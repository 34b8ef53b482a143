"""The allocator tick and the batch against another checkout of tusk, in one run (ratios).

    python benchmarks/bench_allocator_tick.py [--baseline /path/to/other/checkout] [--json PATH]

Times ``Allocator.step_terms`` (box, osqp: a whole tick, building the QP, solving, checking)
over the ``tusk-random-1`` family, and ``allocate_batch`` (box) throughput, for this checkout
and, interleaved in subprocesses, for ``--baseline`` (another checkout: main before a change).
The machine is shared: the load average is printed beside the figures, and only the ratios of
one run are comparable.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from checkout import run_in_checkout  # benchmarks/checkout.py, beside this script

HERE = Path(__file__).resolve().parents[1]

PROBE = r"""
import gc, json, sys, time
import numpy as np
from tusk.allocation import Allocator, allocate_batch, available_backends
from tusk.allocation.family import random_family
problems = random_family(2000, seed=0)
import tusk
out = {"tusk": tusk.__file__}
for backend in ("box", "osqp"):
    if backend not in available_backends():
        continue
    alloc = Allocator(None, backend=backend)
    times = []
    gc.disable()
    for _ in range(3):
        for i in range(len(problems)):
            t0 = time.perf_counter()
            alloc.step_terms(problems.A[i], problems.B[i], problems.y_des[i], problems.dt[i])
            times.append(time.perf_counter() - t0)
    gc.enable()
    us = np.array(times) * 1e6
    out[backend] = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}
fam = random_family(100_000, seed=1)
walls = []
for _ in range(3):
    t0 = time.perf_counter()
    allocate_batch(fam.A, fam.B, fam.y_des, u_prev=fam.u_prev, lb=fam.lb, ub=fam.ub,
                   rate=fam.rate, dt=fam.dt)
    walls.append(time.perf_counter() - t0)
best = min(walls)
out["batch_box_per_s"] = len(fam) / best
print(json.dumps(out))
"""


def probe(root: Path) -> dict:
    return run_in_checkout(root, PROBE)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=Path, help="another tusk checkout to compare with")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    roots = {"this": HERE} | ({"baseline": args.baseline} if args.baseline else {})
    runs: dict[str, list] = {k: [] for k in roots}
    load = [os.getloadavg()[0]]
    for _ in range(args.rounds):  # interleaved, so both see the same load
        for name, root in roots.items():
            runs[name].append(probe(root))
    load.append(os.getloadavg()[0])
    result = {"load_average": load, "cpus": os.cpu_count()}
    for name, rs in runs.items():
        best = {
            b: {k: min(r[b][k] for r in rs) for k in ("median_us", "p99_us")}
            for b in ("box", "osqp")
            if b in rs[0]
        }
        best["batch_box_per_s"] = max(r["batch_box_per_s"] for r in rs)
        best["tusk"] = rs[0]["tusk"]  # which checkout was measured
        result[name] = best
        osqp = best.get("osqp", {}).get("median_us", float("nan"))
        print(
            f"{name:>8}: box tick median {best['box']['median_us']:.1f} us (p99 "
            f"{best['box']['p99_us']:.1f}), osqp median {osqp:.1f} us, "
            f"batch box {best['batch_box_per_s']:,.0f}/s"
        )
    if args.baseline:
        t, b = result["this"], result["baseline"]
        result["ratio_this_over_baseline"] = {
            "box_median": t["box"]["median_us"] / b["box"]["median_us"],
            "osqp_median": t["osqp"]["median_us"] / b["osqp"]["median_us"]
            if "osqp" in t
            else None,
            "batch_box_per_s": t["batch_box_per_s"] / b["batch_box_per_s"],
        }
        print("ratios this / baseline:", result["ratio_this_over_baseline"])
    print(f"load average {load[0]:.2f} -> {load[1]:.2f} on {os.cpu_count()} CPUs")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

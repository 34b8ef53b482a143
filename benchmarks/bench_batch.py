"""Batched box allocation at 6x4 against another checkout, interleaved in one run (ratios).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_batch.py [--baseline /path/to/checkout]
        [--problems N] [--rounds R] [--same-process REPEATS] [--json PATH]

On ``bench_box.py``'s batch (``sized_family(N, n=4, k=6, seed=1)``: a third each unbounded,
rate-bounded and position-bounded), for this checkout and ``--baseline`` (main before a
change), each in its own subprocess, alternating for ``--rounds`` rounds: ``allocate_batch``
(box, compiled path) problems/s on one thread per CPU and on one thread, and the kernel alone
(``boxqp_kernel.solve_many`` on the standard forms) on both, best of 3 per round (wall clock
and process CPU time). With ``--same-process REPEATS`` instead, both checkouts' ``allocate_batch``
run in one process, called alternately (the steadiest comparison here): thread CPU time per
problem on one thread, wall clock on one thread per CPU, and whether the answers agree. The
machine is shared: the load average is recorded, and only ratios from one run compare.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from checkout import run_in_checkout  # benchmarks/checkout.py, beside this script

HERE = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, os, sys, time
import numpy as np
N, threads = int(sys.argv[1]), int(sys.argv[2])
cpus = os.cpu_count
os.cpu_count = lambda: threads  # both checkouts take their thread count from here
from tusk.allocation import allocate_batch, boxqp_kernel
from tusk.allocation.family import sized_family
ps = sized_family(N, n=4, k=6, seed=1)
kw = ps.batch_kwargs()
boxqp_kernel.load()

def best(fn):
    wall = cpu = np.inf
    for _ in range(3):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t), min(cpu, time.process_time() - c)
    return {"wall_per_s": N / wall, "cpu_per_s": N / cpu}

allocate_batch(**kw)
out = {"allocate_batch": best(lambda: allocate_batch(**kw))}
qps = ps.qps()
H = np.stack([q.H for q in qps])
f, lo, hi = (np.stack([getattr(q, a) for q in qps]) for a in ("f", "lo", "hi"))
u, state = np.empty_like(f), np.zeros(f.shape, np.int8)
def kernel():
    boxqp_kernel.solve_many(H, f, lo, hi, u, state, threads=threads)

try:
    kernel()
except TypeError:  # a checkout from before solve_many took threads: it runs on one
    def kernel():
        boxqp_kernel.solve_many(H, f, lo, hi, u, state)

out["kernel"] = best(kernel)
print(json.dumps(out))
"""


SAME_PROCESS = r"""
import json, os, sys, time
import numpy as np
baseline_parent = sys.argv[1]
N, threads, repeats = (int(x) for x in sys.argv[2:5])
os.cpu_count = lambda: threads
sys.path.insert(0, baseline_parent)
import tusk_baseline.allocation as base
import tusk.allocation as this
from tusk.allocation.family import sized_family
kw = sized_family(N, n=4, k=6, seed=1).batch_kwargs()
base.boxqp_kernel.load()
this.boxqp_kernel.load()
a, b = base.allocate_batch(**kw), this.allocate_batch(**kw)
clock = time.thread_time if threads == 1 else time.perf_counter
times = {"this": [], "baseline": []}
for r in range(repeats):
    order = (("this", this), ("baseline", base)) if r % 2 else (("baseline", base), ("this", this))
    for name, mod in order:
        t = clock()
        mod.allocate_batch(**kw)
        times[name].append((clock() - t) / N * 1e9)
print(json.dumps({
    "clock": "thread CPU" if threads == 1 else "wall",
    "ns_per_problem": {
        k: {"min": min(v), "median": float(np.median(v))} for k, v in times.items()
    },
    "max_abs_du_deg": float(np.abs(a.u - b.u).max()),
    "same_status": bool(np.array_equal(a.status, b.status)),
    "same_active_sets": bool(np.array_equal(a.active_lower, b.active_lower)
                             and np.array_equal(a.active_upper, b.active_upper)),
}))
"""


def same_process(baseline: Path, problems: int, threads: int, repeats: int) -> dict:
    """Both checkouts' ``allocate_batch`` in one process, called alternately: the baseline's
    package copied as ``tusk_baseline`` (its imports inside are relative)."""
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(
            baseline / "tusk", Path(tmp) / "tusk_baseline", ignore=shutil.ignore_patterns("*.pyc")
        )
        return run_in_checkout(HERE, SAME_PROCESS, tmp, str(problems), str(threads), str(repeats))


def probe(root: Path, problems: int, threads: int) -> dict:
    return run_in_checkout(root, PROBE, str(problems), str(threads))


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", type=Path, help="another tusk checkout to compare with")
    p.add_argument("--problems", type=int, default=200_000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", type=Path)
    p.add_argument(
        "--same-process",
        type=int,
        metavar="REPEATS",
        help="instead: both checkouts in one process, called alternately REPEATS times each",
    )
    args = p.parse_args(argv)
    if args.same_process:
        if not args.baseline:
            p.error("--same-process needs --baseline")
        result = {"problems": args.problems, "loadavg_before": loadavg()}
        for t in sorted({1, os.cpu_count() or 1}):
            r = same_process(args.baseline, args.problems, t, args.same_process)
            result[f"{t} thread(s)"] = r
            ns = r["ns_per_problem"]
            print(
                f"{t} thread(s), {r['clock']} ns per problem (min / median): this "
                f"{ns['this']['min']:.0f} / {ns['this']['median']:.0f}, baseline "
                f"{ns['baseline']['min']:.0f} / {ns['baseline']['median']:.0f}; "
                f"max |du| {r['max_abs_du_deg']:.1e} deg, same statuses {r['same_status']}, "
                f"same active sets {r['same_active_sets']}; load {loadavg()}",
                flush=True,
            )
        if args.json:
            args.json.write_text(json.dumps(result, indent=2))
        return result
    roots = {"this": HERE} | ({"baseline": args.baseline} if args.baseline else {})
    threads = sorted({1, os.cpu_count() or 1})
    runs: list[dict] = []
    for r in range(args.rounds):
        for t in threads:
            for name, root in roots.items():
                row = {"round": r, "checkout": name, "threads": t, "loadavg": loadavg()}
                row |= probe(root, args.problems, t)
                runs.append(row)
                print(
                    f"round {r} {name:8s} {t} thread(s) load {row['loadavg']}: allocate_batch "
                    f"{row['allocate_batch']['wall_per_s']:>11,.0f}/s wall "
                    f"{row['allocate_batch']['cpu_per_s']:>11,.0f}/s CPU; kernel "
                    f"{row['kernel']['wall_per_s']:>11,.0f}/s wall "
                    f"{row['kernel']['cpu_per_s']:>11,.0f}/s CPU",
                    flush=True,
                )
    summary = {}
    for name in roots:
        for t in threads:
            mine = [x for x in runs if x["checkout"] == name and x["threads"] == t]
            summary[f"{name}, {t} thread(s)"] = {
                what: {
                    unit: max(x[what][unit] for x in mine) for unit in ("wall_per_s", "cpu_per_s")
                }
                for what in ("allocate_batch", "kernel")
            }
    print("best over rounds (problems/s):")
    for key, v in summary.items():
        print(
            f"  {key:24s} allocate_batch {v['allocate_batch']['wall_per_s']:>11,.0f} wall "
            f"{v['allocate_batch']['cpu_per_s']:>11,.0f} CPU; kernel "
            f"{v['kernel']['wall_per_s']:>11,.0f} wall {v['kernel']['cpu_per_s']:>11,.0f} CPU"
        )
    result = {"problems": args.problems, "runs": runs, "best": summary}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

"""The box one-shot at 6x4 against another checkout's, in one process, called alternately.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_one_shot.py --baseline /path/to/checkout
        [--problems N] [--repeats R] [--json PATH]

``bench_box.py``'s one-shot (``solve_allocation(problem, backend="box")`` on N problems it has
not seen, ``sized_family(N, n=4, k=6, seed=2)``, against the stateful ``backend.solve(qp)`` on
their standard forms) for this checkout and ``--baseline`` (its package copied as
``tusk_baseline``), alternating R times, fresh problems each time: medians per repeat, the
ratio of each checkout's one-shot to its own stateful solve, and the time to make a problem
(``AllocationProblem(...)``, which the one-shot's figures leave out). The machine is shared:
the load average is recorded, and only figures from one run compare.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from bench_batch import loadavg  # benchmarks/, beside this script
from checkout import run_in_checkout

HERE = Path(__file__).resolve().parents[1]

SAME_PROCESS = r"""
import gc, json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
N, repeats = int(sys.argv[2]), int(sys.argv[3])
import tusk_baseline.allocation as base
import tusk.allocation as this
from tusk.allocation.family import sized_family

def timed(fn, items, cpu=False):
    # median [us] of fn(item) over items: wall clock, or with cpu the thread CPU time
    took, clock = [], time.thread_time_ns if cpu else time.perf_counter_ns
    gc.disable()
    try:
        for item in items:
            t0 = clock()
            fn(item)
            took.append(clock() - t0)
    finally:
        gc.enable()
    return float(np.median(took)) / 1e3

ps = sized_family(N, n=4, k=6, seed=2)
qps = ps.qps()
kw = [dict(A=ps.A[i], B=ps.B[i], y_des=ps.y_des[i], u_prev=ps.u_prev[i], l0=ps.l0, l1=ps.l1,
           lb=ps.lb, ub=ps.ub, rate=ps.rate, dt=float(ps.dt[i])) for i in range(N)]
runs = {"this": [], "baseline": []}
for name, mod in (("baseline", base), ("this", this)):
    mod.solve_allocation(mod.AllocationProblem(**kw[0]), backend="box")  # compile or load
for r in range(repeats):
    order = (("this", this), ("baseline", base)) if r % 2 else (("baseline", base), ("this", this))
    for name, mod in order:
        backend = mod.make_backend("box", 4, path="compiled")
        backend.solve(qps[0])
        make = timed(lambda k, mod=mod: mod.AllocationProblem(**k), kw)
        fresh = [mod.AllocationProblem(**k) for k in kw]
        shot = lambda p, mod=mod: mod.solve_allocation(p, backend="box")
        stateful = timed(backend.solve, qps)
        one_shot = timed(shot, fresh)
        stateful_cpu = timed(backend.solve, qps, cpu=True)
        one_shot_cpu = timed(shot, [mod.AllocationProblem(**k) for k in kw], cpu=True)
        runs[name].append({"make_problem_us": make, "stateful_us": stateful,
                           "one_shot_us": one_shot, "ratio": one_shot / stateful,
                           "cpu_ratio": one_shot_cpu / stateful_cpu})
same = all(
    np.array_equal(this.solve_allocation(this.AllocationProblem(**k)).u,
                   base.solve_allocation(base.AllocationProblem(**k)).u)
    for k in kw
)
print(json.dumps({"runs": runs, "bitwise_same_u": same}))
"""


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", type=Path, required=True, help="the tusk checkout to compare")
    p.add_argument("--problems", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=6)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    before = loadavg()
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(
            args.baseline / "tusk",
            Path(tmp) / "tusk_baseline",
            ignore=shutil.ignore_patterns("*.pyc"),
        )
        result = run_in_checkout(HERE, SAME_PROCESS, tmp, str(args.problems), str(args.repeats))
    result["loadavg_before_after"] = [before, loadavg()]
    for name, rows in result["runs"].items():
        for i, row in enumerate(rows):
            print(
                f"{name:8s} {i}: one-shot {row['one_shot_us']:.2f} us, stateful "
                f"{row['stateful_us']:.2f} us, ratio {row['ratio']:.2f} (CPU time "
                f"{row['cpu_ratio']:.2f}); "
                f"AllocationProblem(...) {row['make_problem_us']:.1f} us"
            )
    for name, rows in result["runs"].items():
        ratios = sorted(r["ratio"] for r in rows)
        cpu = sorted(r["cpu_ratio"] for r in rows)
        shots = sorted(r["one_shot_us"] for r in rows)
        print(
            f"{name:8s} median over repeats: one-shot {shots[len(shots) // 2]:.2f} us, "
            f"ratio {ratios[len(ratios) // 2]:.2f} (best {ratios[0]:.2f}; CPU time "
            f"{cpu[len(cpu) // 2]:.2f}, best {cpu[0]:.2f})"
        )
    print(
        f"u bitwise the same: {result['bitwise_same_u']}; load {before} -> "
        f"{result['loadavg_before_after'][1]}"
    )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

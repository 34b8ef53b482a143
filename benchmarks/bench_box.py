"""The box solver at 4-16 surfaces against its peers, its two paths, batches and the one-shot.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_box.py [--problems N] [--json PATH]
        [--plot PNG]

In one run, on the ``tusk-sized-1`` family (:func:`tusk.allocation.family.sized_family`, a third
each of the problems unbounded, rate-bounded and position-bounded) for n = 4, 8, 12, 16
surfaces and m = 3, 6 wrench rows:

- per stateful solve (``backend.solve(qp)`` through the family, warm start from the previous
  problem, first call apart): median and p99 wall clock, median CPU time, for ``box`` on the
  compiled path and on the Python path, ``qpsolvers:daqp``, ``osqp`` and ``closed-form``, with
  the ratio to daqp from the same run (aim: box at most 0.5x daqp everywhere);
- at 6x4: ``allocate_batch`` problems/s (compiled and Python path, and ``closed-form``), and the
  compiled kernel alone on standard-form problems on one thread and on one per CPU (aim:
  5,000,000/s); and the one-shot
  ``solve_allocation(problem, backend="box")`` on problems it has not seen, against the
  stateful solve (aim: within 2x).

The machine is shared: the load average is recorded, wall-clock figures include other
processes, CPU-time figures mostly do not; compare ratios from the same run.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np

from tusk.allocation import allocate_batch, boxqp_kernel, make_backend, solve_allocation
from tusk.allocation.family import sized_family

SIZES = [(m, n) for m in (3, 6) for n in (4, 8, 12, 16)]
BACKENDS = [
    ("box (compiled)", "box", {"path": "compiled"}),
    ("box (python)", "box", {"path": "python"}),
    ("qpsolvers:daqp", "qpsolvers:daqp", {}),
    ("osqp", "osqp", {}),
    ("closed-form", "closed-form", {}),
]


def _timed_calls(fn, items, repeats: int = 1) -> dict:
    """Median and p99 wall clock and median CPU time [us] of ``fn(item)`` over ``items``."""
    wall = []
    cpu = []
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    gc.disable()
    try:
        for _ in range(repeats):
            for item in items:
                c0 = cpu_clock()
                t0 = clock()
                fn(item)
                wall.append(clock() - t0)
                cpu.append(cpu_clock() - c0)
    finally:
        gc.enable()
    w = np.array(wall) / 1e3
    return {
        "median_us": float(np.median(w)),
        "p99_us": float(np.percentile(w, 99)),
        "cpu_median_us": float(np.median(np.array(cpu) / 1e3)),
    }


def stateful(problems: int, seed: int = 0) -> list[dict]:
    rows = []
    for m, n in SIZES:
        qps = sized_family(problems, n=n, k=m, seed=seed).qps()
        for label, name, options in BACKENDS:
            if label == "box (compiled)" and not boxqp_kernel.AVAILABLE:
                continue
            backend = make_backend(name, n, **options)
            backend.solve(qps[0])  # set-up, compilation
            row = {"m": m, "n": n, "backend": label, **_timed_calls(backend.solve, qps)}
            rows.append(row)
        daqp = next(
            r for r in rows if r["n"] == n and r["m"] == m and r["backend"].endswith("daqp")
        )
        for r in rows:
            if r["n"] == n and r["m"] == m:
                r["vs_daqp"] = r["median_us"] / daqp["median_us"]
                r["cpu_vs_daqp"] = r["cpu_median_us"] / daqp["cpu_median_us"]
    return rows


def batches(size: int) -> dict:
    """problems/s at 6x4, best of 3: allocate_batch per path, and the kernel alone."""
    ps = sized_family(size, n=4, k=6, seed=1)
    kwargs = ps.batch_kwargs()
    out = {"problems": size}

    def best(fn) -> tuple[float, float]:
        wall = cpu = np.inf
        for _ in range(3):
            t, c = time.perf_counter(), time.process_time()
            fn()
            wall, cpu = min(wall, time.perf_counter() - t), min(cpu, time.process_time() - c)
        return size / wall, size / cpu

    allocate_batch(**{k: v[:8] if isinstance(v, np.ndarray) else v for k, v in kwargs.items()})
    if boxqp_kernel.AVAILABLE:
        boxqp_kernel.load()
        out["allocate_batch box (compiled)"] = best(lambda: allocate_batch(**kwargs))
        qps = ps.qps()
        H = np.stack([q.H for q in qps])
        f, lo, hi = (np.stack([getattr(q, a) for q in qps]) for a in ("f", "lo", "hi"))
        u, state = np.empty_like(f), np.zeros(f.shape, np.int8)
        for threads in (1, os.cpu_count() or 1):
            out[f"kernel solve_many, {threads} thread(s)"] = best(
                lambda t=threads: boxqp_kernel.solve_many(H, f, lo, hi, u, state, threads=t)
            )
    saved = boxqp_kernel.AVAILABLE
    boxqp_kernel.AVAILABLE = False  # the numpy lanes, as without numba
    try:
        out["allocate_batch box (numpy)"] = best(lambda: allocate_batch(**kwargs))
    finally:
        boxqp_kernel.AVAILABLE = saved
    out["allocate_batch closed-form"] = best(
        lambda: allocate_batch(**kwargs, backend="closed-form")
    )
    return out


def one_shot(problems: int) -> list[dict]:
    """solve_allocation on problems it has not seen (standard form built) vs the stateful solve."""
    ps = sized_family(problems, n=4, k=6, seed=2)
    rows = []
    for path in ("compiled", "python") if boxqp_kernel.AVAILABLE else ("python",):
        backend = make_backend("box", 4, path=path)
        qps = ps.qps()
        backend.solve(qps[0])
        fresh = [ps.problem(i) for i in range(len(ps))]
        solve_allocation(fresh[0], backend="box", path=path)
        st = _timed_calls(backend.solve, qps)
        os_ = _timed_calls(
            lambda p, path=path: solve_allocation(p, backend="box", path=path), fresh
        )
        rows.append(
            {
                "path": path,
                "stateful": st,
                "one_shot": os_,
                "ratio": os_["median_us"] / st["median_us"],
                "cpu_ratio": os_["cpu_median_us"] / st["cpu_median_us"],
            }
        )
    return rows


def plot(report: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, m in zip(axes, (3, 6), strict=True):
        for label, _, _ in BACKENDS:
            rows = [r for r in report["stateful"] if r["m"] == m and r["backend"] == label]
            if rows:
                ax.plot(
                    [r["n"] for r in rows],
                    [r["cpu_median_us"] for r in rows],
                    marker="o",
                    label=label,
                )
        ax.set_title(f"m = {m} wrench rows")
        ax.set_xlabel("surfaces n")
        ax.set_xticks([4, 8, 12, 16])
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("median CPU time per stateful solve [us]")
    axes[1].legend(fontsize=8)
    load = report["load_average_before_after"]
    fig.suptitle(
        f"tusk-sized-1, {report['problems_per_size']} problems per size "
        f"(load {load[0][0]:.1f} -> {load[1][0]:.1f} on {os.cpu_count()} CPUs)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", type=int, default=900, help="per size (a third per class)")
    parser.add_argument("--batch", type=int, default=200_000)
    parser.add_argument("--json", type=str)
    parser.add_argument("--plot", type=str, help="write the figure (PNG) here")
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    report = {
        "problems_per_size": args.problems,
        "compiled": boxqp_kernel.AVAILABLE,
        "stateful": stateful(args.problems),
        "batch_6x4": batches(args.batch),
        "one_shot_6x4": one_shot(min(args.problems, 2000)),
    }
    report["load_average_before_after"] = [load_before, os.getloadavg()]
    report["cpus"] = os.cpu_count()
    print(format_report(report))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"wrote {args.json}")
    if args.plot:
        plot(report, args.plot)
        print(f"wrote {args.plot}")
    return report


def format_report(report: dict) -> str:
    lines = [
        "per stateful solve [us]: median / p99 wall, median CPU; x daqp (wall, CPU)",
        f"{'m':>2} {'n':>3}  {'backend':<16} {'median':>8} {'p99':>8} {'cpu':>8} "
        f"{'x daqp':>7} {'cpu x':>6}",
    ]
    for r in report["stateful"]:
        lines.append(
            f"{r['m']:>2} {r['n']:>3}  {r['backend']:<16} {r['median_us']:8.2f} "
            f"{r['p99_us']:8.1f} {r['cpu_median_us']:8.2f} {r['vs_daqp']:7.2f} "
            f"{r['cpu_vs_daqp']:6.2f}"
        )
    b = report["batch_6x4"]
    lines.append(f"batched at 6x4 ({b['problems']:,} problems, best of 3): problems/s wall, CPU")
    for key, value in b.items():
        if key != "problems":
            lines.append(f"  {key:<32} {value[0]:>12,.0f} {value[1]:>12,.0f}")
    lines.append("one-shot solve_allocation(problem, backend='box') vs stateful at 6x4 [us]:")
    for r in report["one_shot_6x4"]:
        lines.append(
            f"  {r['path']:<9} one-shot {r['one_shot']['median_us']:.2f} (CPU "
            f"{r['one_shot']['cpu_median_us']:.2f}), stateful {r['stateful']['median_us']:.2f} "
            f"(CPU {r['stateful']['cpu_median_us']:.2f}): {r['ratio']:.2f}x (CPU "
            f"{r['cpu_ratio']:.2f}x)"
        )
    (l0, *_), (l1, *_) = report["load_average_before_after"]
    lines.append(f"load average {l0:.1f} -> {l1:.1f} on {report['cpus']} CPUs")
    return "\n".join(lines)


if __name__ == "__main__":
    main()

"""Benchmarks of tusk.allocation: every backend per stateful solve, the allocator tick, batches.

Two ways to run:

    pytest benchmarks/bench_allocation.py --benchmark-only       # pytest-benchmark tables
    python benchmarks/bench_allocation.py [--problems N] [--batch N] [--json PATH]

The script runs ``tusk allocate bench`` on the ``tusk-random-1`` family (all installed backends,
ratios to ``qpsolvers:daqp`` from the same run), times ``Allocator.step_terms`` for ``box`` and
``osqp`` (a whole tick: building the QP, solving, checking), and ``allocate_batch`` throughput
for ``box`` and ``closed-form`` (best of 5). It records the load average, because other
processes on the cores change every figure: compare ratios measured in one run.
Aims (issue 5): ``box`` median below ``qpsolvers:daqp`` (at most 10 us), ``osqp`` at most
40 us, batched ``box`` at least 500,000 problems/s.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np
import pytest

from tusk.allocation import Allocator, allocate_batch, available_backends, make_backend
from tusk.allocation.bench import batched_rates, bench_backends, format_report
from tusk.allocation.family import random_family


def time_steps(backend: str, problems, repeats: int = 3) -> dict:
    """Microseconds of ``Allocator.step_terms`` through the family's (A, B, y_des, dt), with
    ``u_prev`` the allocator's own previous command, as in the loop."""
    alloc = Allocator(None, backend=backend)
    times = []
    cpu = time.process_time()
    gc.disable()
    try:
        for _ in range(repeats):
            for i in range(len(problems)):
                start = time.perf_counter()
                alloc.step_terms(problems.A[i], problems.B[i], problems.y_des[i], problems.dt[i])
                times.append(time.perf_counter() - start)
    finally:
        gc.enable()
    cpu = time.process_time() - cpu
    us = np.array(times) * 1e6
    return {
        "backend": backend,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "cpu_us": cpu / len(times) * 1e6,
    }


def time_batch(n: int, backend: str, repeats: int = 5) -> dict:
    """allocate_batch throughput on n family problems: best of ``repeats``, wall and CPU."""
    wall, cpu = batched_rates(backend, random_family(n, seed=1), repeats)
    return {"backend": backend, "problems": n, "per_s": wall, "per_cpu_s": cpu}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=200_000)
    parser.add_argument("--json", type=str)
    args = parser.parse_args(argv)
    problems = random_family(args.problems, seed=0)
    load_before = os.getloadavg()
    report = bench_backends(problems)
    steps = [time_steps(b, problems) for b in ("box", "osqp") if b in available_backends()]
    batches = [time_batch(args.batch, b) for b in ("box", "closed-form")]
    report.update(
        {
            "allocator_step": steps,
            "batch": batches,
            "load_average_before_after": [load_before, os.getloadavg()],
        }
    )
    print(format_report(report))
    for s in steps:
        print(
            f"Allocator.step_terms [{s['backend']}]: median {s['median_us']:.1f} us, "
            f"p99 {s['p99_us']:.1f} us, CPU {s['cpu_us']:.1f} us"
        )
    for b in batches:
        print(
            f"allocate_batch [{b['backend']}]: {b['per_s']:,.0f} problems/s wall, "
            f"{b['per_cpu_s']:,.0f} per CPU-second ({b['problems']} problems, best of 5)"
        )
    print(
        f"load average {load_before[0]:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"wrote {args.json}")
    return report


# -- pytest-benchmark ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def qps():
    return random_family(500, seed=0).qps()


def _cycle(backend, qps):
    it = iter(range(10**12))
    return lambda: backend.solve(qps[next(it) % len(qps)])


@pytest.mark.parametrize("name", ["box", "closed-form", "osqp", "qpsolvers:daqp", "casadi"])
def test_stateful_solve(benchmark, qps, name):
    if name not in available_backends():
        pytest.skip(f"{name} not installed")
    backend = make_backend(name, 4)
    benchmark(_cycle(backend, qps))


def test_allocator_step_box(benchmark):
    problems = random_family(500, seed=0)
    alloc = Allocator(None, backend="box")
    it = iter(range(10**12))

    def tick():
        i = next(it) % len(problems)
        alloc.step_terms(problems.A[i], problems.B[i], problems.y_des[i], problems.dt[i])

    benchmark(tick)


@pytest.mark.parametrize("backend", ["box", "closed-form"])
def test_allocate_batch_100k(benchmark, backend):
    kwargs = random_family(100_000, seed=1).batch_kwargs()
    benchmark.pedantic(allocate_batch, kwargs={**kwargs, "backend": backend}, rounds=3)


if __name__ == "__main__":
    main()

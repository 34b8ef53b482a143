"""Every backend on the same problems: timing, agreement with ``box``, feasibility, failures.

What is timed, per backend: ``backend.solve(qp)``, the stateful solve the :class:`Allocator`
makes every tick (warm start from the previous problem included), on standard-form problems
built once and shared by all backends; the first call (set-up, compilation) is timed apart.
Batched throughput is :func:`allocate_batch` on the whole set, for the backends that have a
batched form. Accuracy, after the same projection the allocator applies: ``max |u - u_box|``
over every problem (the exact reference), ``max |u - u_cf|`` over the problems where no bound
is active at the exact optimum (there the answer is the closed form, the paper's allocation,
u_cf = H^-1 f), and the largest bound violation of the solver's raw output.

Wall-clock figures (median, p99, batched/s) include what other processes take from the cores;
``cpu_us`` (the process's CPU time per solve, a mean) and ``batched_per_cpu_s`` do not, so on a
shared machine they are the steadier measure of the work itself.
"""

from __future__ import annotations

import gc
import os
import platform
import time
from dataclasses import asdict, dataclass

import numpy as np

from .backends import available_backends, make_backend
from .batch import BATCH_BACKENDS, allocate_batch
from .family import ProblemSet
from .solve import classify


@dataclass
class BackendBench:
    """One backend's row of the benchmark (times in microseconds)."""

    backend: str
    median_us: float
    p99_us: float
    cpu_us: float
    first_call_ms: float
    batched_per_s: float | None
    max_abs_diff_box: float
    max_bound_violation: float
    failures: int
    max_abs_diff_closed_form: float = float("nan")  # over the problems with no bound active
    batched_per_cpu_s: float | None = None
    vs_daqp: float | None = None
    error: str | None = None


def _time_backend(
    name: str, qps, u_ref, *, options: dict | None = None, closed=None
) -> BackendBench:
    n = qps[0].n
    try:
        backend = make_backend(name, n, 0, **(options or {}))
        start = time.perf_counter()
        backend.solve(qps[0])  # set-up, compilation, first warm start
        first_ms = (time.perf_counter() - start) * 1e3
    except Exception as exc:  # noqa: BLE001 - report a backend that cannot run, keep going
        nan = float("nan")
        return BackendBench(
            name,
            nan,
            nan,
            nan,
            nan,
            None,
            nan,
            nan,
            len(qps),
            error=f"{type(exc).__name__}: {exc}",
        )
    times = np.empty(len(qps))
    results = []
    clock = time.perf_counter
    gc_was_enabled = gc.isenabled()
    gc.disable()
    cpu = time.process_time()
    try:
        for i, qp in enumerate(qps):
            t0 = clock()
            try:
                result = backend.solve(qp)
            except Exception as exc:  # noqa: BLE001 - counted as a failure
                result = exc
            times[i] = clock() - t0
            results.append(result)
    finally:
        cpu = time.process_time() - cpu
        if gc_was_enabled:
            gc.enable()
    failures, diff, violation, diff_cf = 0, 0.0, 0.0, 0.0
    closed = closed or {}
    for i, (qp, result, ref) in enumerate(zip(qps, results, u_ref, strict=True)):
        if isinstance(result, Exception):
            failures += 1
            continue
        sol = classify(qp, result, name, 0.0)
        if sol.failed:
            failures += 1
            continue
        raw = np.asarray(result.u)
        violation = max(violation, float(np.max(qp.lo - raw)), float(np.max(raw - qp.hi)))
        diff = max(diff, float(np.max(np.abs(sol.u - ref))))
        if i in closed:
            diff_cf = max(diff_cf, float(np.max(np.abs(sol.u - closed[i]))))
    us = times * 1e6
    return BackendBench(
        name,
        float(np.median(us)),
        float(np.percentile(us, 99)),
        cpu / len(qps) * 1e6,
        first_ms,
        None,
        diff,
        max(violation, 0.0),
        failures,
        diff_cf if closed else float("nan"),
    )


def closed_form_where_free(qps) -> dict[int, np.ndarray]:
    """Problem index -> the closed form H^-1 f, for the problems where it lies strictly inside
    the box: there no bound is active at the optimum, and the closed form is the answer."""
    out = {}
    for i, qp in enumerate(qps):
        u_cf = np.linalg.solve(qp.H, qp.f)
        if np.all(u_cf > qp.lo) and np.all(u_cf < qp.hi):
            out[i] = u_cf
    return out


def batched_rates(
    name: str, problems: ProblemSet, repeats: int = 3
) -> tuple[float | None, float | None]:
    """Problems per second of :func:`allocate_batch`, best of ``repeats``: (wall, CPU time)."""
    if name not in BATCH_BACKENDS:
        return None, None
    kwargs = problems.batch_kwargs()
    wall = cpu = np.inf
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        allocate_batch(**kwargs, backend=name)
        wall = min(wall, time.perf_counter() - w)
        cpu = min(cpu, time.process_time() - c)
    return len(problems) / wall, len(problems) / max(cpu, 1e-9)


def bench_backends(
    problems: ProblemSet,
    backends: list[str] | None = None,
    *,
    options: dict[str, dict] | None = None,
    progress=None,
) -> dict:
    """Run every backend (default: all available) on ``problems``; a JSON-ready report.

    ``options`` maps backend names to backend options; ``progress`` (a
    :class:`~tusk.progress.Progress` or None) is advanced once per backend.
    """
    names = available_backends() if backends is None else list(backends)
    qps = problems.qps()
    reference = make_backend("box", qps[0].n)
    u_ref = [reference.solve(qp).u for qp in qps]
    closed = closed_form_where_free(qps)
    rows: list[BackendBench] = []
    for name in names:
        row = _time_backend(name, qps, u_ref, options=(options or {}).get(name), closed=closed)
        if row.error is None:
            row.batched_per_s, row.batched_per_cpu_s = batched_rates(name, problems)
        rows.append(row)
        if progress is not None:
            progress.update(1, detail=name)
    daqp = next((r for r in rows if r.backend == "qpsolvers:daqp" and r.error is None), None)
    for row in rows:
        if daqp is not None and row.error is None:
            row.vs_daqp = row.median_us / daqp.median_us
    kinds = (
        {}
        if problems.kind is None
        else {
            str(k): int(c)
            for k, c in zip(*np.unique(problems.kind, return_counts=True), strict=True)
        }
    )
    return {
        "problems": {
            **problems.meta,
            "n": len(problems),
            "classes": kinds,
            "limits_deg": [problems.lb, problems.ub],
            "rate_dps": problems.rate,
            "l0": problems.l0,
            "l1": problems.l1,
            "no_bound_active": len(closed),
        },
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
        },
        "timing": "backend.solve(qp) per stateful solve, first call apart (median, p99: wall "
        "clock; cpu_us: mean process CPU time); batched: allocate_batch on the whole "
        "set, best of 3, wall and CPU time",
        "load_average": list(os.getloadavg()),
        "cpus": os.cpu_count(),
        "results": [asdict(r) for r in rows],
    }


def format_report(report: dict) -> str:
    """The benchmark as a plain-text table."""
    from ..plaintable import format_table

    header = [
        "backend",
        "median us",
        "p99 us",
        "cpu us",
        "x daqp",
        "first ms",
        "batched/s",
        "batched/cpu-s",
        "max|u-u_box|",
        "max|u-u_cf| free",
        "max viol",
        "fail",
    ]
    rows = []

    def rate(v):
        return "-" if v is None else f"{v:,.0f}"

    for r in report["results"]:
        if r["error"]:
            rows.append([r["backend"]] + ["-"] * 10 + [f"error: {r['error']}"])
            continue
        rows.append(
            [
                r["backend"],
                f"{r['median_us']:.1f}",
                f"{r['p99_us']:.1f}",
                f"{r['cpu_us']:.1f}",
                "-" if r["vs_daqp"] is None else f"{r['vs_daqp']:.2f}",
                f"{r['first_call_ms']:.2f}",
                rate(r["batched_per_s"]),
                rate(r["batched_per_cpu_s"]),
                f"{r['max_abs_diff_box']:.1e}",
                f"{r.get('max_abs_diff_closed_form', float('nan')):.1e}",
                f"{r['max_bound_violation']:.1e}",
                str(r["failures"]),
            ]
        )
    p = report["problems"]
    load = report.get("load_average") or [float("nan")]
    title = (
        f"{p['n']} problems ({p.get('family', 'terms')}, seed {p.get('seed')}, classes "
        f"{p.get('classes')}; {p.get('no_bound_active', '?')} with no bound active: the "
        f"u_cf column); times per stateful solve; load average {load[0]:.1f} on "
        f"{report.get('cpus')} CPUs"
    )
    return title + "\n" + format_table(header, rows)

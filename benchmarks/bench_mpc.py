"""Tick time of the MPC allocator per horizon and CasADi plugin, and its bounds over random ticks.

    python benchmarks/bench_mpc.py [--ticks N] [--horizons 5 10 20] [--solvers ...]
                                   [--bound-ticks 10000] [--json PATH]

Timing: a 400 Hz tick sequence (``dt = 2.5 ms``) on the MPC's 10 ms grid, through the slow
servos of the ``slow-servo`` tunnel preset (delay 20 ms, lag 60 ms, 100 deg/s), with the terms
of the reference airframe at 8-13 m/s drifting along the run and a target of Fz steps and a
1 Hz sinusoid, previewed over the horizon. Each tick is a whole ``MpcAllocator.step_terms``
(the servo estimate, the QP's values, the solve, the checks), timed with ``perf_counter``;
median and p99 per (horizon, plugin), beside the one-step ``box`` allocator on the same ticks
(the ratio is what to compare across machines). The load average is recorded: the figures move
with whatever else runs on the cores.

Bounds: ``--bound-ticks`` random ticks (the ``tusk-random-1`` terms, targets anywhere up to
45 deg, tick lengths 2.5/10/20 ms, resets out of the limits every 97 ticks) per exact plugin;
a violation is a command outside the position limits (or, recovering, farther out than one rate
step back toward them) or a move beyond ``rate dt``.
``--coarse`` adds horizons on a 20 ms grid (the same span with half the moves: move blocking in
time). Aim (issue 14): median at most 0.3 ms at the horizon flown onboard.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import time

import numpy as np

from tusk.allocation import Allocator
from tusk.allocation.family import airframe_B, random_family
from tusk.allocation.mpc import MpcAllocator
from tusk.allocation.servo import MPC_SOLVERS, MpcSettings, ServoModel

SLOW = ServoModel(delay_s=0.02, lag_s=0.06, rate_dps=100.0, source="slow-servo preset")
DT_S = 0.0025  # 400 Hz


def tick_sequence(n: int, seed: int = 0):
    """(A, B, targets) of ``n`` 400 Hz ticks: terms drifting with the speed, Fz steps + 1 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 160) * DT_S  # the preview reaches 20 x 10 ms ahead
    speed = 10.5 + 2.5 * np.sin(2 * np.pi * 0.05 * t)
    B = np.stack([airframe_B(0.5 * 1.2 * v * v) for v in speed])
    B *= 1 + 0.01 * rng.normal(size=B.shape)
    A = np.zeros((len(t), 6))
    A[:, 2] = -0.5 * 1.2 * speed**2 * 0.3097 * 0.4
    y = A.copy()
    y[:, 2] += np.where((t // 0.5) % 2 == 1, -1.5, 1.5) + 0.8 * np.sin(2 * np.pi * t)
    return A, B, y


def time_mpc(horizon: int, solver: str, ticks: int, grid_s: float = 0.01) -> dict:
    A, B, y = tick_sequence(ticks)
    settings = MpcSettings(horizon=horizon, dt_s=grid_s, solver=solver)
    alloc = MpcAllocator(None, mpc=settings, servo=SLOW)
    stride = int(round(settings.dt_s / DT_S))
    idx = np.arange(horizon) * stride
    return _time(
        lambda i: alloc.step_terms(A[i], B[i], y[i], DT_S, preview=y[i + idx]), ticks, alloc
    ) | {"horizon": horizon, "grid_s": grid_s, "solver": solver}


def time_box(ticks: int) -> dict:
    A, B, y = tick_sequence(ticks)
    alloc = Allocator(None)
    return _time(lambda i: alloc.step_terms(A[i], B[i], y[i], DT_S), ticks, alloc) | {
        "horizon": 1,
        "grid_s": DT_S,
        "solver": "box (one-step)",
    }


def _time(tick, ticks: int, alloc) -> dict:
    times = np.empty(ticks)
    failed = 0
    gc.disable()
    try:
        for i in range(ticks):
            start = time.perf_counter()
            sol = tick(i)
            times[i] = time.perf_counter() - start
            failed += sol.failed
    finally:
        gc.enable()
    ms = times[10:] * 1e3  # the first ticks build solver memory
    return {
        "ticks": ticks,
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        "fallbacks": int(failed),
    }


def bound_check(solver: str, ticks: int, horizon: int = 10, seed: int = 11) -> dict:
    """Violations of the position and rate bounds over ``ticks`` random ticks."""
    rng = np.random.default_rng(seed)
    fam = random_family(256, seed=seed)
    alloc = MpcAllocator(None, mpc=MpcSettings(horizon=horizon, solver=solver), servo=SLOW)
    lb, ub, rate = -25.0, 25.0, 150.0
    violations = fallbacks = recovering = 0
    worst = 0.0
    for t in range(ticks):
        if t % 97 == 0:
            alloc.reset(rng.uniform(-40, 40, 4))
        i = int(rng.integers(len(fam)))
        dt = float(rng.choice([0.0025, 0.01, 0.02]))
        u_prev = alloc.u_prev
        sol = alloc.step_terms(
            fam.A[i], fam.B[i], fam.A[i] + fam.B[i] @ rng.uniform(-45, 45, 4), dt
        )
        step = rate * dt
        over = np.concatenate(
            [
                np.abs(sol.u - u_prev) - step,
                sol.u - np.maximum(ub, u_prev - step),
                np.minimum(lb, u_prev + step) - sol.u,
            ]
        )
        worst = max(worst, float(over.max()))
        violations += int(over.max() > 1e-9)
        fallbacks += sol.failed
        recovering += sol.status == "recovering"
    return {
        "solver": solver,
        "ticks": ticks,
        "violations": violations,
        "worst_excess_deg": worst,
        "fallbacks": fallbacks,
        "recovering_ticks": recovering,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=2000, help="timed ticks per case")
    parser.add_argument("--slow-ticks", type=int, default=300, help="for qrqp, proxqp, highs")
    parser.add_argument("--horizons", type=int, nargs="+", default=[5, 10, 20])
    parser.add_argument("--solvers", nargs="+", default=list(MPC_SOLVERS))
    parser.add_argument(
        "--coarse",
        type=int,
        nargs="*",
        default=[5, 10],
        help="also these horizons on a 20 ms grid (qpoases, daqp): the same span, fewer moves",
    )
    parser.add_argument("--bound-ticks", type=int, default=10000)
    parser.add_argument("--bound-solvers", nargs="+", default=["qpoases", "daqp"])
    parser.add_argument("--json", type=str)
    args = parser.parse_args(argv)
    load_before = os.getloadavg()
    rows = [time_box(args.ticks)]
    for h in args.horizons:
        for s in args.solvers:
            n = args.slow_ticks if s in ("qrqp", "proxqp", "highs") else args.ticks
            rows.append(time_mpc(h, s, n))
    for h in args.coarse:
        for s in ("qpoases", "daqp"):
            rows.append(time_mpc(h, s, args.ticks, grid_s=0.02))
    base = rows[0]["median_ms"]
    for r in rows:
        r["ratio_to_box"] = r["median_ms"] / base
    bounds = [bound_check(s, args.bound_ticks) for s in args.bound_solvers if args.bound_ticks]
    load_after = os.getloadavg()
    head = f"{'horizon':>7} {'grid ms':>7} {'solver':<16} {'median ms':>10} {'p99 ms':>9}"
    print(f"{head} {'x box':>7} fallbacks")
    for r in rows:
        print(
            f"{r['horizon']:>7} {1000 * r['grid_s']:>7g} {r['solver']:<16} "
            f"{r['median_ms']:>10.3f} {r['p99_ms']:>9.3f} "
            f"{r['ratio_to_box']:>7.1f} {r['fallbacks']}/{r['ticks']}"
        )
    for b in bounds:
        print(
            f"bounds {b['solver']}: {b['violations']} violations in {b['ticks']} ticks "
            f"(worst excess {b['worst_excess_deg']:.1e} deg, {b['fallbacks']} fallbacks, "
            f"{b['recovering_ticks']} recovering)"
        )
    print(f"load average {load_before[0]:.1f} -> {load_after[0]:.1f} on {os.cpu_count()} CPUs")
    out = {
        "timing": rows,
        "bounds": bounds,
        "servo": SLOW.to_dict(),
        "dt_s": DT_S,
        "load_average_before_after": [load_before, load_after],
        "cpus": os.cpu_count(),
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()

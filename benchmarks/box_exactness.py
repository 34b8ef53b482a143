"""Exactness of ``box`` at 4-16 surfaces: both paths against an exact reference, degenerates too.

    nice -n 10 python benchmarks/box_exactness.py [--problems 100000] [--json PATH]

For every size of :mod:`benchmarks.bench_box` (n = 4, 8, 12, 16 surfaces, m = 3, 6 rows), half
the problems from ``sized_family(..., degenerate=False)`` and half with ``degenerate=True``
(dead surfaces, duplicate columns, empty rate boxes pinned by the policy): the compiled kernel
cold (``solve_many``) and warm-started through the sequence (the stateful backend), the Python
path warm-started, ``allocate_batch`` from the data (the compiled builder, screen and
classification around the kernel), and ``qpsolvers:quadprog`` (Goldfarb-Idnani in C, exact to
rounding) as the reference (``qpsolvers:daqp`` where quadprog refuses a problem: it fails on
``lo == hi``).
Reported per size: the largest bound violation (aim 0), the largest distance to the
reference relative to ``max(1, |u_ref|)`` (aim 1e-9), the largest distance between the paths
(in deg, and relative to ``max(1, |u_ref|)``: aim 1e-12), the largest natural KKT residual
``|u - clip(u - (Hu - f) / diag H)|`` and the most solves.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from tusk.allocation import allocate_batch, boxqp_kernel, make_backend
from tusk.allocation.family import sized_family

SIZES = [(m, n) for m in (3, 6) for n in (4, 8, 12, 16)]


def _stack(qps, name):
    return np.stack([getattr(q, name) for q in qps])


def study(m: int, n: int, problems: int, seed: int = 10, python: bool = True) -> dict:
    qps = []
    for degenerate in (False, True):
        qps += sized_family(problems // 2, n=n, k=m, seed=seed, degenerate=degenerate).qps()
    H, f, lo, hi = (_stack(qps, a) for a in ("H", "f", "lo", "hi"))
    ref = make_backend("qpsolvers:quadprog", n)
    backup = make_backend("qpsolvers:daqp", n)
    u_ref, by_daqp = [], 0
    for q in qps:
        r = ref.solve(q)
        if not r.ok:  # quadprog refuses lo == hi (an equality as two inequalities): DAQP
            r = backup.solve(q)
            by_daqp += 1
        u_ref.append(r.u)
    u_ref = np.stack(u_ref)
    out = {"m": m, "n": n, "problems": len(qps), "reference_by_daqp": by_daqp}
    paths = {}
    if boxqp_kernel.AVAILABLE:
        u = np.empty_like(f)
        state = np.zeros(f.shape, np.int8)
        boxqp_kernel.load()
        bad = boxqp_kernel.solve_many(H, f, lo, hi, u, state)
        out["compiled_failures"] = int(bad)
        paths["compiled cold"] = u
        paths["compiled warm"] = _sequence(make_backend("box", n, path="compiled"), qps)
        # allocate_batch from the data: the compiled builder, screen, solve and classification
        paths["compiled batch"] = np.concatenate(
            [
                allocate_batch(**family.batch_kwargs()).u
                for family in (
                    sized_family(problems // 2, n=n, k=m, seed=seed, degenerate=degenerate)
                    for degenerate in (False, True)
                )
            ]
        )
    if python:
        paths["python warm"], solves = _sequence(make_backend("box", n, path="python"), qps, True)
        out["max_solves_python"] = int(solves)
    scale = np.maximum(1.0, np.abs(u_ref).max(axis=1))
    for name, u in paths.items():
        g = np.einsum("nij,nj->ni", H, u) - f
        natural = np.abs(u - np.clip(u - g / np.einsum("nii->ni", H), lo, hi)).max()
        out[name] = {
            "max_bound_violation": float(max(np.max(lo - u), np.max(u - hi), 0.0)),
            "max_rel_diff_reference": float(np.max(np.abs(u - u_ref).max(axis=1) / scale)),
            "max_natural_residual": float(natural),
        }
    if boxqp_kernel.AVAILABLE and python:
        gap = np.abs(paths["compiled warm"] - paths["python warm"]).max(axis=1)
        out["max_diff_compiled_python"] = float(gap.max())
        out["max_rel_diff_compiled_python"] = float(np.max(gap / scale))
    out["reference_max_bound_violation"] = float(max(np.max(lo - u_ref), np.max(u_ref - hi), 0.0))
    return out


def _sequence(backend, qps, count: bool = False):
    us, most = [], 0
    for q in qps:
        r = backend.solve(q)
        us.append(r.u)
        most = max(most, r.iterations)
    return (np.stack(us), most) if count else np.stack(us)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", type=int, default=100_000)
    parser.add_argument("--json", type=str)
    parser.add_argument("--no-python", action="store_true", help="the compiled path only")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = []
    for m, n in SIZES:
        row = study(m, n, args.problems, python=not args.no_python)
        rows.append(row)
        paths = [k for k in row if isinstance(row[k], dict)]
        print(
            f"m={m} n={n:2d} ({row['problems']:,} problems): "
            + "; ".join(
                f"{p}: viol {row[p]['max_bound_violation']:.0e}, "
                f"ref {row[p]['max_rel_diff_reference']:.1e}, "
                f"kkt {row[p]['max_natural_residual']:.1e}"
                for p in paths
            )
            + f"; compiled-python {row.get('max_diff_compiled_python', float('nan')):.1e} deg"
            + f" ({row.get('max_rel_diff_compiled_python', float('nan')):.1e} relative)"
            + f"; most solves {row.get('max_solves_python', '-')}"
            + f"; reference by daqp {row['reference_by_daqp']}",
            flush=True,
        )
    report = {
        "rows": rows,
        "seconds": time.perf_counter() - start,
        "load_average": list(os.getloadavg()),
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()

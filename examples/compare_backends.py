# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch,osqp,cvxpy,qpsolvers,casadi]"]
# ///
"""Compare the allocation backends along a recorded run, as the onboard loop would call them.

Every installed backend gets a stateful allocator (set up once, warm-started every tick: the
one the controller set-up builds, `--controller FILE` or the default that `tusk track` flies,
with only its backend changed, weighted at the run's measured airspeed) and flies the same
validation run: at each tick the model's A(o), B(o) and the wrench the logged
command gave (A + B u_logged: reachable, so the bounds are active only where the log's commands
moved faster than the rate limit). Printed per backend: the median and p99 time of a tick and
the largest distance to the exact `box` solver. `tusk allocate bench` is the full benchmark.

python examples/compare_backends.py [--model FILE --data DIR] [--controller FILE] [--quick]
"""

from __future__ import annotations

import time

import numpy as np
from common import campaign_and_model, controller_setup, parse, parser

from tusk.allocation import available_backends
from tusk.runs import CONTROLS


def main(argv=None) -> dict:
    args = parse(parser(__doc__.split("\n\n")[0]), argv)
    setup = controller_setup(args)
    campaign, model = campaign_and_model(args)
    run = campaign.by_role("validation")[0]
    o = model.observation(run, invalid="nan")
    keep = np.isfinite(o).all(axis=1)
    o, u_log = o[keep], run.matrix(CONTROLS)[keep]
    n = 200 if args.quick else len(o)
    A, B = model.affine_terms(o[:n])
    y_des = A + np.einsum("nij,nj->ni", B, u_log[:n])
    dt = float(np.median(np.diff(run["t_s"])))
    speed = float(np.median([model.airspeed_mps(oi) for oi in o[:n]]))
    table = {}
    for name in available_backends():
        alloc = setup.replace(backend=name).allocator(model, speed_mps=speed, rate_hz=1 / dt)
        u, times = np.empty((n, 4)), np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            u[i] = alloc.step_terms(A[i], B[i], y_des[i], dt).u
            times[i] = time.perf_counter() - t0
        table[name] = (u, 1e6 * np.median(times), 1e6 * np.percentile(times, 99))
    box = table["box"][0]
    print(f"{n} ticks of {run.name} at {1 / dt:g} Hz, model {model.name}")
    print(f"controller: {setup.describe()}, weighted at {speed:.2f} m/s")
    print(f"{'backend':22s} {'median us':>10s} {'p99 us':>10s} {'max |u - u_box| deg':>20s}")
    for name, (u, med, p99) in table.items():
        print(f"{name:22s} {med:10.1f} {p99:10.1f} {np.max(np.abs(u - box)):20.2e}")
    return {k: v[1:] for k, v in table.items()}


if __name__ == "__main__":
    main()

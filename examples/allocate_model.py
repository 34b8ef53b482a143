# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch,osqp,cvxpy,qpsolvers,casadi]"]
# ///
"""Allocate with a trained model through every installed backend.

A trained model gives A(o), B(o) at an observation of a validation run; a desired wrench that
asks for more lift and a roll, beyond what the position and rate limits allow in one tick, is
allocated by every installed backend. Each allocator is the one the controller set-up builds
(`--controller FILE`, default the one `tusk track` flies: the reference servos' limits, the
coefficients weights at the airspeed the probes measure), with only its backend changed. Every
QP backend must agree with tusk's exact `box` solver; the paper's closed form ignores the bounds.

python examples/allocate_model.py [--model affine_sym.safetensors --data campaign/]
    [--controller controller.toml] [--quick]
"""

from __future__ import annotations

import numpy as np
from common import campaign_and_model, controller_setup, parse, parser

from tusk.allocation import available_backends

DT_S = 0.01


def main(argv=None) -> dict:
    args = parse(parser(__doc__.split("\n\n")[0]), argv)
    setup = controller_setup(args)
    campaign, model = campaign_and_model(args)
    run = campaign.by_role("validation")[0]
    valid = model.observation(run, invalid="nan")
    valid = valid[np.isfinite(valid).all(axis=1)]
    o = valid[len(valid) // 2]  # one observation mid-run
    A, B = model.affine_terms(o)
    y_des = A + B @ np.array([8.0, 8.0, -4.0, 2.0])  # +lift, roll right, pitch: a 2-tick reach
    speed = model.airspeed_mps(o)  # the controller weighs at the airspeed it measures
    print(f"{model.name} on {run.name}: V0 = {o[0]:.2f} m/s, alpha0 = {o[1]:.2f} deg")
    print(f"controller: {setup.describe()}")
    results = {}
    for name in available_backends():
        alloc = setup.replace(backend=name).allocator(model, speed_mps=speed, rate_hz=1 / DT_S)
        sol = alloc.step(o, y_des, dt=DT_S)
        results[name] = sol.u
        print(f"  {name:22s} u = {np.round(sol.u, 3)} deg  {sol.status}")
    box = results["box"]
    for name, u in results.items():
        if name.startswith("closed-form"):
            continue  # the paper's closed form solves the unbounded problem
        gap = float(np.max(np.abs(u - box)))
        assert gap < 1e-4, f"{name} differs from box by {gap:.2e} deg"
    print(f"every QP backend within 1e-4 deg of box ({len(results)} backends)")
    return results


if __name__ == "__main__":
    main()

# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control"]
# ///
"""Allocate a wrench with tusk: one problem, a few loop ticks, a batch, and every backend.

python examples/allocate_basic.py
"""

from __future__ import annotations

import numpy as np

from tusk.allocation import (
    AllocationProblem,
    Allocator,
    allocate_batch,
    available_backends,
    solve_allocation,
)
from tusk.allocation.family import airframe_B
from tusk.allocation.servo import SERVO_LIMIT_DEG, SERVO_RATE_DPS
from tusk.controller import ControllerSetup

LIM, RATE = SERVO_LIMIT_DEG, SERVO_RATE_DPS  # the reference servos: +-25 deg, 150 deg/s


class ReferenceAirframe:
    """A stand-in for a learned model: ``affine_terms(o)`` with B from the reference airframe
    at the airspeed o[0] [m/s] (a trained tusk model has the same method)."""

    def affine_terms(self, o):
        o = np.atleast_2d(o)
        q = 0.5 * 1.2 * o[:, 0] ** 2
        A = np.zeros((len(o), 6))
        A[:, 2] = -q * 0.3097 * 0.4  # lift at CL 0.4 [N], down is +z
        return A, np.stack([airframe_B(qi) for qi in q])


def main() -> None:
    model = ReferenceAirframe()
    o = np.array([10.0] + [0.0] * 12)  # V0 = 10 m/s, the other channels unused here
    A, B = model.affine_terms(o)
    y_des = A[0] + np.array([0.0, 0.5, -2.0, 1.5, 0.3, -0.2])  # more lift, roll right, ...

    # One problem, the default exact backend ("box"), the reference servos' limits, 10 ms step.
    problem = AllocationProblem(A=A[0], B=B[0], y_des=y_des, lb=-LIM, ub=LIM, rate=RATE, dt=0.01)
    sol = solve_allocation(problem)
    print(
        f"box: u = {sol.u.round(3)} deg, status {sol.status}, "
        f"wrench residual {np.linalg.norm(sol.wrench_residual):.3f}"
    )
    print(f"closed form (the paper): {problem.closed_form().round(3)} deg")

    # The loop: a stateful allocator, warm-started every tick; it never raises. Built by hand
    # here (W = I, the allocation defaults l0, l1); a controller set-up builds the one that
    # `tusk track` and `tusk onboard` fly (the coefficients weights at an airspeed).
    alloc = Allocator(model, backend="box", limits={"lb": -LIM, "ub": LIM, "rate": RATE})
    for tick in range(5):
        s = alloc.step(o, y_des, dt=0.01)
        print(f"tick {tick}: u = {s.u.round(2)}, {s.status}, saturated={s.saturated}")
    bad = alloc.step(o, np.full(6, np.nan), dt=0.01)
    print(f"NaN target -> {bad.status}: holds u = {bad.u.round(2)}")
    flown = ControllerSetup().allocator(model, speed_mps=10.0, rate_hz=100.0)
    s = flown.step(o, y_des, dt=0.01)
    print(f"the default controller set-up's allocator: u = {s.u.round(2)}, {s.status}")

    # Many problems at once, exactly (log replay).
    speeds = np.linspace(7, 14, 1000)
    A_b, B_b = model.affine_terms(np.column_stack([speeds, np.zeros((1000, 12))]))
    batch = allocate_batch(A_b, B_b, A_b + y_des - A[0], lb=-LIM, ub=LIM)
    print(f"batch: {batch.saturated.mean():.0%} of 1000 problems saturated")

    # Every installed backend on the same problem, against box.
    for name in available_backends():
        other = solve_allocation(problem, backend=name)
        print(
            f"  {name:20s} max |u - u_box| = {np.max(np.abs(other.u - sol.u)):.1e}"
            f"  ({other.status}, {other.solve_time_s * 1e6:.0f} us)"
        )


if __name__ == "__main__":
    main()

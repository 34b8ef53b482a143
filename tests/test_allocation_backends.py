"""Every installed backend against known answers, the closed form and the exact ``box`` solver.

Tolerances (relative to ``max(1, |u|_inf)``): exact backends 1e-9, OSQP-based 1e-5, others 1e-6,
except Clarabel and HiGHS through qpsolvers at 1e-5: on 12,000 problems of the benchmark family
they were off by up to 9e-6 and 8e-6 (near-degenerate bounds for the interior-point Clarabel; a
variable near zero for HiGHS's QP solver), whatever their tolerance settings. Iterative solvers'
answers are projected into the box (as the allocator does) before bound checks; no returned
``u`` may then violate a bound by more than 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.allocation_problems import (
    dead_actuator_problem,
    diagonal_problem,
    halfspace_problem,
    ill_conditioned_problem,
    rank_deficient_problem,
    recovering_problem,
)
from tusk.allocation import AllocationProblem, Status, available_backends, solve_allocation
from tusk.allocation.backends import backend_is_exact
from tusk.allocation.solution import kkt_residual

AVAILABLE = available_backends()
# Known backends, skipped where not installed (python-control style).
KNOWN = [
    "closed-form",
    "closed-form-clip",
    "box",
    "osqp",
    "cvxpy",
    "qpsolvers:clarabel",
    "qpsolvers:daqp",
    "qpsolvers:highs",
    "qpsolvers:osqp",
    "qpsolvers:proxqp",
    "qpsolvers:quadprog",
    "qpsolvers:scs",
    "casadi",
    "casadi:qrqp",
    "casadi:daqp",
    "casadi:osqp",
    "casadi:proxqp",
]
CONSTRAINED = [b for b in KNOWN if not b.startswith("closed-form")]
G_CAPABLE = [b for b in CONSTRAINED if b != "box"]


def params(names):
    return [
        pytest.param(n, marks=pytest.mark.skipif(n not in AVAILABLE, reason=f"{n} not installed"))
        for n in names
    ]


LOOSE = {"qpsolvers:clarabel", "qpsolvers:highs"}


def tolerance(name: str) -> float:
    if backend_is_exact(name):
        return 1e-9
    return 1e-5 if "osqp" in name or name in LOOSE else 1e-6


def rel_err(u, ref) -> float:
    return float(np.max(np.abs(u - ref)) / max(1.0, float(np.max(np.abs(ref)))))


PROFILE = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def problems(draw, *, inside: bool):
    """Well-posed problems (l0 + l1 >= 1e-5); ``inside``: the closed form lies in the box."""
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.floats(0.01, 1.0))
    l0 = draw(st.floats(1e-5, 1e-2))
    l1 = draw(st.floats(0.0, 1e-2))
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(6, 4)) * scale
    A = rng.normal(size=6)
    y_des = A + B @ rng.uniform(-30, 30, 4) + rng.normal(size=6) * scale
    u_prev = rng.uniform(-20, 20, 4)
    base = AllocationProblem(A=A, B=B, y_des=y_des, u_prev=u_prev, l0=l0, l1=l1)
    u_star = base.closed_form()
    if inside:
        lb = u_star - rng.uniform(0.1, 5.0, 4)
        ub = u_star + rng.uniform(0.1, 5.0, 4)
        dt = 0.01
        rate = (np.abs(u_star - u_prev) + rng.uniform(0.1, 2.0, 4)) / dt
    else:
        # limits at +-25 and a rate step of 0.5-5 deg: something binds unless u* is close
        lb, ub = -25.0, 25.0
        dt = 0.01
        rate = rng.uniform(50.0, 500.0, 4)
    return AllocationProblem(
        A=A, B=B, y_des=y_des, u_prev=u_prev, l0=l0, l1=l1, lb=lb, ub=ub, rate=rate, dt=dt
    )


@pytest.mark.parametrize("name", params(KNOWN))
@PROFILE
@given(problem=problems(inside=True))
def test_inside_every_backend_returns_the_closed_form(name, problem):
    u_star = problem.closed_form()
    sol = solve_allocation(problem, backend=name)
    assert sol.status == Status.OPTIMAL
    assert rel_err(sol.u, u_star) <= tolerance(name)
    assert not sol.saturated and not sol.failed


@pytest.mark.parametrize("name", params(CONSTRAINED))
@PROFILE
@given(problem=problems(inside=False))
def test_bounds_bind_every_backend_agrees_with_box(name, problem):
    ref = solve_allocation(problem, backend="box")
    sol = solve_allocation(problem, backend=name)
    tol = tolerance(name)
    assert rel_err(sol.u, ref.u) <= tol
    qp = problem.to_qp()
    assert sol.primal_residual <= 1e-9
    assert np.all(sol.u >= qp.lo - 1e-9) and np.all(sol.u <= qp.hi + 1e-9)
    scale = max(1.0, float(np.max(np.abs(ref.u))))
    assert sol.kkt_residual <= 10 * tol * scale
    assert ref.kkt_residual <= 1e-9 * scale
    # a saturated target is reported as saturated, never as a failure
    if ref.status == Status.SATURATED:
        assert sol.status in (Status.SATURATED, Status.INACCURATE) and sol.saturated


@pytest.mark.parametrize("saturate", [False, True])
@pytest.mark.parametrize("name", params(CONSTRAINED))
def test_diagonal_problem_known_answer(name, saturate):
    problem, expected = diagonal_problem(saturate=saturate)
    sol = solve_allocation(problem, backend=name)
    assert rel_err(sol.u, expected) <= tolerance(name)
    assert sol.saturated == saturate
    if saturate:  # the active bounds are exactly where the free optimum is outside
        free = np.clip(expected, -25, 25)
        assert np.array_equal(sol.active_upper | sol.active_lower, np.abs(free) >= 25.0)


@pytest.mark.parametrize("name", params(CONSTRAINED))
def test_empty_rate_box_recovers_at_the_rate_limit(name):
    problem, expected = recovering_problem()
    sol = solve_allocation(problem, backend=name)
    assert sol.status == Status.RECOVERING
    assert rel_err(sol.u, expected) <= tolerance(name)
    assert sol.active_lower[0] and sol.active_upper[0]  # pinned: both bounds
    assert sol.saturated and not sol.failed


@pytest.mark.parametrize("name", params(KNOWN))
def test_dead_actuator_goes_to_its_regularization_target(name):
    """A zero column of B: that actuator only feels l0 and l1; the others meet the target."""
    problem, expected = dead_actuator_problem()
    sol = solve_allocation(problem, backend=name)
    assert rel_err(sol.u, expected) <= tolerance(name)
    assert np.max(np.abs(sol.wrench_residual)) <= 1e-6 * 30


@pytest.mark.parametrize("name", params(KNOWN))
def test_rank_deficient_B_splits_equally(name):
    """Two identical columns: the regularization makes the split equal, and unique."""
    problem = rank_deficient_problem()
    ref = solve_allocation(problem, backend="box")
    sol = solve_allocation(problem, backend=name)
    assert abs(ref.u[0] - ref.u[1]) <= 1e-12 * 25
    assert rel_err(sol.u, ref.u) <= tolerance(name)
    assert abs(sol.u[0] - sol.u[1]) <= tolerance(name) * 25


@pytest.mark.parametrize("name", params(G_CAPABLE))
def test_general_constraints_known_answer(name):
    problem, expected = halfspace_problem()
    sol = solve_allocation(problem, backend=name)
    assert rel_err(sol.u, expected) <= tolerance(name)
    assert sol.active_rows is not None and sol.active_rows.tolist() == [True]
    assert sol.status == Status.SATURATED
    assert sol.kkt_residual <= 10 * tolerance(name) * 3.0


@pytest.mark.parametrize("name", ["box", "closed-form-clip"])
def test_box_only_backends_refuse_general_constraints(name):
    problem, _ = halfspace_problem()
    with pytest.raises(ValueError, match=r"box constraints only.*qpsolvers:daqp"):
        solve_allocation(problem, backend=name)


@pytest.mark.parametrize("name", params(KNOWN))
def test_condition_number_1e8(name):
    """Defined behaviour at cond(H) = 1e8, where double precision leaves about 1e-8:

    exact backends return ``u0`` to 1e-7 relative (``cond * eps``); iterative ones may stop
    anywhere along directions the wrench barely sees, but their objective is optimal to 1e-6 of
    the target's size. None fails, every command is feasible."""
    problem, u0 = ill_conditioned_problem(1e8)
    assert np.linalg.cond(problem.to_qp().H) > 5e7
    sol = solve_allocation(problem, backend=name)
    assert sol.status.solved
    assert sol.primal_residual <= 1e-9
    target = float(np.sum((problem.y_des - problem.A) ** 2))
    assert problem.objective(sol.u) - problem.objective(u0) <= 1e-6 * target
    if backend_is_exact(name):
        assert rel_err(sol.u, u0) <= 1e-7


def test_box_exact_at_condition_1e8_with_bounds_active():
    """With a bound active, ``box`` matches bounded least squares on the stacked (better
    conditioned, cond 1e4) form to 1e-7 relative."""
    from scipy.optimize import lsq_linear

    base, _ = ill_conditioned_problem(1e8)
    problem = AllocationProblem(
        A=base.A,
        B=base.B,
        y_des=base.y_des,
        u_prev=base.u_prev,
        u_trim=base.u_trim,
        l0=base.l0,
        l1=base.l1,
        lb=-25.0,
        ub=[25.0, 25.0, 25.0, 6.0],
    )
    sol = solve_allocation(problem, backend="box")
    lam = problem.l0 + problem.l1
    M = np.vstack([problem.B, np.sqrt(lam) * np.eye(4)])
    c = np.concatenate(
        [
            problem.y_des - problem.A,
            (problem.l1 * problem.u_prev + problem.l0 * problem.u_trim) / np.sqrt(lam),
        ]
    )
    ref = lsq_linear(M, c, bounds=(problem.lb, problem.ub), method="bvls", tol=1e-15).x
    assert sol.status == Status.SATURATED and sol.active_upper.tolist() == [0, 0, 0, 1]
    assert rel_err(sol.u, ref) <= 1e-7


def test_closed_form_reports_violated_bounds_and_clip_reports_clipping():
    problem, expected = diagonal_problem(saturate=True)
    cf = solve_allocation(problem, backend="closed-form")
    clip = solve_allocation(problem, backend="closed-form-clip")
    assert cf.status == Status.UNCONSTRAINED and cf.primal_residual > 1.0
    assert clip.status == Status.CLIPPED
    # diagonal H: clipping happens to be optimal here, and the KKT residual says so
    assert rel_err(clip.u, expected) <= 1e-12 and kkt_residual(problem.to_qp(), clip.u) < 1e-12


def test_clipping_is_not_optimal_when_actuators_couple():
    rng = np.random.default_rng(7)
    B = rng.normal(size=(6, 4))
    problem = AllocationProblem(
        A=np.zeros(6), B=B, y_des=B @ np.array([40, -3, 2, 1.0]), lb=-25, ub=25
    )
    box = solve_allocation(problem, backend="box")
    clip = solve_allocation(problem, backend="closed-form-clip")
    assert problem.objective(box.u) < problem.objective(clip.u)
    assert clip.kkt_residual > 1e-3 and box.kkt_residual < 1e-9

"""The stateful Allocator: ticks, warm starts, u_prev, and safe fallbacks that never raise."""

from __future__ import annotations

import numpy as np
import pytest

from tests.allocation_problems import diagonal_problem
from tusk.allocation import AllocationProblem, Allocator, Status, solve_allocation
from tusk.allocation.family import random_family
from tusk.errors import AllocationError

B = np.vstack([np.eye(4), np.zeros((2, 4))])


class AffineModel:
    """``A(o) = a o[0]``, ``B(o) = B0 (1 + 0.05 o[1])``, batched like a learned model."""

    def __init__(self):
        self.B0 = np.random.default_rng(0).normal(size=(6, 4)) * 0.3

    def affine_terms(self, o):
        o = np.atleast_2d(o)
        A = np.outer(o[:, 0], np.linspace(-1, 1, 6))
        Bm = self.B0[None] * (1.0 + 0.05 * o[:, 1])[:, None, None]
        return A, Bm


def test_step_rate_limits_and_tracks_u_prev():
    alloc = Allocator(None, limits={"lb": -25, "ub": 25, "rate": 150})
    y = np.array([10.0, -10.0, 3.0, 0.0, 0.0, 0.0])
    us = [alloc.step_terms(np.zeros(6), B, y, 0.01).u for _ in range(8)]
    steps = np.diff(np.vstack([np.zeros(4), *us]), axis=0)
    assert np.all(np.abs(steps) <= 1.5 + 1e-12)  # 150 deg/s * 0.01 s
    assert us[0][0] == 1.5 and us[0][1] == -1.5
    # reached; at rest only l0 (toward trim 0) pulls: (1 + l0) u = 3
    assert abs(us[-1][2] - 3.0 / (1 + 1e-4)) < 1e-6
    assert np.array_equal(alloc.u_prev, us[-1])


def test_step_matches_solve_allocation_on_each_tick():
    """Warm-started ticks give the same answers as cold one-shot solves of the same problems."""
    model = AffineModel()
    alloc = Allocator(
        model,
        backend="box",
        limits={"lb": -20, "ub": 20, "rate": 100},
        weights=np.linspace(1, 2, 6),
        l0=1e-3,
        l1=1e-2,
        u_trim=[1, 0, 0, 0],
    )
    rng = np.random.default_rng(1)
    for _ in range(30):
        o = rng.normal(size=13)
        y = rng.normal(size=6) * 5
        u_prev = alloc.u_prev
        sol = alloc.step(o, y, 0.02)
        A, Bm = model.affine_terms(o[None])
        p = AllocationProblem(
            A=A[0],
            B=Bm[0],
            y_des=y,
            u_prev=u_prev,
            u_trim=[1, 0, 0, 0],
            W=np.linspace(1, 2, 6),
            l0=1e-3,
            l1=1e-2,
            lb=-20,
            ub=20,
            rate=100,
            dt=0.02,
        )
        ref = solve_allocation(p)
        assert np.allclose(sol.u, ref.u, rtol=0, atol=1e-12) and sol.status == ref.status
        assert np.allclose(sol.wrench, A[0] + Bm[0] @ sol.u)


@pytest.mark.parametrize(
    "bad, status",
    [
        ({"y_des": [np.nan, 0, 0, 0, 0, 0]}, Status.FALLBACK_NAN),
        ({"A": np.full(6, np.inf)}, Status.FALLBACK_NAN),
        ({"B": np.full((6, 4), np.nan)}, Status.FALLBACK_NAN),
        ({"dt": np.nan}, Status.FALLBACK_NAN),
        ({"dt": -0.01}, Status.FALLBACK_INPUT),
        ({"B": np.ones((5, 4))}, Status.FALLBACK_INPUT),
        ({"y_des": "junk"}, Status.FALLBACK_INPUT),
    ],
)
def test_bad_input_gives_the_safe_command_never_an_exception(bad, status):
    alloc = Allocator(None, limits={"lb": -25, "ub": 25, "rate": 150})
    alloc.u_prev = [30.0, 5.0, -3.0, 0.0]  # above ub: the safe command moves toward it
    args = {"A": np.zeros(6), "B": B, "y_des": np.ones(6), "dt": 0.01, **bad}
    sol = alloc.step_terms(**args)
    assert sol.status == status and sol.failed and not sol.saturated
    if "dt" in bad:
        expected = [30.0, 5.0, -3.0, 0.0]  # no usable dt: hold
    else:
        expected = [28.5, 5.0, -3.0, 0.0]  # u_prev clamped into the current box
    assert sol.u.tolist() == expected and alloc.u_prev.tolist() == expected
    assert alloc.counts[status] == 1


def test_model_errors_and_nan_observations_fall_back():
    class Broken:
        def affine_terms(self, o):
            raise RuntimeError("weights not loaded")

    alloc = Allocator(Broken())
    sol = alloc.step(np.zeros(13), np.ones(6), 0.01)
    assert sol.status == Status.FALLBACK_INPUT and "weights not loaded" in sol.info
    alloc = Allocator(AffineModel())
    o = np.zeros(13)
    o[3] = np.nan
    assert alloc.step(o, np.ones(6), 0.01).status == Status.FALLBACK_NAN
    assert alloc.step(np.zeros(13), np.ones(6), 0.01).status.solved


def test_solver_failure_falls_back_and_says_why():
    alloc = Allocator(None, backend="box")

    def explode(qp):
        raise FloatingPointError("singular")

    alloc.backend.solve = explode
    alloc.u_prev = [1.0, 2.0, 3.0, 4.0]
    sol = alloc.step_terms(np.zeros(6), B, np.ones(6), 0.01)
    assert sol.status == Status.FALLBACK_SOLVER and "singular" in sol.info
    assert sol.u.tolist() == [1.0, 2.0, 3.0, 4.0]


def test_saturation_is_reported_as_saturation_not_failure():
    problem, expected = diagonal_problem(saturate=True)
    alloc = Allocator(
        None, limits={"lb": -25, "ub": 25, "rate": np.inf}, l0=problem.l0, l1=problem.l1
    )
    alloc.u_prev = problem.u_prev
    sol = alloc.step_terms(problem.A, problem.B, problem.y_des, 0.01)
    assert sol.status == Status.SATURATED and sol.saturated and not sol.failed
    assert np.allclose(sol.u, expected, atol=1e-12)
    assert np.linalg.norm(sol.wrench_residual) > 1.0  # the target was not reachable


def test_reset_and_u_prev_setter():
    alloc = Allocator(None, u_trim=[1.0, 0, 0, 0])
    assert alloc.u_prev.tolist() == [1.0, 0, 0, 0]
    alloc.step_terms(np.zeros(6), B, np.full(6, 20.0), 0.01)
    alloc.reset()
    assert alloc.u_prev.tolist() == [1.0, 0, 0, 0] and not alloc.counts
    alloc.reset(u_prev=[2, 2, 2, 2])
    assert alloc.u_prev.tolist() == [2.0] * 4
    with pytest.raises(AllocationError, match="u_prev"):
        alloc.u_prev = [0, np.nan, 0, 0]


def test_construction_errors_are_raised_early():
    with pytest.raises(AllocationError, match="box constraints only"):
        Allocator(None, backend="box", G=np.ones((1, 4)), h=[1.0])
    with pytest.raises(AllocationError, match="l0, l1"):
        Allocator(None, l0=0.0, l1=0.0)
    with pytest.raises(AllocationError, match="limits"):
        Allocator(None, limits={"lb": 5, "ub": -5})


@pytest.mark.parametrize("backend", ["osqp", "qpsolvers:daqp", "casadi"])
def test_stateful_iterative_backends_follow_box_over_a_sequence(backend):
    pytest.importorskip(backend.split(":")[0])
    ps = random_family(60, seed=4)
    ref = Allocator(None, backend="box")
    alloc = Allocator(None, backend=backend)
    for i in range(len(ps)):
        a = ref.step_terms(ps.A[i], ps.B[i], ps.y_des[i], ps.dt[i])
        b = alloc.step_terms(ps.A[i], ps.B[i], ps.y_des[i], ps.dt[i])
        assert np.max(np.abs(a.u - b.u)) <= 1e-5 * 25
        alloc.u_prev = ref.u_prev  # same problems on both sides


def test_module_docstring_example_runs():
    import doctest

    import tusk.allocation.allocator as module

    assert doctest.testmod(module).failed == 0

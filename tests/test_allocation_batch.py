"""allocate_batch: exact and equal to the one-problem solvers, with NaN rows and the policy."""

from __future__ import annotations

import numpy as np
import pytest

from tests.allocation_problems import diagonal_problem, recovering_problem
from tusk.allocation import AllocationProblem, allocate_batch, solve_allocation
from tusk.allocation.batch import solve_box_batch
from tusk.allocation.boxqp import solve_box_qp
from tusk.allocation.family import random_family
from tusk.errors import AllocationError


def test_batch_equals_single_solves_on_the_family():
    ps = random_family(600, seed=2)
    batch = allocate_batch(**ps.batch_kwargs())
    for i in range(0, len(ps), 7):
        sol = solve_allocation(ps.problem(i))
        assert np.max(np.abs(batch.u[i] - sol.u)) <= 1e-11 * 25
        assert batch.status[i] == sol.status.value
        assert np.array_equal(batch.active_lower[i], sol.active_lower)
        assert np.array_equal(batch.active_upper[i], sol.active_upper)
        assert np.allclose(batch.wrench[i], sol.wrench)
    assert set(batch.status) == {"optimal", "saturated"}
    assert batch.saturated.sum() == (batch.status == "saturated").sum()


def random_box_qps(N: int, seed: int):
    """Random non-M-matrix box QPs in [-1, 1]^4; some make the active-set iteration cycle."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(N, 6, 4))
    H = np.einsum("nki,nkj->nij", M, M) + 1e-3 * np.eye(4)
    return H, rng.normal(size=(N, 4)) * 5, -np.ones((N, 4)), np.ones((N, 4))


def test_batched_kernel_handles_cycling_problems_exactly():
    H, f, lo, hi = random_box_qps(4000, seed=3)
    u, state = solve_box_batch(H, f, lo, hi, max_iter=2)  # force the fallbacks
    for i in range(0, len(f), 97):
        ui, si, _ = solve_box_qp(H[i].tolist(), f[i].tolist(), lo[i].tolist(), hi[i].tolist())
        assert np.max(np.abs(u[i] - ui)) < 1e-12 and state[i].tolist() == si.tolist()


def test_one_by_one_fallback_is_exact():
    H, f, lo, hi = random_box_qps(300, seed=4)
    ref, _ = solve_box_batch(H, f, lo, hi)
    u, _ = solve_box_batch(H, f, lo, hi, max_iter=0)  # every problem by the dual method
    assert np.max(np.abs(u - ref)) < 1e-12


def test_nan_rows_get_the_safe_command_and_the_rest_is_untouched():
    ps = random_family(50, seed=5)
    kw = ps.batch_kwargs()
    clean = allocate_batch(**kw)
    B = kw["B"].copy()
    B[3, 0, 0] = np.nan
    y = kw["y_des"].copy()
    y[7, 2] = np.inf
    dt = kw["dt"].copy()
    dt[9] = np.nan
    out = allocate_batch(**{**kw, "B": B, "y_des": y, "dt": dt})
    bad = [3, 7, 9]
    assert out.status[bad].tolist() == ["fallback-nan"] * 3 and out.failed[bad].all()
    good = np.setdiff1d(np.arange(50), bad)
    assert np.array_equal(out.u[good], clean.u[good])
    lo = np.maximum(-25, ps.u_prev[3] - 150 * ps.dt[3])
    hi = np.minimum(25, ps.u_prev[3] + 150 * ps.dt[3])
    assert np.array_equal(out.u[3], np.clip(ps.u_prev[3], lo, hi))
    assert np.array_equal(out.u[9], np.clip(ps.u_prev[9], -25, 25))  # no dt: hold
    assert np.isnan(out.wrench[bad]).all()


def test_batch_policy_closed_forms_and_shared_B():
    problem, expected = recovering_problem()
    out = allocate_batch(
        problem.A[None],
        problem.B,
        problem.y_des[None],
        u_prev=problem.u_prev[None],
        l0=problem.l0,
        l1=problem.l1,
        lb=-25,
        ub=25,
        rate=150,
        dt=0.01,
    )
    assert out.status.tolist() == ["recovering"] and np.allclose(out.u[0], expected)
    problem, expected = diagonal_problem(saturate=True)
    kw = dict(u_prev=problem.u_prev, l0=problem.l0, l1=problem.l1, lb=-25, ub=25)
    cf = allocate_batch(
        problem.A[None], problem.B, problem.y_des[None], **kw, backend="closed-form"
    )
    clip = allocate_batch(
        problem.A[None], problem.B, problem.y_des[None], **kw, backend="closed-form-clip"
    )
    assert cf.status[0] == "unconstrained" and np.allclose(cf.u[0], problem.closed_form())
    assert clip.status[0] == "clipped" and np.allclose(clip.u[0], expected)


def test_batch_argument_errors():
    with pytest.raises(AllocationError, match="osqp"):
        allocate_batch(np.zeros((2, 6)), np.zeros((6, 4)), np.zeros((2, 6)), backend="osqp")
    with pytest.raises(AllocationError, match="B: shape"):
        allocate_batch(np.zeros((2, 6)), np.zeros((3, 6, 4)), np.zeros((2, 6)))
    with pytest.raises(AllocationError, match="dt"):
        allocate_batch(np.zeros((2, 6)), np.ones((6, 4)), np.zeros((2, 6)), rate=100)
    with pytest.raises(AllocationError, match="lb, ub"):
        allocate_batch(np.zeros((2, 6)), np.ones((6, 4)), np.zeros((2, 6)), lb=1, ub=0)


@pytest.mark.parametrize("W", [None, np.array([0.0, 1, 2, 0, 1, 3]), "full"])
def test_fallback_rows_are_exactly_the_rows_with_non_finite_data(W):
    # the batch screens rows by H and f (inf or NaN anywhere in a row's data makes them
    # non-finite): zero weights, zero columns of B and zero targets must not hide a bad entry
    ps = random_family(400, seed=8)
    kw = ps.batch_kwargs()
    if isinstance(W, str):
        W = np.random.default_rng(1).normal(size=(6, 6))
        W[:, 2] = 0.0  # W'W with a zero row and column
    rng = np.random.default_rng(9)
    data = {
        "B": kw["B"].copy(),
        "A": kw["A"].copy(),
        "y_des": kw["y_des"].copy(),
        "u_prev": kw["u_prev"].copy(),
        "u_trim": np.zeros_like(kw["u_prev"]),
        "dt": kw["dt"].copy(),
    }
    data["B"][::5, :, 1] = 0.0  # dead surfaces
    data["A"][::3] = 0.0
    expected_bad = np.zeros(len(ps), bool)
    for i in rng.choice(len(ps), size=120, replace=False):
        name = rng.choice(list(data))
        arr = data[name]
        idx = (i,) + tuple(rng.integers(0, s) for s in arr.shape[1:])
        arr[idx] = rng.choice([np.nan, np.inf, -np.inf])
        expected_bad[i] = True
    out = allocate_batch(**{**kw, **data, "W": W})
    assert np.array_equal(out.failed, expected_bad)
    for i in np.flatnonzero(~expected_bad)[
        ::9
    ]:  # the good rows are the problems solved one by one
        sol = solve_allocation(
            AllocationProblem(
                A=data["A"][i],
                B=data["B"][i],
                y_des=data["y_des"][i],
                u_prev=data["u_prev"][i],
                W=W,
                l0=ps.l0,
                l1=ps.l1,
                lb=ps.lb,
                ub=ps.ub,
                rate=ps.rate,
                dt=float(data["dt"][i]),
            )
        )
        assert np.max(np.abs(out.u[i] - sol.u)) <= 1e-11 * 25
        assert out.status[i] == sol.status.value
    assert np.isnan(out.wrench[expected_bad]).all() and np.isfinite(out.u).all()

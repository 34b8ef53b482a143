"""The compiled path's standard form, one-shot and batch against the numpy path (the reference).

The compiled builder (``boxqp_kernel.build``) is the same math as ``qp_terms``, ``rate_step`` and
``rate_box``; these tests hold the two to 1e-12 (relative to max(1, |x|)) and the answers built
on them to identical statuses and active sets, on random and degenerate problems.
"""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import (
    AllocationProblem,
    allocate_batch,
    boxqp_kernel,
    solve_allocation,
)
from tusk.allocation.boxqp import compiled
from tusk.allocation.family import sized_family
from tusk.allocation.problem import qp_terms, rate_box, rate_step, weight_rows, weight_terms

needs_numba = pytest.mark.skipif(not compiled(), reason="numba not installed (tusk-control[fast])")
RNG_W = np.random.default_rng(3)
WEIGHTS = {
    "none": None,
    "diagonal": np.array([1.0, 0.0, 2.0, 0.5, 1.0, 3.0]),
    # weights with couplings between wrench rows (a W of random normal entries has a W'W so
    # ill-conditioned that the numpy paths themselves differ by 1e-12 on it)
    "full": np.diag([1.0, 0.5, 2.0, 1.0, 1.0, 3.0]) + 0.2 * RNG_W.normal(size=(6, 6)),
}


def _close(a, b, tol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    same_inf = (a == b) | (np.isnan(a) & np.isnan(b))
    scale = np.maximum(1.0, np.abs(b))
    with np.errstate(invalid="ignore"):
        return bool(np.all(same_inf | (np.abs(a - b) <= tol * scale)))


def _problems(m=6, n=4, count=120, seed=0):
    """Half plain, half degenerate (dead and duplicate surfaces, empty rate boxes), and a
    rank-deficient B where m = 3 < n."""
    half = count // 2
    return [
        *(sized_family(half, n=n, k=m, seed=seed).problem(i) for i in range(half)),
        *(
            sized_family(half, n=n, k=m, seed=seed + 1, degenerate=True).problem(i)
            for i in range(half)
        ),
    ]


@pytest.mark.parametrize("weights", list(WEIGHTS))
@pytest.mark.parametrize("m, n", [(6, 4), (3, 4), (3, 8)])
@pytest.mark.parametrize("how", ["python", "compiled"])
def test_the_compiled_builder_is_qp_terms_and_rate_box(weights, m, n, how):
    if how == "compiled" and not compiled():
        pytest.skip("numba not installed")
    if how == "compiled":
        boxqp_kernel.load()
        build = boxqp_kernel.build  # compiled (inlined into its callers, callable alone too)
        assert hasattr(build, "py_func")
    else:
        build = boxqp_kernel.PYTHON["build"]
    W = WEIGHTS[weights]
    W = None if W is None else (W[:m] if W.ndim == 1 else W[:m, :m])
    pinned_seen = 0
    for p in _problems(m, n, count=60):
        H_ref, f_ref = qp_terms(
            p.B, p.y_des - p.A, p.u_prev, p.u_trim, l0=p.l0, l1=p.l1, **_named(weight_terms(W))
        )
        lo_ref, hi_ref, rec = rate_box(p.u_prev, p.lb, p.ub, rate_step(p.rate, p.dt))
        H, f, lo, hi = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
        pin = np.empty(n, np.int8)
        pinned = build(
            p.B, p.A, p.y_des, p.u_prev, p.u_trim, weight_rows(W, m), p.l0, p.l1, p.lb, p.ub,
            p.rate, p.dt, H, f, lo, hi, np.empty((n, m)), np.empty(m), pin,
        )  # fmt: skip
        assert _close(H, H_ref) and _close(f, f_ref)
        assert np.array_equal(H, H.T)
        assert np.array_equal(lo, lo_ref) and np.array_equal(hi, hi_ref)  # no sums: exact
        expected_pin = np.zeros(n, bool) if rec is None else rec
        assert np.array_equal(pin.astype(bool), expected_pin) and pinned == expected_pin.sum()
        pinned_seen += pinned
    assert pinned_seen > 0  # the empty-box policy was exercised


def _named(terms):
    w2, Q = terms
    return {"w2": w2, "Q": Q}


# 6 x 8 with weights is left out of the 1e-12 check: with duplicate surfaces and W up to 3
# its H is ill-conditioned enough that the rounding of B'QB (BLAS's order against the loops')
# moves u by up to 2.7e-12 relative, as the compiled and Python solvers differ by 3.7e-12 on
# one and the same H there (docs/allocation.md, "Exactness")
ONE_SHOT_CASES = [(w, 6, 4) for w in WEIGHTS] + [(w, 3, 8) for w in WEIGHTS] + [("none", 6, 8)]


@needs_numba
@pytest.mark.parametrize("weights, m, n", ONE_SHOT_CASES)
def test_the_compiled_one_shot_agrees_with_the_numpy_path(weights, m, n):
    W = WEIGHTS[weights]
    W = None if W is None else (W[:m] if W.ndim == 1 else W[:m, :m])
    statuses = set()
    for p in _problems(m, n, count=80, seed=4):
        problem = AllocationProblem(
            A=p.A, B=p.B, y_des=p.y_des, u_prev=p.u_prev, u_trim=p.u_trim, W=W, l0=p.l0,
            l1=p.l1, lb=p.lb, ub=p.ub, rate=p.rate, dt=p.dt,
        )  # fmt: skip
        fast = solve_allocation(problem, backend="box")
        reference = solve_allocation(problem, backend="box", path="python")
        assert _close(fast.u, reference.u)
        assert fast.status == reference.status
        assert np.array_equal(fast.active, reference.active)
        assert _close(fast.qp.H, reference.qp.H) and _close(fast.qp.f, reference.qp.f)
        assert fast.kkt_residual <= 1e-9 and fast.primal_residual == 0.0
        assert _close(fast.wrench, reference.wrench)
        statuses.add(str(fast.status))
    assert {"optimal", "saturated", "recovering"} <= statuses


@needs_numba
def test_the_one_shot_solution_keeps_its_standard_form_through_copies():
    # its qp is made when first read; once made it stays, and copies carry it
    import dataclasses
    import pickle

    from tusk.allocation.solution import AllocationSolution

    ps = sized_family(6, n=4, k=6, seed=5)
    for i in range(len(ps)):
        problem = ps.problem(i)
        sol = solve_allocation(problem, backend="box")
        unread = pickle.loads(pickle.dumps(sol))  # pickled before its qp was read
        qp = sol.qp
        assert sol.qp is qp and qp.B is problem.B and qp.y_des is problem.y_des
        assert _close(qp.H, problem.to_qp().H) and np.array_equal(qp.lo, problem.to_qp().lo)
        assert np.array_equal(sol.u, _compiled_box().solve(qp).u)  # the form that was solved
        assert np.array_equal(unread.qp.H, qp.H) and np.array_equal(unread.qp.hi, qp.hi)
        assert dataclasses.replace(sol, info="copied").qp is qp
        assert sol.wrench_residual.shape == (6,) and sol.kkt_residual <= 1e-9
    # a solution made by __init__ holds the qp it was given, None by default
    plain = AllocationSolution(u=sol.u, status=sol.status, backend="box", active=sol.active)
    assert plain.qp is None and AllocationSolution.qp is None


def _compiled_box():
    from tusk.allocation import make_backend

    return make_backend("box", 4, path="compiled")


@needs_numba
def test_the_compiled_one_shot_leaves_unusable_data_to_the_general_path():
    # H of 1e120: over MAX_QP_MAGNITUDE, fallback-input as before, raised as AllocationFailed
    from tusk.allocation.solution import AllocationFailed

    p = sized_family(1, n=4, k=6, seed=0).problem(0)
    huge = AllocationProblem(A=p.A, B=p.B * 1e60, y_des=p.y_des, l0=p.l0, l1=p.l1)
    with pytest.raises(AllocationFailed) as err:
        solve_allocation(huge, backend="box")
    assert str(err.value.solution.status) == "fallback-input"


def _numpy_batch(monkeypatch, **kw):
    with monkeypatch.context() as mp:
        mp.setattr(boxqp_kernel, "AVAILABLE", False)
        return allocate_batch(**kw)


def _assert_same_batch(a, b):
    assert np.array_equal(a.status, b.status)
    assert np.array_equal(a.active_lower, b.active_lower)
    assert np.array_equal(a.active_upper, b.active_upper)
    assert _close(a.u, b.u)
    assert _close(a.wrench, b.wrench) and _close(a.wrench_residual, b.wrench_residual)


@needs_numba
@pytest.mark.parametrize("weights", list(WEIGHTS))
@pytest.mark.parametrize("shared_B", [False, True])
@pytest.mark.parametrize("limits", ["scalar", "per-problem"])
@pytest.mark.parametrize("m", [6, 3])
def test_the_compiled_batch_agrees_with_the_numpy_path(monkeypatch, weights, shared_B, limits, m):
    n = 4
    N = 3000
    ps = sized_family(N, n=n, k=m, seed=5, degenerate=True)
    kw = ps.batch_kwargs()
    rng = np.random.default_rng(6)
    W = WEIGHTS[weights]
    kw["W"] = None if W is None else (W[:m] if W.ndim == 1 else W[:m, :m])
    kw["u_trim"] = rng.normal(0.0, 2.0, size=(N, n))
    if shared_B:
        kw["B"] = kw["B"][7]
    if limits == "per-problem":
        kw["lb"] = -rng.uniform(5, 30, size=(N, n))
        kw["ub"] = rng.uniform(5, 30, size=(N, n))
        kw["rate"] = rng.uniform(20, 300, size=(N, n))
        kw["rate"][::11, 2] = np.inf
    data = {name: np.array(kw[name], dtype=float) for name in ("A", "y_des", "u_prev", "dt")}
    for i in rng.choice(N, size=150, replace=False):  # non-finite data and bad steps
        name = str(rng.choice(list(data)))
        arr = data[name]
        idx = (i,) + tuple(rng.integers(0, s) for s in arr.shape[1:])
        arr[idx] = rng.choice([np.nan, np.inf, -np.inf, -1.0 if name == "dt" else np.nan])
    kw.update(data)
    fast = allocate_batch(**kw)
    _assert_same_batch(fast, _numpy_batch(monkeypatch, **kw))
    assert fast.failed.sum() >= 100
    assert {"optimal", "saturated", "recovering", "fallback-nan"} <= set(fast.status.tolist())


@needs_numba
def test_the_compiled_batch_without_dt_and_with_nan_in_B(monkeypatch):
    ps = sized_family(2000, n=4, k=6, seed=7)
    kw = {**ps.batch_kwargs(), "rate": np.inf, "dt": None}
    kw["B"] = kw["B"].copy()
    kw["B"][::13, 2, 3] = np.nan
    kw["B"][::17, 0, 0] = np.inf
    fast = allocate_batch(**kw)
    _assert_same_batch(fast, _numpy_batch(monkeypatch, **kw))
    assert fast.failed.sum() > 100

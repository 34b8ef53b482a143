"""The box solver at 4-16 surfaces: KKT exact, both paths equal, warm starts, failures, batches.

The exactness study over 100,000 problems per size is benchmarks/box_exactness.py; here a few
hundred per size, checked against the KKT conditions themselves (no solver needed) and, where
installed, against quadprog.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types

import numpy as np
import pytest

from tusk.allocation import boxqp_kernel, make_backend, solve_allocation
from tusk.allocation.batch import solve_box_batch
from tusk.allocation.boxqp import FIXED, FREE, LOWER, UPPER, compiled, solve_box_qp
from tusk.allocation.family import sized_family
from tusk.allocation.problem import rate_step
from tusk.errors import AllocationError

SIZES = [(3, 4), (6, 4), (3, 8), (6, 8), (6, 12), (3, 16), (6, 16)]
PATHS = ["python"] + (["compiled"] if compiled() else [])
needs_numba = pytest.mark.skipif(not compiled(), reason="numba not installed (tusk-control[fast])")


def _problems(m: int, n: int, count: int = 150, seed: int = 0):
    """Half plain, half degenerate (dead and duplicate surfaces, empty rate boxes)."""
    half = count // 2
    return (
        sized_family(half, n=n, k=m, seed=seed).qps()
        + sized_family(count - half, n=n, k=m, seed=seed + 1, degenerate=True).qps()
    )


def _assert_kkt(qp, u, state, tol=1e-9):
    """The optimality conditions of min 1/2 u'Hu - f'u on [lo, hi], from u and the state."""
    g = qp.H @ u - qp.f
    scale = 1e-12 + 1e-10 * np.abs(qp.f).max()
    assert np.all(u >= qp.lo) and np.all(u <= qp.hi)  # not one bound violated, by any amount
    for i, s in enumerate(state):
        if s == FREE:
            assert abs(g[i]) <= tol * (1.0 + np.abs(qp.H[i]) @ np.abs(u)) + scale
        elif s == LOWER:
            assert u[i] == qp.lo[i] and g[i] >= -scale
        elif s == UPPER:
            assert u[i] == qp.hi[i] and g[i] <= scale
        else:
            assert s == FIXED and qp.lo[i] == qp.hi[i] == u[i]


@pytest.mark.parametrize("m, n", SIZES)
@pytest.mark.parametrize("path", PATHS)
def test_kkt_holds_at_every_size_with_warm_starts_and_degenerate_problems(m, n, path):
    backend = make_backend("box", n, path=path)
    for qp in _problems(m, n):
        r = backend.solve(qp)
        _assert_kkt(qp, r.u, r.state)


@needs_numba
@pytest.mark.parametrize("m, n", SIZES)
def test_compiled_and_python_paths_give_the_same_answers(m, n):
    qps = _problems(m, n, seed=3)
    worst = 0.0
    for qp in qps:
        u_c, s_c, _ = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, path="compiled")
        u_p, s_p, _ = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, path="python")
        worst = max(worst, np.max(np.abs(u_c - u_p)) / max(1.0, np.max(np.abs(u_p))))
        assert np.array_equal(s_c, s_p)
    assert worst <= 1e-12


@pytest.mark.parametrize("m, n", [(6, 4), (3, 8), (6, 16)])
def test_agrees_with_quadprog(m, n):
    pytest.importorskip("quadprog")
    ref = make_backend("qpsolvers:quadprog", n)
    for path in PATHS:
        backend = make_backend("box", n, path=path)
        for qp in sized_family(120, n=n, k=m, seed=5).qps():  # quadprog refuses lo == hi
            u_ref = ref.solve(qp).u
            u = backend.solve(qp).u
            assert np.max(np.abs(u - u_ref)) <= 1e-9 * max(1.0, np.max(np.abs(u_ref)))


@pytest.mark.parametrize("path", PATHS)
def test_the_previous_working_set_ends_a_solve_in_one_step(path):
    """A problem solved again from its own state: one equality solve, the same answer."""
    checked = 0
    for qp in sized_family(90, n=12, k=6, seed=7).qps():
        u, state, count = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, path=path)
        u0 = np.linalg.solve(qp.H, qp.f)
        violated = np.where(u0 < qp.lo, LOWER, np.where(u0 > qp.hi, UPPER, FREE))
        if count == 1 or np.any((violated != FREE) & (violated != state)):
            continue  # inside, or a start the warm state does not cover
        u2, state2, count2 = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, state, path=path)
        assert count2 == 1 and np.array_equal(state2, state)
        assert np.max(np.abs(u2 - u)) <= 1e-12 * max(1.0, np.max(np.abs(u)))
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("path", PATHS)
def test_infinite_bounds_and_stale_warm_states(path):
    H = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 1.5]])
    f = np.array([10.0, -10.0, 0.5])
    lo = np.array([-np.inf, -1.0, -np.inf])
    hi = np.array([1.0, np.inf, np.inf])
    stale = np.array([LOWER, UPPER, UPPER], dtype=np.int8)  # bounds that are infinite now
    for warm in (None, stale):
        u, state, _ = solve_box_qp(H, f, lo, hi, warm, path=path)
        assert state.tolist() == [UPPER, LOWER, FREE]
        u_ref = np.linalg.solve(H[2:, 2:], f[2:] - H[2:, :2] @ [1.0, -1.0])
        assert u[:2].tolist() == [1.0, -1.0] and abs(u[2] - u_ref[0]) < 1e-14


@pytest.mark.parametrize("n", [4, 8])
@pytest.mark.parametrize("path", PATHS)
def test_a_warm_bound_that_is_infinite_now_is_dropped_even_where_the_warm_state_is_used(n, path):
    """The warm state holds every bound the unconstrained optimum violates (so it is used) and
    also a bound that is infinite now: that one must leave, not pin the variable at -inf."""
    H = 2.0 * np.eye(n) + 0.1 * np.ones((n, n))
    f = np.ones(n)
    f[-1] = 20.0  # only the last variable's upper bound is violated
    lo, hi = -np.ones(n), np.ones(n)
    lo[0], hi[0] = -np.inf, np.inf
    warm = np.zeros(n, np.int8)
    warm[0], warm[-1] = LOWER, UPPER
    u_cold, state_cold, _ = solve_box_qp(H, f, lo, hi, path=path)
    u, state, _ = solve_box_qp(H, f, lo, hi, warm, path=path)
    _assert_kkt(types.SimpleNamespace(H=H, f=f, lo=lo, hi=hi), u, state)
    assert state.tolist() == state_cold.tolist() and state[0] == FREE
    assert np.max(np.abs(u - u_cold)) <= 1e-12 * max(1.0, np.max(np.abs(u_cold)))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("path", PATHS)
def test_a_matrix_that_is_not_positive_definite_is_refused(path, n):
    # both paths refuse it, at every size: the Python path's unrolled solves (n <= 4) returned
    # an answer for a negative definite H, or divided by a zero pivot
    f, lo, hi = np.ones(n), -np.ones(n) * 0.1, np.ones(n) * 0.1
    for H in (np.diag([1.0] * (n - 1) + [-1.0]), np.diag([1.0] * (n - 1) + [0.0]), -np.eye(n)):
        with pytest.raises(AllocationError, match="H: not positive definite"):
            solve_box_qp(H, f, lo, hi, path=path)


def test_unknown_or_missing_path_is_an_allocation_error():
    with pytest.raises(AllocationError, match="path"):
        make_backend("box", 4, path="fortran")
    if not compiled():
        with pytest.raises(AllocationError, match="numba"):
            make_backend("box", 4, path="compiled")


@needs_numba
def test_compiled_batch_equals_the_numpy_lanes():
    for m, n in ((6, 4), (3, 8)):
        qps = _problems(m, n, count=400, seed=9)
        H, f, lo, hi = (np.stack([getattr(q, a) for q in qps]) for a in ("H", "f", "lo", "hi"))
        u_c, s_c = solve_box_batch(H, f, lo, hi)  # compiled
        u_n, s_n = solve_box_batch(H, f, lo, hi, max_iter=2 * n + 2)  # the numpy lanes
        assert np.max(np.abs(u_c - u_n)) <= 1e-12 * 45 and np.array_equal(s_c, s_n)


@needs_numba
def test_solve_many_flags_a_bad_problem_and_solves_the_rest():
    qps = sized_family(6, n=4, k=6, seed=11).qps()
    H, f, lo, hi = (np.stack([getattr(q, a) for q in qps]) for a in ("H", "f", "lo", "hi"))
    H[2] = -H[2]
    u, state = np.empty_like(f), np.zeros(f.shape, np.int8)
    boxqp_kernel.load()
    assert boxqp_kernel.solve_many(H, f, lo, hi, u, state) == 1
    assert state[2].tolist() == [3] * 4
    for i in (0, 1, 3, 4, 5):
        assert np.allclose(u[i], solve_box_qp(H[i], f[i], lo[i], hi[i], path="python")[0])
    # on threads (slices of the batch, a workspace each): the same answers, the same count
    u_t, state_t = np.empty_like(f), np.zeros(f.shape, np.int8)
    assert boxqp_kernel.solve_many(H, f, lo, hi, u_t, state_t, threads=4) == 1
    assert np.array_equal(u_t[state_t[:, 0] != 3], u[state[:, 0] != 3])
    assert np.array_equal(state_t, state)


@pytest.mark.parametrize("path", PATHS)
def test_one_shot_equals_the_stateful_solve(path):
    ps = sized_family(30, n=8, k=6, seed=12)
    backend = make_backend("box", 8, path=path)
    for i in range(len(ps)):
        problem = ps.problem(i)
        backend.reset()
        expected = backend.solve(problem.to_qp()).u
        sol = solve_allocation(problem, backend="box", path=path)
        backend.reset()
        assert np.array_equal(sol.u, backend.solve(sol.qp).u)  # the same solve of its form
        # the compiled one-shot builds its form by the compiled builder: rounding apart
        assert np.max(np.abs(sol.u - expected)) <= 1e-12 * max(1.0, np.abs(expected).max())


def test_without_numba_the_python_path_is_the_default():
    code = (
        "from tusk.allocation import make_backend; from tusk.allocation.boxqp import compiled;"
        "from tusk.allocation.family import sized_family;"
        "qp = sized_family(3, n=8, seed=1).qps()[2]; b = make_backend('box', 8);"
        "print(compiled(), b.path, b.solve(qp).iterations > 0)"
    )
    env = {**os.environ, "TUSK_NO_NUMBA": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["False", "python", "True"]


def test_an_unknown_path_is_a_config_error_naming_the_choices():
    from tusk.errors import ConfigError

    with pytest.raises(ConfigError, match="'compiled', 'python'"):
        solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), path="gpu")


@needs_numba
def test_the_python_path_runs_the_kernels_steps_as_plain_python_after_compilation():
    boxqp_kernel.load()
    assert all(type(fn) is types.FunctionType for fn in boxqp_kernel.PYTHON.values())
    assert type(boxqp_kernel.solve) is not types.FunctionType  # the module's are compiled
    qp = sized_family(3, n=8, seed=1).qps()[2]
    u_p, s_p, _ = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, path="python")
    u_c, s_c, _ = solve_box_qp(qp.H, qp.f, qp.lo, qp.hi, path="compiled")
    assert np.max(np.abs(u_p - u_c)) <= 1e-12 * max(1.0, np.abs(u_c).max())
    assert np.array_equal(s_p, s_c) and s_c.any()


def test_a_rate_step_is_unbounded_where_the_rate_is_and_zero_where_dt_is():
    rate = np.array([150.0, np.inf])
    assert rate_step(rate, 0.01).tolist() == [1.5, np.inf]
    assert rate_step(rate, 0.0).tolist() == [0.0, np.inf]  # not inf * 0 = nan
    assert rate_step(rate, np.array([0.0, 0.02])).tolist() == [0.0, np.inf]


@needs_numba
def test_a_first_batch_on_threads_loads_the_kernel_once():
    # a fresh process whose first call is a batch of several chunks on threads: each chunk
    # would load (compile) the kernel; it must be loaded once, whichever thread asks first
    code = (
        "import os; os.cpu_count = lambda: 4\n"
        "import threading\n"
        "from tusk.allocation import boxqp_kernel\n"
        "from tusk.allocation.batch import _on_threads\n"
        "barrier = threading.Barrier(4)\n"
        "def run(sl):\n"
        "    barrier.wait()\n"
        "    boxqp_kernel.load()\n"
        "_on_threads(run, 4 * 4096)\n"
        "print(boxqp_kernel.solve.__class__.__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["CPUDispatcher"]

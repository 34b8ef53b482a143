"""One solve: run a backend, check and classify its answer, or fall back safely."""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import AllocationError
from . import boxqp_kernel
from .backends import Backend, make_backend
from .problem import (
    AllocationProblem,
    AllocationQP,
    frozen_from_dict,
    frozen_instance,
    standard_qp,
    weight_rows,
)
from .solution import ACTIVE_RTOL, AllocationFailed, AllocationSolution, BackendResult, Status

DEFAULT_BACKEND = "box"
_COMPILED_PATH = {"path": "compiled"}  # the one option the compiled box one-shot takes
# Largest magnitude of the QP data (H, f) handed to a solver. A physical allocation problem has
# H of order |B|^2 |W|^2 (about 1e-4 to 1e4); data past this is an overflowing model output
# (B of 1e155 squares to inf), on which proxqp ran 16-50 s and CasADi printed the matrices.
MAX_QP_MAGNITUDE = 1e100


def safe_command(qp: AllocationQP) -> np.ndarray:
    """The previous command clamped into the current box (zeros if it is unknown)."""
    u_prev = np.zeros(qp.n) if qp.u_prev is None else qp.u_prev
    return np.minimum(np.maximum(u_prev, qp.lo), qp.hi)


def _solution(
    u, status, backend, active, rows=None, iterations=0, solve_time_s=0.0, info="", qp=None
) -> AllocationSolution:
    return frozen_instance(
        AllocationSolution,
        u=u,
        status=status,
        backend=backend,
        active=active,
        active_rows=rows,
        iterations=iterations,
        solve_time_s=solve_time_s,
        info=info,
        qp=qp,
    )


def fallback(
    qp: AllocationQP, status: Status, info: str, backend: str, solve_time_s: float = 0.0
) -> AllocationSolution:
    """A ``fallback-*`` solution holding :func:`safe_command`."""
    u = safe_command(qp)
    return _solution(
        u,
        status,
        backend,
        active_state(u <= qp.lo, u >= qp.hi),
        solve_time_s=solve_time_s,
        info=info,
        qp=qp,
    )


def active_state(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The int8 state array (0 free, -1 lower, 1 upper, 2 both) from two masks."""
    state = upper.astype(np.int8)
    state -= lower
    state[lower & upper] = 2
    return state


def _masks_from_u(qp: AllocationQP, u: np.ndarray):
    lower = u - qp.lo <= ACTIVE_RTOL * (1.0 + np.abs(qp.lo))
    upper = qp.hi - u <= ACTIVE_RTOL * (1.0 + np.abs(qp.hi))
    rows = None
    if qp.m:
        rows = qp.h - qp.G @ u <= ACTIVE_RTOL * (1.0 + np.abs(qp.h))
    return lower, upper, rows


def classify(
    qp: AllocationQP, result: BackendResult, backend: str, solve_time_s: float
) -> AllocationSolution:
    """The solution for a backend's answer: projected into the box, statused, or a fallback."""
    u = result.u
    if not result.ok or u.shape != (qp.n,) or not math.isfinite(u.sum()):
        why = result.info or "no solution"
        return fallback(qp, Status.FALLBACK_SOLVER, f"{backend}: {why}", backend, solve_time_s)
    rows = None
    if result.status is not None:  # closed-form backends: not constrained optima
        lower, upper, rows = _masks_from_u(qp, u)
        return _solution(
            u,
            result.status,
            backend,
            active_state(lower, upper),
            rows,
            result.iterations,
            solve_time_s,
            result.info,
            qp,
        )
    if result.state is not None:  # exact active set known: u is in the box already
        active = np.array(result.state, dtype=np.int8)
        any_active = any(result.state)
    else:
        u = np.minimum(np.maximum(u, qp.lo), qp.hi)  # iterative solvers end slightly outside
        lower, upper, rows = _masks_from_u(qp, u)
        active = active_state(lower, upper)
        any_active = bool(active.any() or (rows is not None and rows.any()))
    if result.inaccurate:
        status = Status.INACCURATE
    elif qp.recovering is not None:
        status = Status.RECOVERING
    else:
        status = Status.SATURATED if any_active else Status.OPTIMAL
    return _solution(
        u, status, backend, active, rows, result.iterations, solve_time_s, result.info, qp
    )


def unusable_data(qp: AllocationQP) -> tuple[Status, str] | None:
    """Why ``qp`` must not reach a solver (non-finite or overflowing H, f, h or bounds), or
    None. Checked in microseconds, before a solver can stall or print on such data."""
    # abs, max and isnan raise no floating-point warnings on inf or NaN: no errstate (1 us)
    # np.maximum, not Python's max: max(1.0, nan) is 1.0, and a NaN in f would pass
    peak = float(np.maximum(np.abs(qp.H).max(), np.abs(qp.f).max()))
    bounds_nan = bool(np.isnan(qp.lo).any() or np.isnan(qp.hi).any())
    h_nan = qp.h is not None and bool(np.isnan(qp.h).any())
    if not math.isfinite(peak) or bounds_nan or h_nan:
        return Status.FALLBACK_NAN, "non-finite QP data (an overflowing A, B or y_des)"
    if peak > MAX_QP_MAGNITUDE:
        return Status.FALLBACK_INPUT, f"QP data of magnitude {peak:.3g}, over {MAX_QP_MAGNITUDE:g}"
    return None


def run_backend(
    backend: Backend, qp: AllocationQP, *, budget_s: float | None = None, checked: bool = False
) -> AllocationSolution:
    """Solve ``qp`` with ``backend``; never raises for a solver failure (status says it).

    Data no solver should see (:func:`unusable_data`) gives a fallback without a solve. With
    ``budget_s``, an answer that took longer is replaced by the fallback (``fallback-solver``,
    "over budget"): a solver call cannot be cut short from Python, so the budget decides what
    a late answer is worth, and the data check and the solvers' own limits bound how late.
    ``checked``: the caller has already made that check (the allocator's tick, in one cheaper
    test of its own).
    """
    bad = None if checked else unusable_data(qp)
    if bad is not None:
        return fallback(qp, bad[0], f"{backend.name}: {bad[1]}", backend.name)
    start = time.perf_counter()
    try:
        result = backend.solve(qp)
    except Exception as exc:  # noqa: BLE001 - any solver error becomes a status, by contract
        elapsed = time.perf_counter() - start
        return fallback(
            qp, Status.FALLBACK_SOLVER, f"{type(exc).__name__}: {exc}", backend.name, elapsed
        )
    elapsed = time.perf_counter() - start
    if budget_s is not None and elapsed > budget_s:
        info = f"{backend.name}: over budget ({elapsed * 1e3:.3g} ms > {budget_s * 1e3:.3g} ms)"
        return fallback(qp, Status.FALLBACK_SOLVER, info, backend.name, elapsed)
    return classify(qp, result, backend.name, elapsed)


_BACKENDS: dict[tuple, Backend] = {}


def _backend_for(name: str, n: int, m: int, options: dict) -> Backend:
    """A cached backend per (name, shape, options): CasADi and cvxpy build once per shape."""
    key = (name, n, m, repr(sorted(options.items())) if options else "")
    if key not in _BACKENDS:
        _BACKENDS[key] = make_backend(name, n, m, **options)
    return _BACKENDS[key]


def solve_allocation(
    problem: AllocationProblem, backend: str = DEFAULT_BACKEND, **options
) -> AllocationSolution:
    """Solve one :class:`AllocationProblem` with ``backend`` (default ``box``, exact).

    Parameters
    ----------
    problem : the problem.
    backend : a name from :func:`~tusk.allocation.available_backends`.
    **options : backend options (e.g. ``eps_abs=1e-8`` for ``osqp``, ``solver="OSQP"`` for
        ``cvxpy``), passed to the backend.

    Each call starts cold (no warm start from an earlier call), so the answer depends only on
    the problem; structures that are costly to build (CasADi functions, compiled cvxpy problems)
    are reused across calls of the same shape. Not thread-safe.

    Raises
    ------
    AllocationFailed
        when the solver fails; ``.problem`` and ``.solution`` (the safe fallback) are attached.
    BackendNotFound
        for an unknown backend or a missing solver library.
    AllocationError
        for a problem the backend cannot take (``G`` on ``box`` or ``closed-form-clip``) or
        options it rejects.
    """
    if not isinstance(problem, AllocationProblem):
        raise AllocationError(
            f"problem: expected an AllocationProblem, got {type(problem).__name__}"
        )
    # the compiled one-shot: numba installed, no option beyond path="compiled", no G
    compiled = not options or options == _COMPILED_PATH
    if backend == "box" and compiled and boxqp_kernel.AVAILABLE and problem.G is None:
        solution = _solve_box_compiled(problem)
        if solution is not None:
            return solution
    qp = problem.to_qp()
    solver = _backend_for(backend, problem.n, qp.m, options)
    solver.reset()
    solution = run_backend(solver, qp)
    if solution.failed:
        raise AllocationFailed(problem, solution)
    return solution


# per B shape (k, n): the shape of out and boxqp_kernel.one_shot_workspace(n, k)
_ONE_SHOT_WORK: dict[tuple[int, int], tuple] = {}
_clock = time.perf_counter
_INT8 = np.dtype(np.int8)  # np.empty takes a dtype object faster than the type
_ONE_SHOT_STATUS = (Status.OPTIMAL, Status.SATURATED, Status.RECOVERING)  # solve_problem's code


def _solve_box_compiled(problem: AllocationProblem) -> AllocationSolution | None:
    """The ``box`` one-shot in one compiled call (:func:`boxqp_kernel.solve_problem`: the
    standard form by the compiled builder, the size of the data, the cold solve); the answer
    classified as :func:`classify` does for ``box``. None where the data is not usable or the
    solve failed: the caller then takes the general path, which says why.

    Two new arrays: ``out`` (H, f, lo, hi and u, rows of one array) and the state; the
    solution's ``qp`` is made from ``out`` when first read (:func:`_one_shot_qp`)."""
    data = problem.__dict__  # the fields, read from it: 30 ns less each than attributes
    B = data["B"]
    shape = B.shape
    work = _ONE_SHOT_WORK.get(shape)
    if work is None:
        boxqp_kernel.load()
        k, n = shape
        work = _ONE_SHOT_WORK[shape] = ((n + 4, n), boxqp_kernel.one_shot_workspace(n, k))
    weights = data.get("_weight_rows")  # made at construction (not by unpickling)
    if weights is None:
        weights = weight_rows(problem.W, shape[0])
    dt = data["dt"]
    out = np.empty(work[0])
    n = shape[1]
    state = np.empty(n, _INT8)
    start = _clock()
    count, code = boxqp_kernel.solve_problem(
        B,
        data["A"],
        data["y_des"],
        data["u_prev"],
        data["u_trim"],
        weights,
        data["l0"],
        data["l1"],
        data["lb"],
        data["ub"],
        data["rate"],
        0.0 if dt is None else dt,  # no dt: every rate is inf (validated)
        MAX_QP_MAGNITUDE,
        out,
        state,
        work[1],
    )
    elapsed = _clock() - start
    if count <= 0:
        return None
    status = _ONE_SHOT_STATUS[code]
    # the pins (the workspace's last n entries) copied before the next one-shot's
    recovering = work[1][-n:].astype(bool) if code == 2 else None
    return frozen_from_dict(
        AllocationSolution,
        {
            "u": out[n + 3],
            "status": status,
            "backend": "box",
            "active": state,
            "active_rows": None,
            "iterations": count,
            "solve_time_s": elapsed,
            "info": "",
            "_make_qp": (_one_shot_qp, (problem, out, recovering)),
        },
    )


def _one_shot_qp(problem: AllocationProblem, out: np.ndarray, recovering) -> AllocationQP:
    """The standard form :func:`_solve_box_compiled` solved, from the rows of its ``out``."""
    n = out.shape[1]
    box = (out[n + 1], out[n + 2], recovering)
    return standard_qp(
        out[:n], out[n], box, None, None, problem.A, problem.B, problem.y_des, problem.u_prev
    )

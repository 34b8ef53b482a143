"""``cvxpy``: a DPP-parametrized problem, compiled once per shape and solver (cvxpy 1.4+).

The objective is written with the Cholesky factor of ``H`` as a parameter,
``1/2 ||L' u||^2 - f'u``, which is DPP (a parameter times the variable inside ``sum_squares``),
so cvxpy canonicalizes once and later solves only set parameter values. Compiled problems are
shared by every backend of the same ``(n, m, solver)`` in the process (not thread-safe).
Infinite bounds are passed as +-1e9 deg, since parameter values must be finite.
"""

from __future__ import annotations

import warnings

import numpy as np

from ...errors import BackendNotFound, require
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend

DEFAULT_SOLVER = "CLARABEL"  # interior point
# Clarabel's default tolerances leave errors of about 1e-4 deg here; these reach 1e-8.
DEFAULT_OPTIONS: dict[str, dict] = {
    "CLARABEL": {
        "tol_gap_abs": 1e-12,
        "tol_gap_rel": 1e-12,
        "tol_feas": 1e-12,
        "tol_ktratio": 1e-10,
    },
    "OSQP": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000},
}
_BIG_DEG = 1e9
_COMPILED: dict[tuple[int, int, str], tuple] = {}


def _compiled(n: int, m: int, solver: str):
    key = (n, m, solver)
    if key not in _COMPILED:
        cp = require("cvxpy", "cvxpy", "the 'cvxpy' allocation backend")
        u = cp.Variable(n)
        params = {
            "Lt": cp.Parameter((n, n)),
            "f": cp.Parameter(n),
            "lo": cp.Parameter(n),
            "hi": cp.Parameter(n),
        }
        constraints = [u >= params["lo"], u <= params["hi"]]
        if m:
            params["G"] = cp.Parameter((m, n))
            params["h"] = cp.Parameter(m)
            constraints.append(params["G"] @ u <= params["h"])
        objective = cp.Minimize(0.5 * cp.sum_squares(params["Lt"] @ u) - params["f"] @ u)
        problem = cp.Problem(objective, constraints)
        if not problem.is_dpp():  # a bug here, not a user error
            raise RuntimeError("the cvxpy allocation problem is not DPP")
        _COMPILED[key] = (problem, u, params)
    return _COMPILED[key]


class CvxpyBackend(Backend):
    """cvxpy with ``solver`` (default :data:`DEFAULT_SOLVER`); other options go to ``solve``."""

    name = "cvxpy"
    exact = False

    def __init__(self, n: int, m: int = 0, *, solver: str = DEFAULT_SOLVER, **options) -> None:
        super().__init__(n, m)
        cp = require("cvxpy", "cvxpy", "the 'cvxpy' allocation backend")
        if solver not in cp.installed_solvers():
            raise BackendNotFound(
                f"cvxpy solver '{solver}' is not installed (found: {cp.installed_solvers()})"
            )
        self.solver = solver
        self.options = {**DEFAULT_OPTIONS.get(solver, {}), **options}
        self._problem, self._u, self._params = _compiled(n, m, solver)
        self._warm = False

    def solve(self, qp: AllocationQP) -> BackendResult:
        p = self._params
        scale = 1.0 / float(np.max(np.diag(qp.H)))  # unit curvature: tolerances mean the same
        p["Lt"].value = np.linalg.cholesky(qp.H * scale).T
        p["f"].value = qp.f * scale
        p["lo"].value = np.clip(qp.lo, -_BIG_DEG, _BIG_DEG)
        p["hi"].value = np.clip(qp.hi, -_BIG_DEG, _BIG_DEG)
        if self.m:
            p["G"].value = qp.G
            p["h"].value = np.minimum(qp.h, _BIG_DEG * (1.0 + np.abs(qp.G).sum(axis=1)))
        with warnings.catch_warnings():  # "may be inaccurate": the status says it
            warnings.simplefilter("ignore", UserWarning)
            self._problem.solve(solver=self.solver, warm_start=self._warm, **self.options)
        self._warm = True
        status = self._problem.status
        x = self._u.value
        ok = status in ("optimal", "optimal_inaccurate") and x is not None
        stats = self._problem.solver_stats
        iterations = int(stats.num_iters) if stats and stats.num_iters is not None else 0
        return BackendResult(
            np.array(x if x is not None else np.full(self.n, np.nan)),
            ok=ok,
            iterations=iterations,
            inaccurate=status == "optimal_inaccurate",
            info=str(status),
        )

    def reset(self) -> None:
        self._warm = False

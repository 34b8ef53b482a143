"""``qpsolvers:NAME``: any solver qpsolvers finds installed (daqp, quadprog, proxqp, ...).

Each solve builds a ``qpsolvers.Problem`` (dense) and calls ``qpsolvers.solve_problem``, with the
previous solution as ``initvals`` for the solvers that use it. The objective is scaled to unit
curvature first and per-solver defaults tighten tolerances, so answers agree with the exact
``box`` solver to 1e-6. proxqp is never warm-started: proxsuite 0.8.0 crashes when warm-started
with box constraints (docs/references.md, "Control allocation").
"""

from __future__ import annotations

import warnings

import numpy as np

from ...errors import BackendNotFound, require
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend, quiet_stdout

# Active-set solvers whose answers are exact to rounding.
EXACT_SOLVERS = frozenset({"daqp", "quadprog", "qpoases"})
# Solvers given the objective scaled to unit curvature (max diag H = 1), so that their absolute
# tolerances mean the same on every problem: HiGHS cycles on tiny H otherwise.
SCALED = frozenset({"highs"})
# Solvers that use initvals (others ignore them, some with a warning); proxqp is left out on
# purpose, see the module doc.
WARM_START = frozenset({"osqp", "scs"})
DEFAULT_OPTIONS: dict[str, dict] = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 20000},
    "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0},
    # HiGHS regularizes QPs by 1e-7 by default, which moves the answer by about 1e-4 deg; its QP
    # solver can also cycle (seen on a problem of condition number 8), hence the limits.
    "highs": {
        "output_flag": False,
        "qp_regularization_value": 0.0,
        "qp_iteration_limit": 10000,
        "time_limit": 1.0,
    },
    "scs": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iters": 100000},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
}
_BIG_DEG = 1e9  # stands in for infinite bounds, which some solvers reject


def installed_solvers() -> list[str]:
    """qpsolvers' installed solvers (imports qpsolvers, about 0.6 s the first time)."""
    qpsolvers = require("qpsolvers", "qpsolvers", "the 'qpsolvers:*' allocation backends")
    return sorted(qpsolvers.available_solvers)


class QpsolversBackend(Backend):
    """One qpsolvers solver; ``options`` override :data:`DEFAULT_OPTIONS` for it."""

    exact = False

    def __init__(
        self, n: int, m: int = 0, *, solver: str, scale_objective: bool | None = None, **options
    ) -> None:
        super().__init__(n, m)
        self._qpsolvers = require("qpsolvers", "qpsolvers", "the 'qpsolvers:*' backends")
        if solver not in self._qpsolvers.available_solvers:
            raise BackendNotFound(
                f"'qpsolvers:{solver}' not installed (found: "
                f"{['qpsolvers:' + s for s in installed_solvers()]}); try "
                f"`pip install qpsolvers[{solver}]`"
            )
        self.name = f"qpsolvers:{solver}"
        self.solver = solver
        self.exact = solver in EXACT_SOLVERS
        self.options = {**DEFAULT_OPTIONS.get(solver, {}), **options}
        self.scale_objective = (
            solver in SCALED if scale_objective is None else bool(scale_objective)
        )
        self._sparse = solver not in self._qpsolvers.dense_solvers
        # OSQP prints on every solve whose active set is empty unless some row is an equality
        # (osqp/osqp issue #785): give it one zero row, 0 u = 0.
        self._eq = (np.zeros((1, n)), np.zeros(1)) if solver == "osqp" else (None, None)
        self._first = True
        self._x: np.ndarray | None = None

    def solve(self, qp: AllocationQP) -> BackendResult:
        scale = 1.0 / float(np.max(np.diag(qp.H))) if self.scale_objective else 1.0
        P, q, G = qp.H * scale, qp.f * -scale, qp.G
        if self._sparse:
            import scipy.sparse as sp

            P = sp.csc_matrix(P)
            G = None if G is None else sp.csc_matrix(G)
            A = None if self._eq[0] is None else sp.csc_matrix(self._eq[0])
        else:
            A = self._eq[0]
        problem = self._qpsolvers.Problem(
            P,
            q,
            G,
            None if qp.G is None else np.minimum(qp.h, 1e20),
            A,
            self._eq[1],
            lb=np.clip(qp.lo, -_BIG_DEG, _BIG_DEG),
            ub=np.clip(qp.hi, -_BIG_DEG, _BIG_DEG),
        )
        warm = self._x if self.solver in WARM_START else None
        with warnings.catch_warnings():
            # qpsolvers calls osqp's solve() without raise_error, which osqp 1.x warns about
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            if self._first:  # HiGHS prints a banner once, whatever its options say
                self._first = False
                with quiet_stdout():
                    sol = self._qpsolvers.solve_problem(
                        problem, solver=self.solver, initvals=warm, **self.options
                    )
            else:
                sol = self._qpsolvers.solve_problem(
                    problem, solver=self.solver, initvals=warm, **self.options
                )
        x = sol.x
        ok = bool(sol.found) and x is not None
        if ok:
            self._x = np.array(x)
        u = np.array(x) if x is not None else np.full(self.n, np.nan)
        return BackendResult(u, ok=ok, info="found" if ok else "not found")

    def reset(self) -> None:
        self._x = None

"""``box``: tusk's exact solver for the box-constrained problem, the default and the reference.

A dual active-set method (:mod:`tusk.allocation.boxqp`), warm-started from the previous active
set, compiled where numba is installed (``tusk-control[fast]``) and in Python floats otherwise;
both give the same answers to rounding. Deterministic and exact to rounding. It does not take
``G u <= h``: construction with ``m > 0`` raises :class:`~tusk.errors.AllocationError` pointing to
the QP backends.
"""

from __future__ import annotations

import numpy as np

from ...errors import AllocationError
from .. import boxqp_kernel
from ..boxqp import ITERATION_CAP_REACHED, NOT_POSITIVE_DEFINITE, compiled, solve_box_qp
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend, reject_options

PATHS = ("compiled", "python")


class BoxBackend(Backend):
    """Exact box-constrained solver.

    Options: ``path`` (``"compiled"`` or ``"python"``; default compiled where numba is
    installed), ``max_iter`` (equality solves before giving up; default ``10 n + 10``).
    """

    name = "box"
    exact = True
    supports_G = False

    def __init__(
        self,
        n: int,
        m: int = 0,
        *,
        max_iter: int | None = None,
        path: str | None = None,
        **options,
    ) -> None:
        reject_options(self.name, options)
        super().__init__(n, m)
        if path is None:
            path = "compiled" if compiled() else "python"
        if path not in PATHS:
            raise AllocationError(f"backend 'box': path {path!r}, expected one of {PATHS}")
        if path == "compiled" and not compiled():
            raise AllocationError(
                "backend 'box': path 'compiled' needs numba: pip install 'tusk-control[fast]'"
            )
        self.path = path
        self.max_iter = max_iter
        # the kernel's own entry point when nothing is to be checked or converted (the hot path)
        self._direct = path == "compiled" and max_iter is None
        self._state = np.zeros(n, np.int8)
        if self._direct:  # compile or load the kernel now, not on the loop's first tick
            boxqp_kernel.load()
            self._kernel = boxqp_kernel.solve
            self._work, self._iwork = boxqp_kernel.workspace(n)
            one = np.ones(n)
            state = self._state.copy()
            self._kernel(np.eye(n), one, -one, one, state, one.copy(), self._work, self._iwork, -1)

    def solve(self, qp: AllocationQP) -> BackendResult:
        if self._direct:
            state = self._state.copy()
            u = np.empty(self.n)
            count = self._kernel(qp.H, qp.f, qp.lo, qp.hi, state, u, self._work, self._iwork, -1)
            if count < 0:
                raise AllocationError(
                    NOT_POSITIVE_DEFINITE if count == -1 else ITERATION_CAP_REACHED
                )
        else:
            u, state, count = solve_box_qp(
                qp.H, qp.f, qp.lo, qp.hi, self._state, max_iter=self.max_iter, path=self.path
            )
        self._state = state
        return BackendResult(u, iterations=count, state=state)

    def reset(self) -> None:
        self._state = np.zeros(self.n, np.int8)

"""``box``: tusk's exact solver for the box-constrained problem, the default and the reference.

A primal-dual active-set method in plain floats with an enumeration fallback
(:mod:`tusk.allocation.boxqp`), warm-started from the previous active set. Deterministic and exact
to rounding. It does not take ``G u <= h``: construction with ``m > 0`` raises
:class:`~tusk.errors.AllocationError` pointing to the QP backends.
"""

from __future__ import annotations

import numpy as np

from ..boxqp import solve_box_qp
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend, reject_options


class BoxBackend(Backend):
    """Exact box-constrained solver; ``max_iter`` active-set steps before enumeration."""

    name = "box"
    exact = True
    supports_G = False

    def __init__(self, n: int, m: int = 0, *, max_iter: int | None = None, **options) -> None:
        reject_options(self.name, options)
        super().__init__(n, m)
        self.max_iter = max_iter
        self._state: list[int] | None = None

    def solve(self, qp: AllocationQP) -> BackendResult:
        u, state, iterations = solve_box_qp(
            qp.H.tolist(),
            qp.f.tolist(),
            qp.lo.tolist(),
            qp.hi.tolist(),
            self._state,
            max_iter=self.max_iter,
        )
        self._state = state
        return BackendResult(np.array(u), iterations=iterations, state=state)

    def reset(self) -> None:
        self._state = None

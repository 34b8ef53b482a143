"""The paper's allocation: the unconstrained regularized least-squares optimum.

``closed-form`` returns ``u = H^{-1} f`` and ignores every constraint (its status is
``unconstrained`` when that violates a bound). ``closed-form-clip`` clips it into the box, the
naive baseline: ``clipped`` when clipping changed it, and then generally not the constrained
optimum.
"""

from __future__ import annotations

import numpy as np

from ..boxqp import unconstrained_optimum
from ..problem import AllocationQP
from ..solution import ACTIVE_RTOL, BackendResult, Status
from .base import Backend, reject_options


class ClosedFormBackend(Backend):
    """``u = H^{-1} f``, the unconstrained optimum (exact); constraints are ignored."""

    name = "closed-form"
    exact = True

    def __init__(self, n: int, m: int = 0, **options) -> None:
        reject_options(self.name, options)
        super().__init__(n, m)

    def solve(self, qp: AllocationQP) -> BackendResult:
        u = unconstrained_optimum(qp.H, qp.f)
        tol = ACTIVE_RTOL * (1.0 + np.abs(u))
        inside = bool(np.all(u >= qp.lo - tol) and np.all(u <= qp.hi + tol))
        if inside and qp.m:
            inside = bool(np.all(qp.G @ u <= qp.h + ACTIVE_RTOL * (1.0 + np.abs(qp.h))))
        return BackendResult(
            u, iterations=1, status=Status.OPTIMAL if inside else Status.UNCONSTRAINED
        )


class ClosedFormClipBackend(ClosedFormBackend):
    """The closed form clipped into the box (the naive baseline); no ``G u <= h``."""

    name = "closed-form-clip"
    exact = False
    supports_G = False

    def solve(self, qp: AllocationQP) -> BackendResult:
        u = unconstrained_optimum(qp.H, qp.f)
        clipped = np.minimum(np.maximum(u, qp.lo), qp.hi)
        changed = bool(np.any(clipped != u))
        return BackendResult(
            clipped, iterations=1, status=Status.CLIPPED if changed else Status.OPTIMAL
        )

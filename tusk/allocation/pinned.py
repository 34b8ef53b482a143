"""Eliminate pinned variables (``lo == hi``) from a QP before a generic solver sees it.

The empty-rate-box policy, a zero rate step or equal position limits pin an actuator: its box is
a single point. Active-set solvers that turn bounds into inequality rows (quadprog) then meet the
pair ``u <= a, -u <= -a`` and report the constraints inconsistent (7 of 60 such problems failed).
Substituting the pinned values leaves a smaller problem in the free variables,

.. math::

    \\min_{u_f} \\tfrac12 u_f^T H_{ff} u_f - (f_f - H_{fp} u_p)^T u_f, \\quad
    lo_f \\le u_f \\le hi_f, \\quad G_f u_f \\le h - G_p u_p,

whose solution, with ``u_p`` put back, is the solution of the original.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import AllocationQP, frozen_instance


@dataclass(frozen=True)
class Reduced:
    """A QP with its pinned variables substituted: ``qp`` in the free ones, ``free`` (n,) the
    mask of the free variables, ``u_pinned`` (n,) the pinned values (NaN where free)."""

    qp: AllocationQP | None  # None when every variable is pinned
    free: np.ndarray
    u_pinned: np.ndarray

    def expand(self, u_free: np.ndarray) -> np.ndarray:
        """The full (n,) solution from one of the reduced problem."""
        u = self.u_pinned.copy()
        u[self.free] = u_free
        return u


def pinned_mask(qp: AllocationQP) -> np.ndarray:
    """True where the box of a variable is one point."""
    return qp.lo == qp.hi


def reduce_pinned(qp: AllocationQP) -> Reduced | None:
    """The QP with its pinned variables substituted, or None when none is pinned."""
    pinned = pinned_mask(qp)
    if not pinned.any():
        return None
    free = ~pinned
    u_p = np.where(pinned, qp.lo, np.nan)
    if not free.any():
        return Reduced(None, free, u_p)
    up = qp.lo[pinned]
    f = qp.f[free] - qp.H[np.ix_(free, pinned)] @ up
    G = h = None
    if qp.G is not None:
        G = np.ascontiguousarray(qp.G[:, free])
        h = qp.h - qp.G[:, pinned] @ up
    reduced = frozen_instance(
        AllocationQP,
        H=np.ascontiguousarray(qp.H[np.ix_(free, free)]),
        f=f,
        lo=qp.lo[free],
        hi=qp.hi[free],
        G=G,
        h=h,
        A=None,
        B=None,
        y_des=None,
        u_prev=None if qp.u_prev is None else qp.u_prev[free],
        recovering=None,
    )
    return Reduced(reduced, free, u_p)

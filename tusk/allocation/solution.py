"""What an allocation returns: a status, the command and the evidence that it is right.

Saturated or failed?
--------------------
``status`` says it. ``optimal`` and ``saturated`` are both exact optima of the constrained
problem: ``saturated`` means at least one bound (position, rate or a row of ``G u <= h``) is
active, so the target wrench could not be met without leaving the limits (``wrench_residual``
says by how much). ``recovering`` is an optimum too, with some actuator pinned by the empty
rate-box policy. Failures all start with ``fallback-``: the command is then the previous one
clamped into the current box, a safe hold, not an allocation. ``solution.saturated`` and
``solution.failed`` are the two booleans a tracking report needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property

import numpy as np

from ..errors import AllocationError
from .problem import AllocationQP


class Status(str, Enum):
    """Outcome of one allocation (compares equal to its string value)."""

    OPTIMAL = "optimal"
    """The constrained optimum, with no constraint active."""
    SATURATED = "saturated"
    """The constrained optimum, with at least one bound or ``G`` row active."""
    RECOVERING = "recovering"
    """The optimum with actuators pinned by the empty rate-box policy (u_prev out of limits)."""
    INACCURATE = "inaccurate"
    """An iterative solver stopped at reduced accuracy; its u, projected into the box, is used."""
    UNCONSTRAINED = "unconstrained"
    """``closed-form`` only: the unconstrained optimum, which violates a bound."""
    CLIPPED = "clipped"
    """``closed-form-clip`` only: the unconstrained optimum clipped into the box (not optimal)."""
    FALLBACK_NAN = "fallback-nan"
    """Non-finite input (o, A, B, y_des or dt); the safe command was returned."""
    FALLBACK_INPUT = "fallback-input"
    """Unusable input (the model raised or gave wrong shapes, negative dt); safe command."""
    FALLBACK_SOLVER = "fallback-solver"
    """The solver raised, reported failure or returned non-finite values; safe command."""

    def __str__(self) -> str:
        return self.value

    @property
    def solved(self) -> bool:
        """True when ``u`` came from the solver (optimal, saturated, recovering, inaccurate)."""
        return self in _SOLVED

    @property
    def failed(self) -> bool:
        """True for the ``fallback-*`` statuses."""
        return self.value.startswith("fallback-")


_SOLVED = frozenset({Status.OPTIMAL, Status.SATURATED, Status.RECOVERING, Status.INACCURATE})


@dataclass(eq=False, slots=True)
class BackendResult:
    """What a backend hands back: ``u`` and its own verdict, before any checks.

    ``ok`` is False when the solver reported failure; ``inaccurate`` when it reported reduced
    accuracy; ``state`` is the exact active set (per variable -1 lower, 1 upper, 0 free,
    2 fixed) when the backend knows it; ``status`` is set only by the closed-form backends, whose
    answers are not constrained optima; ``info`` is the solver's own status text.
    """

    u: np.ndarray
    ok: bool = True
    iterations: int = 0
    inaccurate: bool = False
    state: list[int] | None = None
    status: Status | None = None
    info: str = ""


# Relative tolerance for calling a bound active in solutions from iterative solvers [-].
ACTIVE_RTOL = 1e-7


@dataclass(frozen=True, eq=False)
class AllocationSolution:
    """One allocation: the command, its status and diagnostics.

    Attributes
    ----------
    u : command in [deg], (n,).
    status : a :class:`Status`.
    backend : name of the backend that produced ``u``.
    active : (n,) int8 bound state per actuator: 0 free, -1 at the lower bound, 1 at the upper,
        2 pinned (lower == upper); ``active_lower`` / ``active_upper`` give it as masks.
    active_rows : (m,) mask of active rows of ``G u <= h``, or None without ``G``.
    iterations : the solver's iteration count (reduced solves for ``box``).
    solve_time_s : wall time of the backend call in [s].
    info : solver status text or the reason for a fallback.
    qp : the standard-form problem that was solved.

    ``wrench``, ``wrench_residual``, ``primal_residual`` and ``kkt_residual`` are computed on
    first access, so the control loop pays only for what it reads.
    """

    u: np.ndarray
    status: Status
    backend: str
    active: np.ndarray
    active_rows: np.ndarray | None = None
    iterations: int = 0
    solve_time_s: float = 0.0
    info: str = ""
    qp: AllocationQP | None = field(default=None, repr=False)

    @property
    def active_lower(self) -> np.ndarray:
        """(n,) True where the lower bound is active (pinned actuators included)."""
        return (self.active == -1) | (self.active == 2)

    @property
    def active_upper(self) -> np.ndarray:
        """(n,) True where the upper bound is active (pinned actuators included)."""
        return self.active >= 1

    @property
    def saturated(self) -> bool:
        """True when a solved allocation has a bound or ``G`` row active (a saturated target)."""
        if not self.status.solved:
            return False
        rows = self.active_rows is not None and bool(self.active_rows.any())
        return rows or bool(self.active.any())

    @property
    def failed(self) -> bool:
        """True when ``u`` is a safe fallback, not an allocation (status ``fallback-*``)."""
        return self.status.failed

    @cached_property
    def wrench(self) -> np.ndarray:
        """Predicted wrench ``A + B u`` in [N, N m] (NaN when A or B are unknown or unusable)."""
        qp = self.qp
        if qp is None or qp.A is None or qp.B is None:
            return np.full(6 if qp is None or qp.A is None else qp.A.shape[0], np.nan)
        if qp.A.shape != (qp.B.shape[0],) or qp.B.shape[1:] != self.u.shape:
            return np.full(qp.A.shape[:1] or (6,), np.nan)
        return qp.A + qp.B @ self.u

    @cached_property
    def wrench_residual(self) -> np.ndarray:
        """``y_des - wrench`` in [N, N m]."""
        if self.qp is None or self.qp.y_des is None:
            return np.full_like(self.wrench, np.nan)
        return self.qp.y_des - self.wrench

    @cached_property
    def primal_residual(self) -> float:
        """Largest constraint violation at ``u``: box in [deg], ``G u <= h`` in its units."""
        if self.qp is None:
            return float("nan")
        return primal_violation(self.qp, self.u)

    @cached_property
    def kkt_residual(self) -> float:
        """KKT residual in [deg]; 0 at the exact optimum (see :func:`kkt_residual`)."""
        if self.qp is None:
            return float("nan")
        return kkt_residual(self.qp, self.u)


class _StandardFormWhenRead:
    """``AllocationSolution.qp`` where the solution's ``__dict__`` holds none: made when first
    read by ``_make_qp = (function, args)`` and kept (the one-shot's solutions: the standard
    form is an object and four views, about 1 us, that a caller reading only ``u`` and
    ``status`` never needs). A solution made by ``__init__`` holds its ``qp``, which wins over
    this (a descriptor without ``__set__``)."""

    def __get__(self, obj, cls=None):
        if obj is None:
            return None  # the field's default, as on the class before
        make = obj.__dict__.get("_make_qp")
        qp = None if make is None else make[0](*make[1])
        obj.__dict__["qp"] = qp
        return qp


AllocationSolution.qp = _StandardFormWhenRead()


def primal_violation(qp: AllocationQP, u: np.ndarray) -> float:
    """``max(lo - u, u - hi, G u - h, 0)``."""
    worst = max(float(np.max(qp.lo - u)), float(np.max(u - qp.hi)), 0.0)
    if qp.G is not None and qp.m:
        worst = max(worst, float(np.max(qp.G @ u - qp.h)))
    return worst


def kkt_residual(qp: AllocationQP, u: np.ndarray) -> float:
    """How far ``u`` is from satisfying the KKT conditions, in [deg].

    Without ``G``: the natural residual ``max |u - clip(u - D g, lo, hi)|`` with ``g = Hu - f``
    and ``D = diag(1/H_ii)``, zero exactly at the optimum (it covers stationarity, the signs of
    the bound multipliers and complementarity at once). With ``G``: the gradient is matched by
    non-negative multipliers of the constraints active within 1e-7 (relative), by non-negative
    least squares; the residual is the unmatched part scaled by ``D``. Feasibility is measured
    apart, by :func:`primal_violation`.
    """
    g = qp.H @ u - qp.f
    D = 1.0 / np.diag(qp.H)
    if qp.G is None or not qp.m:
        return float(np.max(np.abs(u - np.minimum(np.maximum(u - D * g, qp.lo), qp.hi))))
    from scipy.optimize import nnls

    n = qp.n
    scale = 1.0 + np.abs(u)
    at_lo = u - qp.lo <= ACTIVE_RTOL * scale
    at_hi = qp.hi - u <= ACTIVE_RTOL * scale
    slack = qp.h - qp.G @ u
    rows = slack <= ACTIVE_RTOL * (1.0 + np.abs(qp.h))
    # g + sum(mu_k * grad c_k) = 0 with mu >= 0, c_k(u) <= 0 the active constraints.
    normals = [qp.G[rows].T, -np.eye(n)[:, at_lo], np.eye(n)[:, at_hi]]
    C = np.hstack(normals)
    if C.shape[1] == 0:
        return float(np.max(np.abs(D * g)))
    mu, _ = nnls(D[:, None] * C, -D * g)
    return float(np.max(np.abs(D * (g + C @ mu))))


class AllocationFailed(AllocationError):
    """``solve_allocation`` could not allocate; carries the problem and the fallback solution.

    Attributes
    ----------
    problem : the :class:`~tusk.allocation.AllocationProblem` (save it to replay the failure).
    solution : the :class:`AllocationSolution` with the safe fallback command.
    """

    def __init__(self, problem, solution: AllocationSolution) -> None:
        self.problem = problem
        self.solution = solution
        super().__init__(
            f"backend '{solution.backend}' failed ({solution.status}): "
            f"{solution.info or 'no detail'}"
        )

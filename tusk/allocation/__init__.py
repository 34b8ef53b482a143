"""Control allocation: a desired wrench -> control-surface deflections, within limits.

The problem (fields of :class:`AllocationProblem`; angles in deg, rates in deg/s):

    min_u ||W (y_des - A - B u)||^2 + l1 ||u - u_prev||^2 + l0 ||u - u_trim||^2
    subject to lb <= u <= ub, |u - u_prev| <= rate * dt, optionally G u <= h.

- :func:`solve_allocation` solves one problem with a named backend (default ``box``, exact);
- :class:`Allocator` is the stateful per-tick allocator of the control loop (``step``);
- :func:`allocate_batch` solves many independent problems at once, exactly;
- :func:`available_backends` lists the backends usable here.

This package imports neither torch nor :mod:`tusk.learning`: models enter through their
``affine_terms(o) -> (A, B)`` method. Solver libraries are imported only when a backend that
needs them is built.
"""

from ..errors import AllocationError, BackendNotFound
from .allocator import Allocator
from .backends import Backend, available_backends, make_backend
from .batch import BatchAllocation, allocate_batch
from .problem import (
    DEFAULT_L0,
    DEFAULT_L1,
    ActuatorLimits,
    AllocationProblem,
    AllocationQP,
    build_allocation_problem,
)
from .solution import AllocationFailed, AllocationSolution, BackendResult, Status
from .solve import solve_allocation

__all__ = [
    "DEFAULT_L0",
    "DEFAULT_L1",
    "ActuatorLimits",
    "AllocationError",
    "AllocationFailed",
    "AllocationProblem",
    "AllocationQP",
    "AllocationSolution",
    "Allocator",
    "Backend",
    "BackendNotFound",
    "BackendResult",
    "BatchAllocation",
    "Status",
    "allocate_batch",
    "available_backends",
    "build_allocation_problem",
    "make_backend",
    "solve_allocation",
]

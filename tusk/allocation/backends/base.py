"""The backend contract: set up once per problem shape, then ``solve`` every tick."""

from __future__ import annotations

import contextlib
import os
import sys
from abc import ABC, abstractmethod
from typing import ClassVar

from ...errors import AllocationError
from ..problem import AllocationQP
from ..solution import BackendResult


class Backend(ABC):
    """One solver set up for one shape: ``n`` actuators and ``m`` rows of ``G u <= h``.

    A backend keeps what it can reuse between solves (a factorization, a compiled problem, the
    previous solution for a warm start). ``solve`` takes an :class:`AllocationQP` of that shape
    and returns a :class:`BackendResult`; it may raise, and the caller turns that into a
    ``fallback-solver`` status. ``reset`` forgets the warm start.

    Class attributes
    ----------------
    name : the registry name (instances of families set their own, e.g. ``qpsolvers:daqp``).
    exact : the backend's answers are exact to rounding (active-set or direct methods).
    supports_G : it handles ``G u <= h``; otherwise construction with ``m > 0`` raises.
    """

    name: str = "?"
    exact: bool = False
    supports_G: ClassVar[bool] = True

    def __init__(self, n: int, m: int = 0) -> None:
        if n < 1 or m < 0:
            raise AllocationError(f"backend '{self.name}': bad shape n={n}, m={m}")
        if m and not self.supports_G:
            raise AllocationError(
                f"backend '{self.name}' solves box constraints only; G u <= h needs a QP "
                "backend such as 'qpsolvers:daqp', 'osqp', 'casadi' or 'cvxpy' "
                "(see tusk.allocation.available_backends())"
            )
        self.n = n
        self.m = m

    @abstractmethod
    def solve(self, qp: AllocationQP) -> BackendResult:
        """Solve ``qp`` (same shape as at construction), warm-started where the solver can."""

    def reset(self) -> None:  # noqa: B027 - a no-op default is right for stateless backends
        """Forget the warm start."""

    def __repr__(self) -> str:
        return f"<{type(self).__name__} '{self.name}' n={self.n} m={self.m}>"


def reject_options(name: str, options: dict) -> None:
    """Raise for options a backend does not take (no silent ignoring)."""
    if options:
        raise AllocationError(f"backend '{name}': unknown options {sorted(options)}")


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout for one-time set-up (solver libraries that print banners)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)

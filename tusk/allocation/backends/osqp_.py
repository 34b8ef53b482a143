"""``osqp``: OSQP with a persistent workspace, updated and warm-started every tick.

Set up once per shape with a dense upper-triangular ``P`` pattern and ``A = [I; G; 0]``; each
solve updates ``P``'s values, ``q``, ``l`` and ``u`` in place and starts from the previous
primal-dual pair (OSQP's ``warm_starting``). Default tolerances are tightened and the solution is
polished: at OSQP's defaults the answer is off by about 1e-3 (docs/references.md, "Control
allocation").

Two workarounds, both for OSQP 1.x:

- The last row of ``A`` is zero with ``l = u = 0``. It changes nothing, but polishing then always
  has an active row, so OSQP never prints "Polishing not needed - no active set detected" to
  stdout, which it does unconditionally on every such solve (osqp/osqp issue #785).
- Solves go through the extension object under ``OSQP._solver``: the public ``solve()`` copies
  twenty info fields into a new namespace on every call, which doubles the time of a 4-variable
  solve. Where that object is missing (another OSQP version) the public API is used.
"""

from __future__ import annotations

import numpy as np

from ...errors import AllocationError, require
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend

# Tight enough for 1e-5 agreement with the exact solver after polishing (tests check it).
DEFAULT_SETTINGS = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "polishing": True,
    "polish_refine_iter": 5,
    "max_iter": 20000,
    "warm_starting": True,
    "verbose": False,
}
_OSQP_INFTY = 1e30


class OSQPBackend(Backend):
    """OSQP, set up once; ``settings`` override :data:`DEFAULT_SETTINGS`."""

    name = "osqp"
    exact = False

    def __init__(self, n: int, m: int = 0, **settings) -> None:
        super().__init__(n, m)
        osqp = require("osqp", "osqp", "the 'osqp' allocation backend")
        import scipy.sparse as sp

        self._osqp = osqp
        self.settings = {**DEFAULT_SETTINGS, **settings}
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self._p_rows, self._p_cols = rows[order], cols[order]
        self._rows = n + m + 1
        # A = [I; G; 0], dense pattern in G so its values can be updated in place.
        data, indices = [], []
        for j in range(n):
            data += [1.0] + [0.0] * m
            indices += [j] + list(range(n, n + m))
        indptr = np.arange(n + 1) * (1 + m)
        self._A = sp.csc_matrix((np.array(data), np.array(indices), indptr), shape=(self._rows, n))
        self._G = None
        self._l = np.zeros(self._rows)
        self._u = np.zeros(self._rows)
        self._solver = None

    def _setup(self, qp: AllocationQP) -> None:
        import scipy.sparse as sp

        P = sp.csc_matrix(
            (qp.H[self._p_rows, self._p_cols], (self._p_rows, self._p_cols)),
            shape=(self.n, self.n),
        )
        self._set_G(qp.G)
        self._fill_bounds(qp)
        solver = self._osqp.OSQP()
        try:
            solver.setup(P, -qp.f, self._A, self._l, self._u, **self.settings)
        except ValueError as exc:  # unknown or bad settings
            raise AllocationError(f"backend 'osqp': setup failed ({exc})") from exc
        self._solver = solver
        self._ext = getattr(solver, "_solver", None)
        if not all(
            hasattr(self._ext, a)
            for a in ("update_data_vec", "update_data_mat", "solve", "solution", "info")
        ):
            self._ext = None

    def _set_G(self, G) -> None:
        if self.m and G is not self._G:
            values = self._A.data.reshape(self.n, 1 + self.m)
            values[:, 1:] = G.T
            self._G = G
            return True
        return False

    def _fill_bounds(self, qp: AllocationQP) -> None:
        n, m = self.n, self.m
        np.clip(qp.lo, -_OSQP_INFTY, _OSQP_INFTY, out=self._l[:n])
        np.clip(qp.hi, -_OSQP_INFTY, _OSQP_INFTY, out=self._u[:n])
        if m:
            self._l[n : n + m] = -_OSQP_INFTY
            np.clip(qp.h, -_OSQP_INFTY, _OSQP_INFTY, out=self._u[n : n + m])

    def solve(self, qp: AllocationQP) -> BackendResult:
        if self._solver is None:
            self._setup(qp)
        else:
            new_G = self._set_G(qp.G)
            self._fill_bounds(qp)
            Px = qp.H[self._p_rows, self._p_cols]
            Ax = self._A.data if new_G else None
            if self._ext is not None:
                self._ext.update_data_vec(q=-qp.f, l=self._l, u=self._u)
                self._ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
            else:
                self._solver.update(
                    q=-qp.f, l=self._l, u=self._u, Px=Px, **({"Ax": Ax} if Ax is not None else {})
                )
        if self._ext is not None:
            self._ext.solve()
            info = self._ext.info
            x = np.array(self._ext.solution.x)
        else:
            result = self._solver.solve(raise_error=False)
            info, x = result.info, np.array(result.x)
        status = info.status_val
        solved = self._osqp.SolverStatus.OSQP_SOLVED
        inaccurate = self._osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        return BackendResult(
            x,
            ok=status in (solved, inaccurate),
            iterations=int(info.iter),
            inaccurate=status == inaccurate or info.status_polish != 1,
            info=f"{info.status} (polish {info.status_polish})",
        )

    def reset(self) -> None:
        self._solver = None
        self._G = None

"""``casadi`` / ``casadi:PLUGIN``: CasADi's conic interface, built once per shape.

:class:`ConicQP` is the reusable part: a QP of fixed sparsity,

.. math::

    \\min_x \\tfrac12 x^T H x + g^T x \\quad\\text{s.t.}\\quad lba \\le A x \\le uba,\\;
    lbx \\le x \\le ubx,

built once with ``casadi.conic`` and wrapped in a CasADi Function of one packed numeric vector
(the nonzeros of ``H`` and ``A`` in CasADi's column-major order, then ``g``, the bounds and the
warm start), which cuts the Python call overhead about threefold compared with keyword calls.
Each solve warm-starts from the previous primal-dual solution.

The allocation backend is one instance with ``x = u``, dense ``H``, ``A = G``. A receding-horizon
MPC builds on the same class: stack the commands (and actuator states) of N steps into ``x``,
give ``H`` its block-banded pattern, and put the actuator dynamics (equality rows,
``lba = uba``) and the rate limits across steps (rows ``u_{k+1} - u_k``) into ``A``; only the
values change from tick to tick.

``casadi`` alone means qpOASES (an active-set solver shipped with CasADi). The plugins of
:data:`PLUGIN_OPTIONS` are listed as backends and checked by the tests; others can be named
(``casadi:ipqp``, ``casadi:highs``, ``casadi:superscs``) but are unchecked: ipqp stops at its
iteration limit on about 3 % of the benchmark family, highs returned a wrong vertex as "Optimal"
on one problem in 2000 (qpsolvers:highs solves it), superscs is off by about 1e-5. hpipm is
refused: it expects an optimal-control structure, rejects a dense ``H`` and crashes without
linear constraints (docs/references.md, "Control allocation").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import AllocationError, BackendNotFound, require
from ..problem import AllocationQP
from ..solution import BackendResult
from .base import Backend, quiet_stdout

DEFAULT_PLUGIN = "qpoases"
# Plugins checked against the exact box solver (tests); options that silence them and make them
# agree to 1e-6.
PLUGIN_OPTIONS: dict[str, dict] = {
    "qpoases": {"printLevel": "none", "sparse": False},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "daqp": {},
    "osqp": {
        "osqp": {
            "verbose": False,
            "eps_abs": 1e-9,
            "eps_rel": 1e-9,
            "polishing": True,
            "max_iter": 20000,
        }
    },
    "proxqp": {"proxqp": {"eps_abs": 1e-12}},
}
# Plugins given the objective scaled to unit curvature (max diag H = 1), so that absolute
# tolerances mean the same on every problem (HiGHS's QP solver cycles on tiny H otherwise).
SCALED = frozenset({"highs"})
_UNCHECKED_OPTIONS = {
    # HiGHS regularizes QPs by 1e-7 by default, which moves the answer by about 1e-4 deg.
    "highs": {"highs": {"output_flag": False, "qp_regularization_value": 0.0}},
}
# Plugins started cold every time: warm-started from the previous problem's multipliers, qrqp
# returns wrong answers that it reports as successful (the tests found it).
COLD = frozenset({"qrqp"})
EXACT_PLUGINS = frozenset({"qpoases", "qrqp", "daqp"})
_REFUSED = {
    "hpipm": "hpipm needs an optimal-control structure and crashes without linear constraints"
}


def installed_plugins() -> list[str]:
    """The plugins of :data:`PLUGIN_OPTIONS` that this CasADi build can load."""
    casadi = require("casadi", "casadi", "the 'casadi' allocation backends")
    with quiet_stdout():  # loading qpOASES prints its licence banner
        return [p for p in PLUGIN_OPTIONS if casadi.has_conic(p)]


@dataclass(frozen=True)
class ConicResult:
    """``x``, the multipliers (CasADi signs: positive at an upper bound) and the verdict."""

    x: np.ndarray
    lam_x: np.ndarray
    lam_a: np.ndarray
    success: bool
    status: str
    iterations: int


class ConicQP:
    """A CasADi conic QP of fixed sparsity, built once and solved many times, warm-started.

    Parameters
    ----------
    h_sparsity, a_sparsity : ``casadi.Sparsity`` of ``H`` (n x n) and ``A`` (nc x n).
    plugin : a CasADi conic plugin name (``qpoases``, ``osqp``, ...).
    options : plugin options, merged over :data:`PLUGIN_OPTIONS`.
    warm_start : start each solve from the previous solution (else from zero).
    """

    def __init__(
        self,
        h_sparsity,
        a_sparsity,
        plugin: str = DEFAULT_PLUGIN,
        options: dict | None = None,
        *,
        warm_start: bool = True,
    ) -> None:
        ca = require("casadi", "casadi", "the 'casadi' allocation backends")
        if plugin in _REFUSED:
            raise BackendNotFound(f"'casadi:{plugin}' is not offered: {_REFUSED[plugin]}")
        if not ca.has_conic(plugin):
            raise BackendNotFound(
                f"'casadi:{plugin}' not available in this CasADi build "
                f"(found: {['casadi:' + p for p in installed_plugins()]})"
            )
        defaults = PLUGIN_OPTIONS.get(plugin, _UNCHECKED_OPTIONS.get(plugin, {}))
        opts = {**defaults, **(options or {}), "error_on_fail": False}
        self.n, self.nc = h_sparsity.size1(), a_sparsity.size1()
        self.nnz_h, self.nnz_a = h_sparsity.nnz(), a_sparsity.nnz()
        n, nc = self.n, self.nc
        try:
            with quiet_stdout():
                solver = ca.conic("tusk_qp", plugin, {"h": h_sparsity, "a": a_sparsity}, opts)
        except RuntimeError as exc:
            raise AllocationError(f"backend 'casadi:{plugin}': build failed ({exc})") from exc
        sizes = [self.nnz_h, n, self.nnz_a, nc, nc, n, n, n, n, nc]
        p = ca.MX.sym("p", sum(sizes))
        parts = ca.vertsplit(p, list(np.cumsum([0, *sizes])))
        H = ca.MX(h_sparsity, parts[0])
        A = ca.MX(a_sparsity, parts[2])
        out = solver(
            h=H,
            g=parts[1],
            a=A,
            lba=parts[3],
            uba=parts[4],
            lbx=parts[5],
            ubx=parts[6],
            x0=parts[7],
            lam_x0=parts[8],
            lam_a0=parts[9],
        )
        self._f = ca.Function(
            "tusk_qp_packed", [p], [ca.vertcat(out["x"], out["lam_x"], out["lam_a"])]
        )
        self._buffer = np.zeros(sum(sizes))
        self._offsets = np.cumsum([0, *sizes])
        self.plugin = plugin
        self.warm_start = warm_start
        self._first = True
        self.reset()

    def reset(self) -> None:
        """Forget the warm start."""
        self._warm = np.zeros(2 * self.n + self.nc)

    def solve(self, h_nz, g, a_nz, lba, uba, lbx, ubx) -> ConicResult:
        """Solve with these values (``h_nz``, ``a_nz``: nonzeros in CasADi's order)."""
        o, b, n, nc = self._offsets, self._buffer, self.n, self.nc
        for k, value in enumerate((h_nz, g, a_nz, lba, uba, lbx, ubx)):
            b[o[k] : o[k + 1]] = value
        b[o[7] :] = self._warm
        if self._first:  # qpOASES prints its licence banner when its memory is first made
            self._first = False
            with quiet_stdout():
                out = np.asarray(self._f(b)).ravel()
        else:
            out = np.asarray(self._f(b)).ravel()
        stats = self._f.stats()
        success = bool(stats.get("success", False)) and bool(np.isfinite(out).all())
        if success and self.warm_start:
            self._warm = out.copy()
        return ConicResult(
            x=out[:n],
            lam_x=out[n : 2 * n],
            lam_a=out[2 * n : 2 * n + nc],
            success=success,
            status=str(stats.get("return_status", "")),
            iterations=int(stats.get("iter_count", 0) or 0),
        )


class CasadiBackend(Backend):
    """The allocation QP through :class:`ConicQP` with ``plugin`` (default qpOASES)."""

    exact = False

    def __init__(
        self,
        n: int,
        m: int = 0,
        *,
        plugin: str = DEFAULT_PLUGIN,
        scale_objective: bool | None = None,
        warm_start: bool | None = None,
        **options,
    ) -> None:
        super().__init__(n, m)
        self.scale_objective = (
            plugin in SCALED if scale_objective is None else bool(scale_objective)
        )
        ca = require("casadi", "casadi", "the 'casadi' allocation backends")
        self.name = "casadi" if plugin == DEFAULT_PLUGIN else f"casadi:{plugin}"
        self.exact = plugin in EXACT_PLUGINS
        # For OSQP, one zero row with lba = uba = 0 keeps it from printing on every solve
        # whose active set is empty (osqp/osqp issue #785; see tusk.allocation.backends.osqp_).
        self._extra = 1 if plugin == "osqp" else 0
        rows = m + self._extra
        warm = plugin not in COLD if warm_start is None else bool(warm_start)
        self._qp = ConicQP(
            ca.Sparsity.dense(n, n), ca.Sparsity.dense(rows, n), plugin, options, warm_start=warm
        )
        self._lba = np.concatenate([np.full(m, -np.inf), np.zeros(self._extra)])
        self._uba = np.zeros(rows)
        self._a_nz = np.zeros(rows * n)

    def solve(self, qp: AllocationQP) -> BackendResult:
        if self.m:
            a = self._a_nz.reshape(self.n, self.m + self._extra)  # column-major: (n, rows)
            a[:, : self.m] = qp.G.T
            self._uba[: self.m] = qp.h
        scale = 1.0 / float(np.max(np.diag(qp.H))) if self.scale_objective else 1.0
        r = self._qp.solve(
            qp.H.ravel(order="F") * scale,
            qp.f * -scale,
            self._a_nz,
            self._lba,
            self._uba,
            qp.lo,
            qp.hi,
        )
        return BackendResult(np.array(r.x), ok=r.success, iterations=r.iterations, info=r.status)

    def reset(self) -> None:
        self._qp.reset()

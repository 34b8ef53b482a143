"""The MPC allocator: the allocation of a horizon of commands through the servo dynamics.

Each tick it plans the commands ``c_0..c_{N-1}`` of an ``N``-step horizon on the grid
``h = mpc.dt_s`` and sends ``c_0`` (receding horizon). The QP, in the commands only (the servo
states are eliminated, :mod:`tusk.allocation.mpc.prediction`):

.. math::

    \\min_c \\sum_{k=1}^{N} w_k \\|W (y_{des,k} - A - B x_k)\\|^2
    + w_{rate} \\sum_{j=0}^{N-1} \\|c_j - c_{j-1}\\|^2
    + w_{trim} \\sum_{j=0}^{N-1} \\|c_j - u_{trim}\\|^2

with ``x = T c + x_free`` the predicted servo positions, ``c_{-1} = u_prev`` the last command,
``w_k = 1`` and ``1 + w_terminal`` at ``k = N``, subject to

- ``c_0`` in the one-step allocator's box: position limits cut by the rate box of the tick
  (``rate dt``), with the same empty-box (``recovering``) policy;
- ``c_j`` (``j >= 1``) within the position limits (a recovering actuator's upper or lower limit
  follows its path back at the rate) and ``|c_j - c_{j-1}| <= rate h``;
- the servo's rate limit on every predicted move, ``|x_{k+1} - x_k| <= servo.rate h``; its
  bounds are widened, where needed, to the moves of the safe hold plan (the previous command
  held, clamped into the box), so the QP is feasible on every tick.

``A(o), B(o)`` are the model's terms at the current observation, held over the horizon: the
model maps the sensed flow to the wrench and nothing predicts the flow 0.1 s ahead; over the
horizon the rig and the vane move little (the paper's sweeps take seconds), and what is known
of the future (the target schedule) comes in as the preview. The target ``y_des`` is held over
the horizon unless a preview is given.

With ``horizon = 1`` and an instantaneous servo the QP is exactly the one-step allocation QP.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...errors import AllocationError
from ..allocator import Allocator
from ..problem import DEFAULT_L0, DEFAULT_L1, rate_box, rate_step, standard_qp
from ..servo import MpcSettings, ServoModel
from ..solution import AllocationSolution, BackendResult, Status
from ..solve import classify, fallback
from .prediction import ServoPrediction
from .servo_track import ServoTrack

_HOLD_MARGIN = 1e-9  # [deg] added to the widened servo-rate bounds (rounding in the rows)


class MpcSolver:
    """The horizon QP on CasADi ``conic``, built once from its sparsity, warm-started.

    Parameters
    ----------
    n_var : number of decision variables (``N n``).
    rows : (m, n_var) constant constraint matrix.
    solver : a CasADi conic plugin (``qpoases``, ``osqp``, ``daqp``, ``qrqp``, ``proxqp``,
        ``highs``).
    options : plugin options over :data:`tusk.allocation.backends.casadi_.PLUGIN_OPTIONS`.
    """

    def __init__(self, n_var: int, rows: np.ndarray, solver: str, options: dict | None) -> None:
        from ...errors import require
        from ..backends.casadi_ import COLD, EXACT_PLUGINS, SCALED, ConicQP

        ca = require("casadi", "casadi", "the MPC allocator (backend = 'mpc')")
        # OSQP prints on every solve whose active set is empty; one zero row with lba = uba = 0
        # is always active (osqp/osqp issue #785, as in tusk.allocation.backends.casadi_)
        self._extra = 1 if solver == "osqp" else 0
        a = ca.sparsify(ca.DM(rows)) if rows.shape[0] else ca.DM(0, n_var)
        if self._extra:  # structural zeros: kept in the pattern
            a = ca.vertcat(a, ca.DM(ca.Sparsity.dense(1, n_var), 0.0))
        a_sp = a.sparsity()
        self._a_nz = np.array(a.nonzeros(), dtype=float)
        self.scale = solver in SCALED
        self.exact = solver in EXACT_PLUGINS
        self.name = f"mpc:{solver}"
        self._qp = ConicQP(
            ca.Sparsity.dense(n_var, n_var),
            a_sp,
            solver,
            options,
            warm_start=solver not in COLD,
        )

    def solve(self, H, g, lba, uba, lbx, ubx):
        """Solve with dense ``H`` (symmetric), ``g`` and the bounds (rows, then variables)."""
        s = 1.0 / float(np.max(np.diag(H))) if self.scale else 1.0
        if self._extra:
            lba, uba = np.append(lba, 0.0), np.append(uba, 0.0)
        return self._qp.solve(H.ravel() * s, g * s, self._a_nz, lba, uba, lbx, ubx)

    def reset(self) -> None:
        self._qp.reset()


class MpcAllocator(Allocator):
    """Receding-horizon allocation over the servo dynamics (the module docstring's QP).

    Parameters
    ----------
    model : anything with ``affine_terms(o) -> (A, B)``, or None to use :meth:`step_terms`.
    limits, weights, l0, l1, u_trim, n_controls : as for :class:`~tusk.allocation.Allocator`
        (``l0`` and ``l1`` are the defaults of ``mpc.w_trim`` and ``mpc.w_rate``).
    mpc : :class:`~tusk.allocation.servo.MpcSettings` (horizon, grid, weights, solver).
    servo : :class:`~tusk.allocation.servo.ServoModel`, the plant of the plan (default: an
        instantaneous servo).
    backend_options : options of the CasADi plugin.

    The loop interface is the one-step allocator's: :meth:`step` and :meth:`step_terms` never
    raise, fall back to the previous command clamped into the box (``fallback-*``) and count
    statuses. Both take an optional ``preview``: the targets over the horizon, an (N, k) array
    (row k for the tick ``k h`` after this one; row 0 is this tick's) or a callable of the
    offsets :attr:`preview_times_s` (N,) [s] returning one. ``plan_deg`` and ``plan_servo_deg``
    hold the last plan and its predicted servo positions.

    Raises
    ------
    AllocationError, ConfigError, BackendNotFound
        at construction, for bad settings, a delay the horizon cannot hold or a missing plugin.
    """

    def __init__(
        self,
        model=None,
        *,
        limits=None,
        weights=None,
        l0: float | np.ndarray = DEFAULT_L0,
        l1: float = DEFAULT_L1,
        u_trim=None,
        mpc: MpcSettings | None = None,
        servo: ServoModel | None = None,
        backend_options: dict | None = None,
        n_controls: int | None = None,
    ) -> None:
        super().__init__(
            model,
            backend="box",
            limits=limits,
            weights=weights,
            l0=l0,
            l1=l1,
            u_trim=u_trim,
            n_controls=n_controls,
        )
        self.mpc = mpc if mpc is not None else MpcSettings()
        self.servo = servo if servo is not None else ServoModel()
        self.prediction = ServoPrediction.build(self.mpc, self.servo)
        m, n = self.mpc, self.n
        N = m.horizon
        self.w_rate = self.l1 if m.w_rate is None else m.w_rate
        self.w_trim = self.l0 if m.w_trim is None else m.w_trim
        if not np.all(self.w_rate + np.asarray(self.w_trim) > 0):
            raise AllocationError(
                f"mpc.w_rate, mpc.w_trim: {self.w_rate}, {self.w_trim}; one must be > 0 "
                "(the horizon QP needs curvature where the wrench does not constrain u)"
            )
        T = self.prediction.T
        stage = np.ones(N)
        stage[-1] += m.w_terminal
        self._T = T
        self._stageT = stage[:, None] * T  # D T
        P = T.T @ self._stageT  # T' D T (N, N)
        self._P = 0.5 * (P + P.T)  # exactly symmetric: H is passed as its full dense pattern
        diff = np.eye(N) - np.eye(N, k=-1)  # c_j - c_{j-1}, c_{-1} = u_prev
        # w_trim a scalar or one per actuator (the set-up's l0), on every step of the horizon
        trim_diag = np.broadcast_to(np.asarray(self.w_trim, dtype=float), (N, n)).ravel()
        self._H_const = self.w_rate * np.kron(diff.T @ diff, np.eye(n)) + np.diag(trim_diag)
        self._servo_rows = math.isfinite(self.prediction.rate_step_deg)
        blocks = []
        if N > 1:
            blocks.append(np.kron(diff[1:], np.eye(n)))
        if self._servo_rows:
            blocks.append(np.kron(self.prediction.G_rate, np.eye(n)))
        rows = np.vstack(blocks) if blocks else np.zeros((0, N * n))
        self._G_servo = np.kron(self.prediction.G_rate, np.eye(n)) if self._servo_rows else None
        self.backend = MpcSolver(N * n, rows, m.solver, backend_options)
        self.backend_name = "mpc"
        self._step_h = rate_step(self.rate, m.dt_s)
        # bounds of the command-rate rows c_j - c_{j-1}, j >= 1: constant
        self._cmd_rate_lba = [np.tile(-self._step_h, N - 1)] if N > 1 else []
        self._cmd_rate_uba = [np.tile(self._step_h, N - 1)] if N > 1 else []
        self._j = np.arange(1, N)[:, None]
        self.track = ServoTrack(self.servo, n)
        self.track.reset(self.u_trim)
        self.preview_times_s = m.dt_s * np.arange(N) if m.preview else None
        self.plan_deg = np.tile(self.u_trim, (N, 1))
        self.plan_servo_deg = self.plan_deg.copy()
        self._tick_dt = 0.0
        self._pending = None  # the preview given to step(), for step_terms
        self._preview_now = None

    # -- state ------------------------------------------------------------------------------
    def reset(self, u_prev=None) -> None:
        """Start over: the servos at rest at ``u_prev`` (default ``u_trim``), no warm start."""
        super().reset(u_prev)
        self.track.reset(self._u_prev)
        self.plan_deg = np.tile(self._u_prev, (self.mpc.horizon, 1))
        self.plan_servo_deg = self.plan_deg.copy()

    @property
    def servo_estimate_deg(self) -> np.ndarray:
        """The servo positions the plan starts from [deg] (open-loop estimate, a copy)."""
        return self.track.x.copy()

    # -- ticks ------------------------------------------------------------------------------
    def step(self, o, y_des, dt: float, *, preview=None) -> AllocationSolution:
        """As :meth:`Allocator.step`, with an optional target ``preview``; never raises."""
        self._pending = preview
        try:
            return super().step(o, y_des, dt)
        finally:
            self._pending = None

    def step_terms(self, A, B, y_des, dt: float, *, preview=None) -> AllocationSolution:
        """As :meth:`Allocator.step_terms`, with an optional target ``preview``; never raises."""
        if preview is None:
            preview = self._pending
        self._tick_dt = _tick(dt)
        self._preview_now = preview
        return super().step_terms(A, B, y_des, dt)

    # -- internals --------------------------------------------------------------------------
    def _targets(self, y: np.ndarray, preview):
        """(N, k) targets over the horizon, or a str saying why the preview is unusable."""
        N = self.mpc.horizon
        if preview is None or not self.mpc.preview:
            return np.broadcast_to(y, (N, y.shape[0]))
        try:
            Y = preview(self.preview_times_s) if callable(preview) else preview
            Y = np.asarray(Y, dtype=float)
        except Exception as exc:  # noqa: BLE001 - a bad preview falls back, never raises
            return f"preview: {type(exc).__name__}: {exc}"
        if Y.shape != (N, y.shape[0]):
            return f"preview: shape {Y.shape}, expected ({N}, {y.shape[0]})"
        return Y

    def _emit(self, sol: AllocationSolution) -> AllocationSolution:
        sol = super()._emit(sol)
        self.track.advance(sol.u, self._tick_dt)
        return sol

    def _fail(self, status: Status, info: str, dt, A=None, B=None, y=None) -> AllocationSolution:
        self._tick_dt = _tick(dt)
        return super()._fail(status, info, dt, A, B, y)

    def _solve_terms(self, A, B, y, dt: float, qp=None) -> AllocationSolution:
        Y = self._targets(y, self._preview_now)
        if isinstance(Y, str):
            return self._fail(Status.FALLBACK_INPUT, Y, dt, A, B, y)
        if not math.isfinite(Y.sum()):
            return self._fail(Status.FALLBACK_NAN, "preview: non-finite targets", dt, A, B, y)
        start = time.perf_counter()
        try:
            qp, x = self._horizon_qp(A, B, y, Y, dt)
        except Exception as exc:  # noqa: BLE001 - the loop must not die on a build error
            return self._fail(Status.FALLBACK_SOLVER, f"mpc build: {exc}", dt, A, B, y)
        if isinstance(x, str):
            sol = fallback(qp, Status.FALLBACK_SOLVER, x, self.backend.name)
        else:
            sol = classify(qp, x, self.backend.name, time.perf_counter() - start)
        return self._emit(sol)

    def _horizon_qp(self, A, B, y, Y, dt):
        n, N, pred = self.n, self.mpc.horizon, self.prediction
        if self._w2 is not None:
            BtQ = B.T * self._w2
        elif self._Q is not None:
            BtQ = B.T @ self._Q
        else:
            BtQ = B.T
        M = BtQ @ B
        x0 = self.track.x
        v_fixed = self.track.cell_inputs(pred.dt_s, pred.n_fixed)
        x_free = pred.free_response(x0, v_fixed)
        E = (Y - A - x_free @ B.T) @ BtQ.T  # (N, n)
        g = -(self._stageT.T @ E)
        g[0] -= self.w_rate * self._u_prev
        g -= self.w_trim * self.u_trim
        H = (self._P[:, None, :, None] * M[None, :, None, :]).reshape(N * n, N * n)
        H += self._H_const
        # boxes: c_0 as the one-step allocator, c_j on the position limits (recovery path)
        step = self.rate * dt if self._rates_finite else rate_step(self.rate, dt)
        lo0, hi0, recovering = rate_box(self._u_prev, self.lb, self.ub, step)
        lo = np.empty((N, n))
        hi = np.empty((N, n))
        lo[0], hi[0], lo[1:], hi[1:] = lo0, hi0, self.lb, self.ub
        if recovering is not None and N > 1:
            path = self._j * self._step_h
            above = recovering & (self._u_prev > self.ub)
            below = recovering & (self._u_prev < self.lb)
            hi[1:] = np.where(above, np.maximum(self.ub, hi0 - path), hi[1:])
            lo[1:] = np.where(below, np.minimum(self.lb, lo0 + path), lo[1:])
        lba, uba = list(self._cmd_rate_lba), list(self._cmd_rate_uba)
        if self._servo_rows:
            hold = np.minimum(np.maximum(np.minimum(np.maximum(self._u_prev, lo0), hi0), lo), hi)
            free = pred.free_moves(x0, v_fixed, x_free)
            at_hold = (self._G_servo @ hold.ravel()).reshape(free.shape) + free
            r = pred.rate_step_deg
            lba.append((np.minimum(-r, at_hold - _HOLD_MARGIN) - free).ravel())
            uba.append((np.maximum(r, at_hold + _HOLD_MARGIN) - free).ravel())
        lba = np.concatenate(lba) if lba else np.zeros(0)
        uba = np.concatenate(uba) if uba else np.zeros(0)
        # the first move's box problem: what the statuses and the fallback are judged on
        qp = standard_qp(
            H[:n, :n].copy(), -g[0], (lo0, hi0, recovering), None, None, A, B, y, self._u_prev
        )
        r = self.backend.solve(H, g.ravel(), lba, uba, lo.ravel(), hi.ravel())
        if not r.success or not math.isfinite(r.x.sum()):
            return qp, f"{self.backend.name}: {r.status or 'no solution'}"
        plan = r.x.reshape(N, n)
        self.plan_deg = plan.copy()
        self.plan_servo_deg = self._T @ plan + x_free
        return qp, BackendResult(plan[0].copy(), ok=True, iterations=r.iterations, info=r.status)

    def __repr__(self) -> str:
        return (
            f"<MpcAllocator {self.backend.name} horizon={self.mpc.horizon} "
            f"dt={self.mpc.dt_s} s servo={self.servo} u_prev={self._u_prev}>"
        )


def _tick(dt) -> float:
    """The tick length the servo estimate advances by (0 for an unusable ``dt``)."""
    try:
        d = float(dt)
    except (TypeError, ValueError):
        return 0.0
    return d if math.isfinite(d) and d > 0 else 0.0

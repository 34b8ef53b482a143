"""The stateful allocator the control loop calls every tick.

>>> import numpy as np
>>> from tusk.allocation import Allocator
>>> alloc = Allocator(None, limits={"lb": -25, "ub": 25, "rate": 150})
>>> B = np.vstack([np.eye(4), np.zeros((2, 4))])
>>> sol = alloc.step_terms(np.zeros(6), B, [1, 2, 3, 4, 0, 0], dt=0.01)
>>> sol.status.value, sol.u.round(2).tolist()        # 1.5 deg per tick at 150 deg/s
('saturated', [1.0, 1.5, 1.5, 1.5])
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from ..errors import AllocationError
from .problem import (
    DEFAULT_L0,
    DEFAULT_L1,
    ActuatorLimits,
    AllocationQP,
    _vector,
    affine_terms_at,
    qp_terms,
    rate_box,
    rate_step,
    standard_qp,
    weight_terms,
)
from .solution import AllocationSolution, Status
from .solve import DEFAULT_BACKEND, MAX_QP_MAGNITUDE, fallback, run_backend, unusable_data

TUSK_CONTROLS = 4  # u = [d_la, d_ra, d_el, d_ru] (tusk.runs.CONTROLS)
_MAX_QP_SQUARED = MAX_QP_MAGNITUDE**2  # the tick's data check compares a sum of squares


class Allocator:
    """Allocate a desired wrench every tick, with limits, warm starts and safe fallbacks.

    Parameters
    ----------
    model : anything with ``affine_terms(o) -> (A, B)`` (see
        :func:`~tusk.allocation.problem.affine_terms_at` for the shapes it may return), or
        None to use :meth:`step_terms` only.
    backend : backend name (default ``box``, exact); built once here.
    limits : :class:`ActuatorLimits`, a dict with ``lb``, ``ub`` [deg] and ``rate`` [deg/s], or
        None for the reference servos (+-25 deg, 150 deg/s).
    weights : wrench weights W, diagonal (k,) or (k, k); None for identity.
    l0, l1 : weights of ``||u - u_trim||^2`` and ``||u - u_prev||^2`` (``l0 + l1 > 0``);
        ``l0`` a scalar or one per actuator (n,): ``sum_i l0_i (u_i - u_trim_i)^2``.
    u_trim : trim command in [deg] (default zeros); also the initial ``u_prev``.
    G, h : optional fixed constraints ``G u <= h`` (not on ``box``: use a QP backend).
    n_controls : number of actuators when nothing else gives it (default 4).
    backend_options : options for the backend (e.g. ``{"eps_abs": 1e-8}`` for osqp).
    time_budget_s : per-solve time budget in [s]: an answer that took longer is replaced by the
        fallback (status ``fallback-solver``, info "over budget"; see
        :func:`~tusk.allocation.solve.run_backend`). None (default): no budget, so simulations
        stay deterministic; the onboard loop sets a fraction of its control period.

    The loop side never raises: :meth:`step` and :meth:`step_terms` return a solution whose
    status says what happened, ``fallback-*`` holding the previous command clamped into the
    current box. ``counts`` tallies the statuses. Not thread-safe.

    Raises
    ------
    AllocationError, BackendNotFound
        at construction, for bad settings or an unavailable backend.
    """

    def __init__(
        self,
        model=None,
        *,
        backend: str = DEFAULT_BACKEND,
        limits=None,
        weights=None,
        l0: float | np.ndarray = DEFAULT_L0,
        l1: float = DEFAULT_L1,
        u_trim=None,
        G=None,
        h=None,
        n_controls: int | None = None,
        backend_options: dict | None = None,
        time_budget_s: float | None = None,
    ) -> None:
        from .backends import make_backend

        if time_budget_s is not None and not (time_budget_s > 0 and math.isfinite(time_budget_s)):
            raise AllocationError(f"time_budget_s: need a positive number, got {time_budget_s!r}")
        self.time_budget_s = time_budget_s

        lim = ActuatorLimits.coerce(limits)
        n = n_controls or _infer_n(u_trim, lim, G)
        self.model = model
        self.backend_name = backend
        self.lb = _vector("limits.lb", lim.lb, n, allow_inf=True)
        self.ub = _vector("limits.ub", lim.ub, n, allow_inf=True)
        if (self.lb > self.ub).any():
            raise AllocationError(f"limits: lb {self.lb.tolist()} > ub {self.ub.tolist()}")
        self.rate = _vector("limits.rate", lim.rate, n, allow_inf=True)
        if (self.rate < 0).any():
            raise AllocationError(f"limits.rate: negative {self.rate.tolist()} [deg/s]")
        self.u_trim = _vector("u_trim", 0.0 if u_trim is None else u_trim, n)
        self.l0 = float(l0) if np.ndim(l0) == 0 else _vector("l0", l0, n)
        self.l1 = float(l1)
        if not (np.all(self.l0 >= 0) and self.l1 >= 0 and np.all(self.l0 + self.l1 > 0)):
            raise AllocationError(f"l0, l1: need l0, l1 >= 0 and l0 + l1 > 0 (got {l0}, {l1})")
        self.set_weights(weights)
        if (G is None) != (h is None):
            raise AllocationError("G, h: give both or neither")
        self.G = None if G is None else np.array(G, dtype=float)
        self.h = None if h is None else np.array(h, dtype=float)
        if self.G is not None and (
            self.G.shape[1:] != (n,)
            or self.h.shape != self.G.shape[:1]
            or not np.isfinite(self.G).all()
        ):
            raise AllocationError(
                f"G, h: shapes {self.G.shape}, {self.h.shape}, expected "
                f"(m, {n}) and (m,), finite G"
            )
        m = 0 if self.G is None else self.G.shape[0]
        self.backend = make_backend(backend, n, m, **(backend_options or {}))
        self.n = n
        self._cI = (self.l0 + self.l1) * np.eye(n)  # a vector l0: its entries on the diagonal
        self._rates_finite = bool(np.isfinite(self.rate).all())
        self.counts: Counter[Status] = Counter()
        self._u_prev = self.u_trim.copy()

    # -- state ------------------------------------------------------------------------------
    @property
    def u_prev(self) -> np.ndarray:
        """The last command in [deg] (a copy); the rate limit and ``l1`` act around it."""
        return self._u_prev.copy()

    @u_prev.setter
    def u_prev(self, value) -> None:
        self._u_prev = _vector("u_prev", value, self.n)

    def set_weights(self, weights) -> None:
        """Replace the wrench weights W (diagonal (k,), (k, k) or None for identity); the
        controller does this every tick under the coefficients rule (W at the airspeed)."""
        self._w2, self._Q = _weights(weights)
        self.k = (
            None
            if self._Q is None and self._w2 is None
            else (self._w2.shape[0] if self._w2 is not None else self._Q.shape[0])
        )

    def set_squared_weights(self, w2: np.ndarray) -> None:
        """Set diagonal wrench weights by their squares ``w2`` (k,), unchecked: the per-tick
        path of the controller's coefficients rule (``w2`` finite, >= 0, shape (k,))."""
        self._w2, self._Q = w2, None
        self.k = w2.shape[0]

    def reset(self, u_prev=None) -> None:
        """Start over: ``u_prev`` (default ``u_trim``), no warm start, zero counts."""
        self._u_prev = self.u_trim.copy() if u_prev is None else _vector("u_prev", u_prev, self.n)
        self.backend.reset()
        self.counts.clear()

    # -- ticks ------------------------------------------------------------------------------
    def step(self, o, y_des, dt: float) -> AllocationSolution:
        """Allocate ``y_des`` [N, N m] at observation ``o`` over a tick of ``dt`` [s].

        ``A(o), B(o)`` come from ``model.affine_terms(o)``, with ``o`` as given: (n_obs,), or
        (1, n_obs) for a model that only takes batches (see
        :func:`~tusk.allocation.problem.affine_terms_at`).
        Non-finite ``o`` gives ``fallback-nan``; a model that raises or returns bad shapes gives
        ``fallback-input``. Never raises.
        """
        try:
            obs = np.asarray(o, dtype=float)
            finite = math.isfinite(obs.sum())  # any NaN or inf makes the sum so
        except (TypeError, ValueError) as exc:
            return self._fail(Status.FALLBACK_INPUT, f"o: {exc}", dt)
        if not finite:
            return self._fail(Status.FALLBACK_NAN, "o: non-finite observation", dt)
        if self.model is None:
            return self._fail(Status.FALLBACK_INPUT, "no model: use step_terms(A, B, ...)", dt)
        try:
            A, B = affine_terms_at(self.model, obs)
        except Exception as exc:  # noqa: BLE001 - the loop must not die on a model error
            return self._fail(Status.FALLBACK_INPUT, f"model: {type(exc).__name__}: {exc}", dt)
        return self.step_terms(A, B, y_des, dt)

    def step_terms(self, A, B, y_des, dt: float) -> AllocationSolution:
        """Allocate ``y_des`` with given terms ``A`` (k,), ``B`` (k, n); never raises."""
        try:
            A = np.asarray(A, dtype=float)
            B = np.asarray(B, dtype=float)
            y = np.asarray(y_des, dtype=float)
            dt = float(dt)
        except (TypeError, ValueError) as exc:
            return self._fail(Status.FALLBACK_INPUT, f"inputs: {exc}", dt)
        k = A.shape[0] if A.ndim == 1 else -1
        if B.shape != (k, self.n) or y.shape != (k,) or (self.k is not None and k != self.k):
            return self._fail(
                Status.FALLBACK_INPUT,
                f"shapes: A {A.shape}, B {B.shape}, "
                f"y_des {y.shape}; expected (k,), (k, {self.n}), (k,)",
                dt,
            )
        if not math.isfinite(dt):
            return self._fail(Status.FALLBACK_NAN, f"dt: {dt}", dt, A, B, y)
        if dt < 0:
            return self._fail(Status.FALLBACK_INPUT, f"dt: negative ({dt} s)", dt, A, B, y)
        # One check of the data, on H and f: a NaN or inf anywhere in A, B or y_des reaches
        # them (IEEE: 0 * NaN and 0 * inf are NaN, so even a channel of weight 0 does), and
        # so does an overflow. The sum of squares is at most MAX^2 only when every entry is
        # finite and at most MAX in size; anything else gets unusable_data's full verdict.
        with np.errstate(over="ignore", invalid="ignore"):  # inf - inf, overflow: checked here
            qp = self._qp(A, B, y, dt)
            h = qp.H.ravel()
            size2 = h @ h + qp.f @ qp.f
        if not size2 <= _MAX_QP_SQUARED:
            if not (np.isfinite(qp.H).all() and np.isfinite(qp.f).all()):
                return self._fail(Status.FALLBACK_NAN, "non-finite A, B or y_des", dt, A, B, y)
            bad = unusable_data(qp)  # finite but large: over MAX_QP_MAGNITUDE?
            if bad is not None:
                return self._fail(bad[0], f"{self.backend.name}: {bad[1]}", dt, A, B, y)
        return self._solve_terms(A, B, y, dt, qp)

    # -- internals --------------------------------------------------------------------------
    def _solve_terms(self, A, B, y, dt: float, qp: AllocationQP) -> AllocationSolution:
        """Solve the tick's ``qp`` on checked, finite inputs (the MPC allocator plans its
        horizon here instead)."""
        return self._emit(run_backend(self.backend, qp, budget_s=self.time_budget_s, checked=True))

    def _qp(self, A, B, y, dt: float) -> AllocationQP:
        H, f = qp_terms(
            B,
            y - A,
            self._u_prev,
            self.u_trim,
            l0=self.l0,
            l1=self.l1,
            w2=self._w2,
            Q=self._Q,
            ridge=self._cI,  # cached: (l0 + l1) I
        )
        step = self.rate * dt if self._rates_finite else rate_step(self.rate, dt)
        return self._box_qp(H, f, step, A, B, y)

    def _box_qp(self, H, f, step, A, B, y) -> AllocationQP:
        """The QP with this allocator's position box cut by the rate box of ``step`` [deg]."""
        box = rate_box(self._u_prev, self.lb, self.ub, step)
        return standard_qp(H, f, box, self.G, self.h, A, B, y, self._u_prev)

    def _fail(self, status: Status, info: str, dt, A=None, B=None, y=None) -> AllocationSolution:
        step = rate_step(
            self.rate, dt if isinstance(dt, float) and dt >= 0 and math.isfinite(dt) else 0.0
        )
        qp = self._box_qp(np.eye(self.n), np.zeros(self.n), step, A, B, y)
        return self._emit(fallback(qp, status, info, self.backend.name))

    def _emit(self, sol: AllocationSolution) -> AllocationSolution:
        self._u_prev = sol.u.copy()
        self.counts[sol.status] += 1
        return sol

    def __repr__(self) -> str:
        return f"<Allocator backend='{self.backend.name}' n={self.n} u_prev={self._u_prev}>"


def _infer_n(u_trim, lim: ActuatorLimits, G) -> int:
    for value in (u_trim, lim.lb, lim.ub, lim.rate):
        if value is not None and np.ndim(value) == 1:
            return len(value)
    if G is not None and np.ndim(G) == 2:
        return np.shape(G)[1]
    return TUSK_CONTROLS


def _weights(weights):
    """``(w^2, None)`` for diagonal weights, ``(None, W'W)`` for a matrix, ``(None, None)``."""
    if weights is None:
        return None, None
    W = np.array(weights, dtype=float)
    if not np.isfinite(W).all():
        raise AllocationError("weights: non-finite values")
    if W.ndim == 1 or (W.ndim == 2 and W.shape[0] == W.shape[1]):
        return weight_terms(W)
    raise AllocationError(f"weights: shape {W.shape}, expected (k,) or (k, k)")

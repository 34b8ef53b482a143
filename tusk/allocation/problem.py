"""The allocation problem, its checks, the rate-box policy and the standard QP form.

.. math::

    \\min_u \\|W (y_{des} - A - B u)\\|^2 + l_1 \\|u - u_{prev}\\|^2 + l_0 \\|u - u_{trim}\\|^2

subject to ``lb <= u <= ub``, ``|u - u_prev| <= rate * dt`` and optionally ``G u <= h``. Every
backend solves the same standard form, :class:`AllocationQP`:

.. math::

    \\min_u \\tfrac12 u^T H u - f^T u \\quad \\text{s.t.} \\quad lo \\le u \\le hi,\\; G u \\le h

with ``H = B'W'WB + (l0 + l1) I`` and ``f = B'W'W (y_des - A) + l1 u_prev + l0 u_trim`` (half the
objective above, up to a constant). Angles are in degrees, rates in deg/s, ``dt`` in s, the wrench
in N and N m (tusk conventions).

Empty rate box (the policy)
---------------------------
Position and one-step rate limits intersect to ``lo = max(lb, u_prev - rate dt)``,
``hi = min(ub, u_prev + rate dt)``. That box is empty for actuator ``i`` only when ``u_prev[i]``
lies outside ``[lb, ub]`` by more than one rate step. Then actuator ``i`` is pinned to the one
point the rate allows that is closest to the position range: ``u_prev - rate dt`` when above
``ub``, ``u_prev + rate dt`` when below ``lb``. It moves toward its limits as fast as the rate
allows and the other actuators are optimized as usual; the solution's status is ``recovering``.
This never raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import AllocationError
from .servo import SERVO_LIMIT_DEG, SERVO_RATE_DPS

# Regularization defaults for wrenches in N / N m and deflections in deg: control derivatives of
# the reference airframe are about 0.1 N/deg at tunnel speeds (docs/references.md, "Airframe"),
# so B'B is about 1e-2 and these weights shape, but do not dominate, the solution.
DEFAULT_L0 = 1e-4  # pull toward trim [N^2/deg^2]
DEFAULT_L1 = 1e-3  # pull toward the previous command [N^2/deg^2]


@dataclass(frozen=True)
class ActuatorLimits:
    """Position and rate limits of the actuators.

    Parameters
    ----------
    lb, ub : lower and upper deflection limits in [deg], scalars or one per actuator.
    rate : rate limit in [deg/s], a scalar or one per actuator (``inf``: none).

    The default is the reference servos (:mod:`tusk.allocation.servo`): +-25 deg and 150 deg/s.
    """

    lb: float | np.ndarray = -SERVO_LIMIT_DEG
    ub: float | np.ndarray = SERVO_LIMIT_DEG
    rate: float | np.ndarray = SERVO_RATE_DPS

    @classmethod
    def coerce(cls, value) -> ActuatorLimits:
        """An :class:`ActuatorLimits` from itself, ``None`` (defaults) or a mapping."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = set(value) - {"lb", "ub", "rate"}
            if unknown:
                raise AllocationError(
                    f"limits: unknown keys {sorted(unknown)} (expected 'lb', 'ub', 'rate')"
                )
            return cls(**value)
        raise AllocationError(
            f"limits: expected ActuatorLimits or a dict with 'lb', 'ub', "
            f"'rate', got {type(value).__name__}"
        )


def _vector(name: str, value, n: int, *, allow_inf: bool = False) -> np.ndarray:
    """``value`` as a float (n,) array (scalars broadcast), checked; errors name the field."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise AllocationError(f"{name}: not numeric ({exc})") from exc
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise AllocationError(f"{name}: shape {arr.shape}, expected ({n},) or a scalar")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        what = "NaN" if allow_inf else "non-finite values"
        raise AllocationError(f"{name}: {what} at index {np.flatnonzero(bad).tolist()}")
    return arr


def _matrix(name: str, value, shape: tuple[int | None, int | None]) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise AllocationError(f"{name}: not numeric ({exc})") from exc
    if arr.ndim != 2 or any(
        s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)
    ):
        want = "x".join("?" if s is None else str(s) for s in shape)
        raise AllocationError(f"{name}: shape {arr.shape}, expected ({want})")
    if not np.isfinite(arr).all():
        raise AllocationError(f"{name}: non-finite values")
    return arr


def _scalar(name: str, value, *, minimum: float = 0.0) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise AllocationError(f"{name}: not a number ({value!r})") from exc
    if not math.isfinite(x) or x < minimum:
        raise AllocationError(f"{name}: {x} must be finite and >= {minimum}")
    return x


def rate_box(
    u_prev: np.ndarray, lb: np.ndarray, ub: np.ndarray, step: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The feasible box of one step, with the empty-box policy of this module.

    Parameters
    ----------
    u_prev : previous command in [deg], shape (..., n).
    lb, ub : position limits in [deg], broadcast against ``u_prev``.
    step : largest move in one step, ``rate * dt`` in [deg] (``inf``: no rate limit).

    Returns
    -------
    lo, hi : the box in [deg].
    recovering : True where the box was empty and the policy pinned the actuator; None when
        there is no such actuator.
    """
    lo = np.maximum(lb, u_prev - step)
    hi = np.minimum(ub, u_prev + step)
    recovering = lo > hi
    if not recovering.any():
        return lo, hi, None
    pinned = np.where(u_prev > ub, u_prev - step, u_prev + step)
    return np.where(recovering, pinned, lo), np.where(recovering, pinned, hi), recovering


def rate_step(rate: np.ndarray, dt: float | None) -> np.ndarray:
    """``rate * dt`` in [deg], with ``inf`` where there is no rate limit (also for dt = 0)."""
    if dt is None:
        return np.full_like(rate, np.inf)
    if type(dt) is float and dt > 0.0:  # one problem's dt: inf * dt is inf already
        return rate * dt
    limited = np.isfinite(rate)  # inf * 0 would be NaN (and warn)
    return np.where(limited, np.where(limited, rate, 0.0) * dt, np.inf)


@dataclass(frozen=True, eq=False)
class AllocationQP:
    """The standard form every backend solves: min 1/2 u'Hu - f'u, lo <= u <= hi, G u <= h.

    ``A``, ``B`` and ``y_des`` are kept to report the predicted wrench, ``u_prev`` for the safe
    fallback command; ``recovering`` marks actuators pinned by the empty-rate-box policy (None:
    none).
    Backends must not modify the arrays.
    """

    H: np.ndarray
    f: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    G: np.ndarray | None = None
    h: np.ndarray | None = None
    A: np.ndarray | None = None
    B: np.ndarray | None = None
    y_des: np.ndarray | None = None
    u_prev: np.ndarray | None = None
    recovering: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.f.shape[0]

    @property
    def m(self) -> int:
        return 0 if self.G is None else self.G.shape[0]


_ARRAY_FIELDS = ("A", "B", "y_des", "u_prev", "u_trim", "W", "lb", "ub", "rate", "G", "h")
_FILE_KIND = "allocation-problem"


def frozen_instance(cls, **fields):
    """An instance of the frozen dataclass ``cls`` from all its fields, without ``__init__``'s
    per-field ``object.__setattr__`` (about 3 us saved per object; used once per loop tick):
    the keyword dict becomes the instance's ``__dict__`` (0.25 us less than copying it in)."""
    return frozen_from_dict(cls, fields)


def frozen_from_dict(cls, fields: dict):
    """:func:`frozen_instance` from a dict the caller made for it (it becomes the instance's
    ``__dict__``): a dict display costs about 0.3 us less than passing its entries as
    keywords."""
    obj = _new(cls)
    _set_attribute(obj, "__dict__", fields)
    return obj


_new = object.__new__
_set_attribute = object.__setattr__


_IDENTITY: dict[int, np.ndarray] = {}


def _identity(n: int) -> np.ndarray:
    """The (n, n) identity, made once per size (``np.eye`` costs more than the product)."""
    eye = _IDENTITY.get(n)
    if eye is None:
        eye = _IDENTITY[n] = np.eye(n)
        eye.flags.writeable = False
    return eye


def qp_terms(B, r, u_prev, u_trim, *, l0: float, l1: float, w2=None, Q=None, ridge=None):
    """THE builder of the standard form's ``H`` and ``f`` (module docstring), for one problem or
    a batch: every path that allocates (:meth:`AllocationProblem.to_qp`, the
    :class:`~tusk.allocation.Allocator` tick, :func:`~tusk.allocation.allocate_batch`) calls it.

    ``H = B' Q B + (l0 + l1) I`` and ``f = B' Q r + l1 u_prev + l0 u_trim``, with
    ``B`` (..., k, n), ``r = y_des - A`` (..., k), ``u_prev``, ``u_trim`` (..., n); ``Q = W'W``
    given as ``w2`` (k,) (diagonal W, its squares), ``Q`` (k, k), or neither (W = I). ``ridge``:
    ``(l0 + l1) I`` (n, n) precomputed by a caller that builds many (the allocator's tick).
    Returns ``H`` (..., n, n) and ``f`` (..., n), new arrays.
    """
    # a batch's B' made contiguous first: numpy's stacked matmul on contiguous operands costs
    # about 0.6x what it does on the transposed view, the copy included
    Bt = B.T if B.ndim == 2 else np.ascontiguousarray(np.swapaxes(B, -1, -2))
    BtQ = Bt * w2 if w2 is not None else (Bt @ Q if Q is not None else Bt)
    H = BtQ @ B
    H += (l0 + l1) * _identity(B.shape[-1]) if ridge is None else ridge
    f = BtQ @ r if r.ndim == 1 else (BtQ @ r[..., None])[..., 0]
    f += l1 * u_prev
    f += l0 * u_trim
    return H, f


def standard_qp(H, f, box, G, h, A, B, y_des, u_prev) -> AllocationQP:
    """The :class:`AllocationQP` of H, f and ``box = (lo, hi, recovering)`` (:func:`rate_box`),
    with what it keeps for reporting; the one assembly the problem and the allocator share."""
    lo, hi, recovering = box
    return frozen_instance(
        AllocationQP,
        H=H,
        f=f,
        lo=lo,
        hi=hi,
        G=G,
        h=h,
        A=A,
        B=B,
        y_des=y_des,
        u_prev=u_prev,
        recovering=recovering,
    )


def weight_terms(W) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(w2, Q)`` of :func:`qp_terms` for wrench weights ``W``: diagonal (k,) -> its squares;
    (k, k) -> ``W'W``; None -> identity (both None)."""
    if W is None:
        return None, None
    W = np.asarray(W, dtype=float)
    return (W * W, None) if W.ndim == 1 else (None, W.T @ W)


def weight_rows(W, k: int) -> np.ndarray:
    """:func:`weight_terms` as the compiled builder reads them (one array, C-contiguous):
    (0, k) for no weights, (1, k) the squares of a diagonal W, (k, k) ``W'W``."""
    w2, Q = weight_terms(W)
    if w2 is None and Q is None:
        return np.empty((0, k))
    return np.ascontiguousarray(Q if w2 is None else w2[None, :])


@dataclass(frozen=True, eq=False)
class AllocationProblem:
    """One validated allocation problem (tusk: k = 6 wrench axes, n = 4 surfaces).

    Parameters
    ----------
    A : wrench at zero deflection, (k,) in [N, N m].
    B : control effectiveness, (k, n) in [N/deg, N m/deg].
    y_des : desired wrench, (k,) in [N, N m].
    u_prev : previous command in [deg], (n,); default zeros.
    u_trim : trim command in [deg], (n,); default zeros.
    W : wrench weights, diagonal (k,) or a (k, k) matrix; default ones.
    l0 : weight of ``||u - u_trim||^2``, >= 0.
    l1 : weight of ``||u - u_prev||^2``, >= 0; ``l0 + l1 > 0`` keeps the problem strictly convex.
    lb, ub : position limits in [deg], scalars or (n,); default unlimited.
    rate : rate limit in [deg/s], scalar or (n,); default ``inf`` (none).
    dt : step in [s] for the rate limit; needed when any rate is finite.
    G, h : optional general constraints ``G u <= h``, (m, n) and (m,).

    Raises
    ------
    AllocationError
        naming the field, for wrong shapes, non-finite data, negative weights, ``l0 + l1 == 0``,
        ``lb > ub``, negative rates or ``dt``, a missing ``dt``, or ``G`` without ``h``.
    """

    A: np.ndarray
    B: np.ndarray
    y_des: np.ndarray
    u_prev: np.ndarray | None = None
    u_trim: np.ndarray | None = None
    W: np.ndarray | None = None
    l0: float = DEFAULT_L0
    l1: float = DEFAULT_L1
    lb: float | np.ndarray = -np.inf
    ub: float | np.ndarray = np.inf
    rate: float | np.ndarray = np.inf
    dt: float | None = None
    G: np.ndarray | None = None
    h: np.ndarray | None = None

    def __post_init__(self) -> None:
        B = _matrix("B", self.B, (None, None))
        k, n = B.shape
        if n == 0 or k == 0:
            raise AllocationError(f"B: shape {B.shape} has no rows or no columns")
        put = object.__setattr__
        put(self, "B", B)
        put(self, "A", _vector("A", self.A, k))
        put(self, "y_des", _vector("y_des", self.y_des, k))
        put(self, "u_prev", _vector("u_prev", 0.0 if self.u_prev is None else self.u_prev, n))
        put(self, "u_trim", _vector("u_trim", 0.0 if self.u_trim is None else self.u_trim, n))
        if self.W is None:
            put(self, "W", np.ones(k))
        else:
            W = np.array(self.W, dtype=float)
            put(self, "W", _vector("W", W, k) if W.ndim <= 1 else _matrix("W", W, (k, k)))
        # the weights as the compiled one-shot reads them, made with the checks, not per solve
        put(self, "_weight_rows", weight_rows(self.W, k))
        put(self, "l0", _scalar("l0", self.l0))
        put(self, "l1", _scalar("l1", self.l1))
        if self.l0 + self.l1 <= 0.0:
            raise AllocationError(
                "l0, l1: l0 + l1 must be > 0 for a strictly convex problem (try l1=1e-3)"
            )
        lb = _vector("lb", self.lb, n, allow_inf=True)
        ub = _vector("ub", self.ub, n, allow_inf=True)
        if (lb > ub).any():
            i = int(np.flatnonzero(lb > ub)[0])
            raise AllocationError(f"lb, ub: lb[{i}] = {lb[i]} > ub[{i}] = {ub[i]}")
        put(self, "lb", lb)
        put(self, "ub", ub)
        rate = _vector("rate", self.rate, n, allow_inf=True)
        if (rate < 0).any():
            raise AllocationError(f"rate: negative rate limit {rate.tolist()} [deg/s]")
        put(self, "rate", rate)
        if self.dt is None:
            if np.isfinite(rate).any():
                raise AllocationError("dt: rate limits are finite, so dt [s] is needed")
        else:
            put(self, "dt", _scalar("dt", self.dt))
        if (self.G is None) != (self.h is None):
            raise AllocationError("G, h: give both G and h for G u <= h, or neither")
        if self.G is not None:
            G = _matrix("G", self.G, (None, n))
            put(self, "G", G)
            put(self, "h", _vector("h", self.h, G.shape[0], allow_inf=True))

    @property
    def n(self) -> int:
        """Number of actuators."""
        return self.B.shape[1]

    def box(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(lo, hi, recovering)``: the one-step box with the empty-box policy (module doc)."""
        return rate_box(self.u_prev, self.lb, self.ub, rate_step(self.rate, self.dt))

    def to_qp(self) -> AllocationQP:
        """The standard form (computed once; the problem is immutable)."""
        return self._standard_form

    @cached_property
    def _standard_form(self) -> AllocationQP:
        w2, Q = weight_terms(self.W)
        H, f = qp_terms(
            self.B,
            self.y_des - self.A,
            self.u_prev,
            self.u_trim,
            l0=self.l0,
            l1=self.l1,
            w2=w2,
            Q=Q,
        )
        lo, hi, recovering = self.box()
        return standard_qp(
            H, f, (lo, hi, recovering), self.G, self.h, self.A, self.B, self.y_des, self.u_prev
        )

    def closed_form(self) -> np.ndarray:
        """The unconstrained optimum (the paper's allocation) in [deg]."""
        qp = self.to_qp()
        return np.linalg.solve(qp.H, qp.f)

    def save(self, path) -> Path:
        """Write the problem to ``path`` (safetensors + JSON header, no pickle) for replay."""
        from ..persist import save_arrays

        arrays = {
            name: np.asarray(getattr(self, name), dtype=float)
            for name in _ARRAY_FIELDS
            if getattr(self, name) is not None
        }
        header = {"l0": self.l0, "l1": self.l1, "dt": self.dt}
        return save_arrays(path, arrays, header, kind=_FILE_KIND)

    @classmethod
    def load(cls, path) -> AllocationProblem:
        """Read a problem written by :meth:`save` (validated again)."""
        from ..persist import load_arrays

        arrays, header = load_arrays(path, kind=_FILE_KIND)
        return cls(**arrays, l0=header["l0"], l1=header["l1"], dt=header["dt"])

    def objective(self, u) -> float:
        """The objective at ``u`` (the full one, not the halved standard form)."""
        u = np.asarray(u, dtype=float)
        W = self.W if self.W.ndim == 2 else np.diag(self.W)
        e = W @ (self.y_des - self.A - self.B @ u)
        return float(
            e @ e
            + self.l1 * np.sum((u - self.u_prev) ** 2)
            + self.l0 * np.sum((u - self.u_trim) ** 2)
        )


def build_allocation_problem(
    model,
    o,
    y_des,
    *,
    limits=None,
    u_prev=None,
    u_trim=None,
    weights=None,
    l0: float = DEFAULT_L0,
    l1: float = DEFAULT_L1,
    dt: float | None = None,
    G=None,
    h=None,
) -> AllocationProblem:
    """An :class:`AllocationProblem` from a model's ``affine_terms(o)`` at one observation.

    ``model`` is anything with ``affine_terms(o) -> (A, B)``; see :func:`affine_terms_at` for
    the shapes it may return. ``limits`` is an :class:`ActuatorLimits`, a dict or ``None`` for
    the reference servo limits. The result can be saved, replayed and solved by any backend.
    """
    A, B = affine_terms_at(model, o)
    lim = ActuatorLimits.coerce(limits)
    return AllocationProblem(
        A=A,
        B=B,
        y_des=y_des,
        u_prev=u_prev,
        u_trim=u_trim,
        W=weights,
        l0=l0,
        l1=l1,
        lb=lim.lb,
        ub=lim.ub,
        rate=lim.rate,
        dt=dt,
        G=G,
        h=h,
    )


def _as_numpy(x) -> np.ndarray:
    """A float array from numpy data or a tensor-like (detached, moved to CPU; no torch import)."""
    if type(x) is np.ndarray and x.dtype == np.float64:  # the per-tick case: as it is
        return x
    if hasattr(x, "detach"):
        x = x.detach()
    if hasattr(x, "cpu"):
        x = x.cpu()
    return np.asarray(x, dtype=float)


def affine_terms_at(model, o) -> tuple[np.ndarray, np.ndarray]:
    """``(A (k,), B (k, n))`` from ``model.affine_terms`` at one observation ``o``.

    The model is called with ``o`` as given, a float64 array of shape (n_obs,) (tusk's learned
    models take that as their single-frame fast path) or (1, n_obs) for models that only take
    batches. It may return unbatched ``(k,), (k, n)`` or batched ``(1, k), (1, k, n)`` terms, as
    numpy arrays or tensors (detached and converted with ``np.asarray``, so torch is never
    imported here).

    Raises
    ------
    AllocationError
        if the terms have other shapes.
    """
    A, B = model.affine_terms(np.asarray(o, dtype=float))
    A, B = _as_numpy(A), _as_numpy(B)
    if A.ndim == 2 and A.shape[0] == 1:
        A = A[0]
    if B.ndim == 3 and B.shape[0] == 1:
        B = B[0]
    if A.ndim != 1 or B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise AllocationError(
            f"model.affine_terms: returned A {A.shape}, B {B.shape}; "
            "expected (k,), (k, n) or batched (1, k), (1, k, n)"
        )
    return A, B

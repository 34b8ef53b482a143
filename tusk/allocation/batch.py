"""Many independent allocations at once, exact for the box problem (log replay, evaluation).

The same primal-dual active-set method as :mod:`tusk.allocation.boxqp`, vectorized over
problems: the problem axis is last (``H`` is ``(n, n, N)``), each iteration solves every
unconverged problem's reduced system with one LDL' factorization unrolled over the small
dimension, and problems leave the working set as soon as their active set repeats (which means
the KKT conditions hold). The iteration can cycle on a few problems (about 1 in 30,000 of the
benchmark family); those still unconverged after ``2 n + 2`` iterations are solved one by one by
:func:`~tusk.allocation.boxqp.solve_box_qp` (the dual method, which always ends). Where the
compiled kernel is installed (numba), it solves every problem instead.
:func:`allocate_batch` works in chunks of :data:`CHUNK` problems, the problem axis first, on one
thread per CPU (numpy's loops and the kernel release the Python lock, so the chunks run in
parallel). With the compiled kernel, ``box`` does a chunk in one compiled call
(:func:`~tusk.allocation.boxqp_kernel.allocate_rows`: the data screen, the compiled builder,
the solve, the classification and the wrench; up to 8 variables and 8 wrench rows 16 problems
at a time on SIMD lanes, the scalar kernel for the rest); otherwise each chunk builds its
standard form by the one numpy builder (:func:`~tusk.allocation.problem.qp_terms`, the
reference), screens its rows for non-finite data by H and f, solves and classifies, writing its
rows of the result.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..errors import AllocationError
from . import boxqp_kernel
from .boxqp import FIXED, FREE, LOWER, UPPER, solve_box_qp
from .problem import (
    DEFAULT_L0,
    DEFAULT_L1,
    qp_terms,
    rate_box,
    rate_step,
    weight_rows,
    weight_terms,
)
from .solution import Status

_TAU = 1e-13
CHUNK = 8192  # problems per chunk: its arrays stay in a core's 2 MB of L2 cache
MIN_THREAD_CHUNK = 4096  # smaller chunks are not worth a thread
BATCH_BACKENDS = ("box", "closed-form", "closed-form-clip")


def _ldl_solve(H: np.ndarray, b: np.ndarray, free: np.ndarray | None = None) -> np.ndarray:
    """Solve ``K x = b`` per problem, vectorized over the last axis.

    ``H`` is (n, n, N) symmetric positive definite, ``b`` (n, N). With the (n, N) mask ``free``,
    ``K`` is ``H`` restricted to the free variables and the identity on the others (so bound
    variables come out as ``b``); without it ``K = H``. LDL' unrolled over the small dimension,
    on (N,) lanes.
    """
    n = b.shape[0]
    fr = None if free is None else free.astype(float)
    d: list = [None] * n
    L: list = [[None] * n for _ in range(n)]
    for j in range(n):
        Ld = [L[j][p] * d[p] for p in range(j)]
        dj = H[j, j] if fr is None else H[j, j] * fr[j] + (1.0 - fr[j])
        for p in range(j):
            dj = dj - L[j][p] * Ld[p]
        d[j] = dj
        for i in range(j + 1, n):
            s = H[i, j] if fr is None else H[i, j] * (fr[i] * fr[j])
            for p in range(j):
                s = s - L[i][p] * Ld[p]
            L[i][j] = s / dj
    y = [b[i] for i in range(n)]
    for i in range(1, n):
        for p in range(i):
            y[i] = y[i] - L[i][p] * y[p]
    x = [y[i] / d[i] for i in range(n)]
    for i in range(n - 2, -1, -1):
        for p in range(i + 1, n):
            x[i] = x[i] - L[p][i] * x[p]
    return np.array(x)


def _matvec(H, u):
    """``H u`` on lanes (einsum's inner loop beats lane-by-lane products here by 2x)."""
    return np.einsum("ijn,jn->in", H, u)


def _point(H, f, lo, hi, state):
    """Vectorized: bound variables at their bounds, free ones optimal for the rest."""
    free = state == FREE
    c = np.where(free, 0.0, np.where(state == UPPER, hi, lo))
    rhs = np.where(free, f - _matvec(H, c), c)
    return _ldl_solve(H, rhs, free)


def _next_state(H, f, lo, hi, tau, u, state, diag):
    """The active-set update on lanes; ties (within tau) keep a bound variable bound."""
    step = (_matvec(H, u) - f) / diag
    w = np.where(state == FREE, u, u - step)  # the projected-gradient point of each variable
    new = np.where(w < lo - tau, LOWER, np.where(w > hi + tau, UPPER, FREE)).astype(np.int8)
    new[(state == LOWER) & (w <= lo + tau)] = LOWER
    new[(state == UPPER) & (w >= hi - tau)] = UPPER
    new[state == FIXED] = FIXED
    return new, step


def solve_box_batch(
    H: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, max_iter: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimizers of ``1/2 u'Hu - f'u`` on ``lo <= u <= hi`` for many problems.

    Parameters
    ----------
    H : (N, n, n) symmetric positive definite.
    f, lo, hi : (N, n); bounds may be infinite, ``lo <= hi``.

    Returns
    -------
    u : (N, n) optima.
    state : (N, n) int8, per variable FREE 0, LOWER -1, UPPER 1, FIXED 2.
    """
    N, n = f.shape
    if _compiled(max_iter):
        return _solve_compiled(H, f, lo, hi)
    u = np.empty((N, n))
    state = np.empty((N, n), dtype=np.int8)
    for s in range(0, N, CHUNK):
        sl = slice(s, min(s + CHUNK, N))
        uc, sc = _solve_lanes(
            np.ascontiguousarray(H[sl].transpose(1, 2, 0)),
            f[sl].T.copy(),
            lo[sl].T.copy(),
            hi[sl].T.copy(),
            max_iter,
        )
        u[sl], state[sl] = uc.T, sc.T
    return u, state


def _solve_lanes(H, f, lo, hi, max_iter):
    """The active-set iteration on lanes: H (n, n, N), f, lo, hi (n, N)."""
    n, N = f.shape
    state = np.where(lo == hi, FIXED, FREE).astype(np.int8)
    # the unconstrained optimum first (fixed variables aside)
    u = _point(H, f, lo, hi, state) if (state == FIXED).any() else _ldl_solve(H, f)
    tau = _TAU * (1.0 + np.max(np.abs(np.minimum(np.maximum(u, lo), hi)), axis=0))
    diag = np.einsum("iin->in", H).copy()
    out_u = np.empty((n, N))
    out_s = np.empty((n, N), dtype=np.int8)
    work = np.arange(N)
    cap = 2 * n + 2 if max_iter is None else max_iter
    for it in range(cap + 1):
        if it:
            u = _point(H, f, lo, hi, state)
        new, _ = _next_state(H, f, lo, hi, tau, u, state, diag)
        same = np.all(new == state, axis=0)
        done = np.flatnonzero(same)
        if len(done):
            idx = work[done]
            out_u[:, idx] = np.minimum(
                np.maximum(u.take(done, 1), lo.take(done, 1)), hi.take(done, 1)
            )
            out_s[:, idx] = state.take(done, 1)
            if len(done) == len(work):
                return out_u, out_s
            keep = np.flatnonzero(~same)
            work = work[keep]
            H, f, lo, hi = H.take(keep, 2), f.take(keep, 1), lo.take(keep, 1), hi.take(keep, 1)
            tau, diag, state = tau[keep], diag.take(keep, 1), new.take(keep, 1)
        else:
            state = new
    for col, i in enumerate(work):  # a few cycling problems: the dual method, one by one
        ui, si, _ = solve_box_qp(H[:, :, col], f[:, col], lo[:, col], hi[:, col], path="python")
        out_u[:, i], out_s[:, i] = ui, si
    return out_u, out_s


def _compiled(max_iter: int | None) -> bool:
    """Whether the compiled kernel solves the batch (installed; it has no iteration cap)."""
    return boxqp_kernel.AVAILABLE and max_iter is None


def _solve_compiled(H, f, lo, hi, u=None, state=None, threads=None):
    """Every problem by the compiled kernel; H (N, n, n), f, lo, hi (N, n) (the problem axis
    first, as the kernel reads them); writes and returns u, state (N, n) (new arrays where not
    given). ``threads``: :func:`~tusk.allocation.boxqp_kernel.solve_many`'s."""
    u = np.empty(f.shape) if u is None else u
    state = np.empty(f.shape, dtype=np.int8) if state is None else state
    boxqp_kernel.load()
    c = np.ascontiguousarray
    bad = boxqp_kernel.solve_many(c(H), c(f), c(lo), c(hi), u, state, threads=threads)
    if bad:
        raise AllocationError(f"box: {bad} problems with H not positive definite")
    return u, state


@dataclass(frozen=True, eq=False)
class BatchAllocation:
    """Results of :func:`allocate_batch` for N problems.

    Attributes
    ----------
    u : (N, n) commands in [deg].
    status : (N,) status strings (values of :class:`~tusk.allocation.Status`).
    active_lower, active_upper : (N, n) masks of active bounds.
    wrench : (N, k) predicted wrench ``A + B u`` in [N, N m].
    wrench_residual : (N, k) ``y_des - wrench``.
    """

    u: np.ndarray
    status: np.ndarray
    active_lower: np.ndarray
    active_upper: np.ndarray
    wrench: np.ndarray
    wrench_residual: np.ndarray

    @property
    def saturated(self) -> np.ndarray:
        """(N,) True where a solved allocation has an active bound."""
        solved = np.isin(self.status, [Status.SATURATED.value, Status.RECOVERING.value])
        return solved & (self.active_lower.any(axis=1) | self.active_upper.any(axis=1))

    @property
    def failed(self) -> np.ndarray:
        """(N,) True where the command is a safe fallback (non-finite input)."""
        return np.char.startswith(self.status.astype(str), "fallback-")


def _rows(name: str, value, N: int, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` broadcast to (N, *shape) floats (a view where possible); errors name it."""
    arr = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(arr, (N, *shape))
    except ValueError as exc:
        raise AllocationError(
            f"{name}: shape {arr.shape} does not broadcast to {(N, *shape)}"
        ) from exc


def _distinct(a: np.ndarray) -> np.ndarray:
    """The entries of a broadcast array once: its axes of stride 0 cut to length 1 (checks on
    a limit given as a scalar cost one comparison, not N n)."""
    return a[tuple(slice(0, 1) if s == 0 else slice(None) for s in a.strides)]


def _any_rows(mask: np.ndarray) -> np.ndarray:
    """``mask.any(axis=1)`` for an (N, n) bool or int8 array: where a row is 1, 2, 4 or 8 bytes,
    as one integer per row (a reduction over rows of 4 costs 20 ns a row, this about 1)."""
    N, n = mask.shape
    if n in (1, 2, 4, 8) and mask.itemsize == 1 and mask.flags.c_contiguous:
        return mask.view(f"u{n}").reshape(N) != 0
    return mask.any(axis=1)


_STATUS_NAMES = np.array(
    [
        Status.OPTIMAL.value,
        Status.SATURATED.value,
        Status.RECOVERING.value,
        Status.UNCONSTRAINED.value,
        Status.CLIPPED.value,
        Status.FALLBACK_NAN.value,
    ]
)
_OPT, _SAT, _REC, _UNC, _CLIP, _NAN = range(6)


def allocate_batch(
    A,
    B,
    y_des,
    *,
    u_prev=None,
    u_trim=None,
    W=None,
    l0: float = DEFAULT_L0,
    l1: float = DEFAULT_L1,
    lb=-np.inf,
    ub=np.inf,
    rate=np.inf,
    dt=None,
    backend: str = "box",
    max_iter: int | None = None,
) -> BatchAllocation:
    """Solve N independent allocation problems (the fields of ``AllocationProblem``, batched).

    Parameters
    ----------
    A : (N, k) [N, N m]; B : (N, k, n) or one (k, n) for all; y_des : (N, k).
    u_prev, u_trim : (N, n) or (n,) in [deg]; default zeros.
    W : (k,) diagonal or (k, k) wrench weights, shared; default ones.
    l0, l1 : regularization weights (scalars, ``l0 + l1 > 0``).
    lb, ub : position limits in [deg], scalar, (n,) or (N, n).
    rate : rate limits in [deg/s], scalar, (n,) or (N, n); dt : scalar or (N,) in [s].
    backend : ``box`` (exact, the default), ``closed-form`` or ``closed-form-clip``.

    Rows with non-finite data get status ``fallback-nan`` and the safe command (``u_prev``
    clamped into the box; held where ``dt`` is unusable, zeros where ``u_prev`` is not finite);
    the empty rate-box policy is that of :mod:`tusk.allocation.problem`.

    Raises
    ------
    AllocationError
        for shapes that do not fit, bad weights, ``lb > ub`` or an unknown backend.
    """
    if backend not in BATCH_BACKENDS:
        raise AllocationError(
            f"allocate_batch: backend '{backend}' has no batched solver "
            f"(batched: {list(BATCH_BACKENDS)})"
        )
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise AllocationError(f"A: shape {A.shape}, expected (N, k)")
    N, k = A.shape
    B = np.asarray(B, dtype=float)
    n = B.shape[-1]
    args = {
        "B": _rows("B", B, N, (k, n)),
        "y": _rows("y_des", y_des, N, (k,)),
        "u_prev": _rows("u_prev", 0.0 if u_prev is None else u_prev, N, (n,)),
        "u_trim": _rows("u_trim", 0.0 if u_trim is None else u_trim, N, (n,)),
        "lb": _rows("lb", lb, N, (n,)),
        "ub": _rows("ub", ub, N, (n,)),
        "rate": _rows("rate", rate, N, (n,)),
    }
    lb_, ub_, rate_ = (_distinct(args[name]) for name in ("lb", "ub", "rate"))
    if np.any(lb_ > ub_):
        raise AllocationError("lb, ub: lb > ub for some problem")
    if (rate_ < 0).any():
        raise AllocationError("rate: negative rate limits")
    if dt is None and np.isfinite(rate_).any():
        raise AllocationError("dt: rate limits are finite, so dt [s] is needed")
    args["dt"] = None if dt is None else _rows("dt", dt, N, ())
    if not (l0 >= 0 and l1 >= 0 and l0 + l1 > 0):
        raise AllocationError(f"l0, l1: need l0, l1 >= 0 and l0 + l1 > 0 (got {l0}, {l1})")
    Wv = np.ones(k) if W is None else np.asarray(W, dtype=float)
    if Wv.shape not in ((k,), (k, k)) or not np.isfinite(Wv).all():
        raise AllocationError(f"W: shape {Wv.shape}, expected ({k},) or ({k}, {k}), finite")
    # (w2, None), (None, W'W), or (None, None) for no W: no product with ones
    weights = weight_terms(None if W is None else Wv)
    out = (
        np.empty((N, n)),  # u
        np.empty(N, dtype=np.int8),  # status codes
        np.empty((N, n), dtype=bool),  # active lower
        np.empty((N, n), dtype=bool),  # active upper
        np.empty((N, k)),  # wrench
        np.empty((N, k)),  # wrench residual
    )

    if backend == "box" and _compiled(max_iter):
        boxqp_kernel.load()  # once, before the chunks' threads
        rows = _compiled_rows(A, args, None if W is None else Wv, l0, l1, out)
        failed = []

        def run(sl: slice) -> None:
            failed.append(rows(sl))

    else:

        def run(sl: slice) -> None:
            chunk = {name: (None if v is None else v[sl]) for name, v in args.items()}
            _chunk(A[sl], weights, l0, l1, backend, max_iter, [o[sl] for o in out], **chunk)

    _on_threads(run, N)
    if backend == "box" and _compiled(max_iter) and sum(failed):
        raise AllocationError(f"box: {sum(failed)} problems with H not positive definite")
    u, code, lower, upper, wrench, residual = out
    return BatchAllocation(
        u=u,
        status=_STATUS_NAMES[code],
        active_lower=lower,
        active_upper=upper,
        wrench=wrench,
        wrench_residual=residual,
    )


def _on_threads(run, N: int) -> None:
    """``run(slice)`` over chunks of the N problems, on one thread per CPU where there are
    several chunks: numpy's loops and the kernel release the Python lock, so the chunks' builds,
    solves and classifications run in parallel (each chunk writes only its own rows)."""
    threads = os.cpu_count() or 1
    size = min(CHUNK, max(MIN_THREAD_CHUNK, -(-N // threads)))
    slices = [slice(s, min(s + size, N)) for s in range(0, N, size)]
    if threads == 1 or len(slices) == 1:
        for sl in slices:
            run(sl)
        return
    with ThreadPoolExecutor(min(threads, len(slices))) as pool:
        for done in [pool.submit(run, sl) for sl in slices]:
            done.result()  # raises what the chunk raised


def _compact(a: np.ndarray) -> np.ndarray:
    """A broadcast (N, ...) array as the compiled rows read it: its one row (1, ...) where it
    is the same for all (stride 0), else itself; C-contiguous and read-only (see
    :func:`_read_only`)."""
    return _read_only(np.array(a[:1]) if a.strides[0] == 0 else np.ascontiguousarray(a))


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``. numba compiles one version per argument type, and whether an
    array is writable is part of its type: a caller's broadcast (read-only) limits or B would
    each cost ``allocate_rows`` another compile (70-90 s on a cold cache) where all inputs
    read-only make one."""
    view = a.view()
    view.flags.writeable = False
    return view


_KERNEL_CODES = np.array([_OPT, _SAT, _REC, _NAN], dtype=np.int8)


def _compiled_rows(A, args, W, l0, l1, out):
    """``rows(slice)``: the box problems of a slice, from the data to the result rows, in one
    compiled call (:func:`~tusk.allocation.boxqp_kernel.allocate_rows`: the standard form by
    the compiled builder, the screen, the solve, the classification, the wrench); returns the
    number of failed solves. Each call has its own workspace, so slices run on threads."""
    N, k = A.shape
    n = out[0].shape[1]
    Qk = _read_only(weight_rows(W, k))
    data = [_read_only(np.ascontiguousarray(A))] + [
        _compact(args[name]) for name in ("B", "y", "u_prev", "u_trim", "lb", "ub", "rate")
    ]
    dt = _compact(np.zeros(1) if args["dt"] is None else args["dt"])  # no dt: rates all inf

    def part(a: np.ndarray, sl: slice) -> np.ndarray:
        return a if a.shape[0] == 1 else a[sl]

    def rows(sl: slice) -> int:
        A_, B_, y_, up, ut, lb, ub, rate = (part(a, sl) for a in data)
        return boxqp_kernel.allocate_rows(
            A_,
            B_,
            y_,
            up,
            ut,
            Qk,
            l0,
            l1,
            lb,
            ub,
            rate,
            part(dt, sl),
            _KERNEL_CODES,
            *[o[sl] for o in out],
            *boxqp_kernel.workspace(n),
            *boxqp_kernel.build_workspace(n, k),
            boxqp_kernel.LANES,
        )

    return rows


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    """(N,) True where the rows of all the (N, ...) arrays are finite.

    A row's sum is not finite when an entry is not (NaN and inf propagate), so sums, one matrix
    product per array, screen the rows; only the rows whose sum is not finite (a NaN or inf, or
    finite values overflowing) are checked entry by entry. A broadcast array (one row for all,
    stride 0) is checked once.
    """
    N = arrays[0].shape[0]
    total = np.zeros(N)
    for a in arrays:
        if a.strides[0] == 0:
            total += 0.0 if np.isfinite(a[0]).all() else np.nan
        else:
            flat = a.reshape(N, -1)
            total += flat @ np.ones(flat.shape[1])
    finite = np.isfinite(total)
    if not finite.all():
        rows = np.flatnonzero(~finite)
        finite[rows] = np.logical_and.reduce(
            [np.isfinite(a[rows].reshape(len(rows), -1)).all(1) for a in arrays]
        )
    return finite


def _chunk(A, weights, l0, l1, backend, max_iter, out, *, B, y, u_prev, u_trim, lb, ub, rate, dt):
    """One chunk, the problem axis first (as the builder and the kernel read it): writes u, the
    status codes, the active masks, the wrench and its residual into the rows ``out``."""
    u, code_out, lower, upper, wrench, residual = out
    N, k, n = B.shape
    w2, Q = weights
    with np.errstate(invalid="ignore"):  # inf * 0, inf - inf in rows that are dropped below
        H, f = qp_terms(B, y - A, u_prev, u_trim, l0=l0, l1=l1, w2=w2, Q=Q)  # the one builder
        # a non-finite entry of B, A, y, u_prev or u_trim makes H or f non-finite (inf times
        # anything is inf or NaN), so H and f screen the rows
        finite = _finite_rows(H, f)
    good_dt = None if dt is None else np.isfinite(dt) & (dt >= 0)
    if good_dt is not None:
        finite &= good_dt
    clean = bool(finite.all())
    up = u_prev
    if not clean:
        # what the screen flagged, checked on the data: only these rows get the safe command
        # (a row of finite data whose H overflowed goes to the solver, as before the screen)
        rows = np.flatnonzero(~finite)
        finite[rows] = _finite_rows(B[rows], A[rows], y[rows], u_prev[rows], u_trim[rows])
        if good_dt is not None:
            finite &= good_dt
        clean = bool(finite.all())
    if not clean:  # a neutral QP where the data is bad
        bad = ~finite
        H[bad], f[bad] = np.eye(n), 0.0
        up = np.where(np.isfinite(up), up, 0.0)
    step = np.inf if dt is None else rate_step(rate, np.where(good_dt, dt, 0.0)[:, None])
    lo, hi, recovering = rate_box(up, lb, ub, step)
    if backend == "box":
        if _compiled(max_iter):
            state = np.empty((N, n), dtype=np.int8)
            _solve_compiled(H, f, lo, hi, u, state, threads=1)  # the chunks are on threads
        else:
            u[:], state = solve_box_batch(H, f, lo, hi, max_iter=max_iter)
        code = np.where(_any_rows(state), _SAT, _OPT)  # FREE is 0
        if recovering is not None:
            code[_any_rows(recovering)] = _REC
        fixed = state == FIXED
        np.logical_or(state == LOWER, fixed, out=lower)
        np.logical_or(state == UPPER, fixed, out=upper)
    else:
        u[:] = _ldl_solve(np.ascontiguousarray(H.transpose(1, 2, 0)), f.T.copy()).T
        np.less(u, lo, out=lower)
        np.greater(u, hi, out=upper)
        code = np.where((lower | upper).any(1), _UNC if backend == "closed-form" else _CLIP, _OPT)
        if backend == "closed-form-clip":
            np.minimum(np.maximum(u, lo, out=u), hi, out=u)
    if not clean:
        safe = np.minimum(np.maximum(up[bad], lo[bad]), hi[bad])
        u[bad] = safe
        code[bad] = _NAN
        lower[bad] = safe <= lo[bad]
        upper[bad] = safe >= hi[bad]
    code_out[:] = code
    with np.errstate(invalid="ignore"):
        np.einsum("nki,ni->nk", B, u, out=wrench)
        wrench += A
        if not clean:
            wrench[bad] = np.nan
        np.subtract(y, wrench, out=residual)

"""Exact solver for small box-constrained QPs: a dual active-set method, compiled or in Python.

Solves ``min 1/2 u'Hu - f'u`` subject to ``lo <= u <= hi`` for a symmetric positive definite
``H`` of a few to a few tens of variables (tusk: 4; PX4 sizes for 16). :func:`solve_box_qp` runs
the compiled kernel (:mod:`tusk.allocation.boxqp_kernel`, numba) where it is installed, else
Python: up to 16 variables the primal-dual iteration in floats (:func:`_solve_small`, the
kernel's first phase, here to its end), and the kernel's steps in Python floats with LAPACK and
BLAS calls where it cycles or beyond 16.

Method: Goldfarb & Idnani's dual active-set method (Math. Programming 27, 1983; what quadprog
does) specialized to bounds. With ``M = H^{-1}`` and the unconstrained optimum ``u0 = M f``, the
optimum with the bounds of a working set ``T`` held at their values ``c_T`` is
``u = u0 + M_{:,T} nu`` with ``M_TT nu = c_T - u0_T``, and ``nu = (H u - f)_T`` are the
multipliers, which must point out of the box (``>= 0`` at a lower bound, ``<= 0`` at an upper).
The unconstrained optimum comes first (done if it is in the box). The working set starts from
the bounds it violates, or from the caller's warm start (the previous solution's active set)
when that holds all of them, as it does for the slowly varying problems of a control loop; a
start whose multipliers have the wrong sign loses its worst bound until none has (the empty
set qualifies). Then the most violated bound is added, and a bound whose multiplier would change
sign on the way leaves first (a partial step). Every full step raises the dual objective, so no
working set repeats and the method ends, with cost growing with the number of bounds that
change, not with ``3^n``. The answer is the direct solve on the final set: exact to rounding
and deterministic. Bounds are linearly independent, so the steps never degenerate; a variable
with ``lo == hi`` is held there (FIXED).

States: ``FREE = 0``, ``LOWER = -1``, ``UPPER = 1``, ``FIXED = 2`` (``lo == hi``).
"""

from __future__ import annotations

import math
from operator import mul

import numpy as np
from scipy.linalg import blas, lapack

from ..errors import AllocationError, ConfigError, MissingOptionalDependency
from . import boxqp_kernel as kernel
from .boxqp_kernel import FIXED, FREE, LOWER, TAU, UPPER

__all__ = [
    "FIXED",
    "FREE",
    "LOWER",
    "UPPER",
    "compiled",
    "solve_box_qp",
    "solve_spd",
    "unconstrained_optimum",
]

_K = kernel.PYTHON  # the kernel's steps as plain Python: one definition for both paths
_UNROLLED = 4  # up to this size the unconstrained solve is unrolled float code, not LAPACK
_SMALL = 16  # up to this size the primal-dual iteration (_solve_small) comes first
_EYE: dict[int, np.ndarray] = {}
_INF, _NEG_INF = math.inf, -math.inf
# the two ways a solve fails (AllocationError, a ValueError): the box backend's too
NOT_POSITIVE_DEFINITE = (
    "H: not positive definite; pass a symmetric positive definite H "
    "(AllocationProblem.to_qp makes one where l0 + l1 > 0)"
)
ITERATION_CAP_REACHED = (
    "H: iteration cap reached (ill-conditioned H?); check H's conditioning, or raise max_iter"
)


def compiled() -> bool:
    """True when the compiled kernel (numba) is installed and in use."""
    return kernel.AVAILABLE


def solve_spd(M: list[list[float]], b: list[float]) -> list[float]:
    """Solve ``M x = b`` for a small symmetric positive definite ``M`` (LDL', no pivoting);
    :class:`~tusk.errors.AllocationError` where a pivot is not positive (as the kernel's
    ``_factor`` and LAPACK refuse such an ``M``)."""
    k = len(b)
    if k == 4:
        return _solve4(M, b)
    if k == 3:
        return _solve3(M, b)
    if k == 2:
        (a00, a01), (a10, a11) = M
        d = a00 * a11 - a01 * a10
        if not (a00 > 0.0 and d > 0.0):
            raise AllocationError(NOT_POSITIVE_DEFINITE)
        return [(a11 * b[0] - a01 * b[1]) / d, (a00 * b[1] - a10 * b[0]) / d]
    if k == 1:
        if not M[0][0] > 0.0:
            raise AllocationError(NOT_POSITIVE_DEFINITE)
        return [b[0] / M[0][0]]
    if k == 0:
        return []
    _, x, info = lapack.dposv(np.array(M), np.array(b), lower=1)
    if info != 0:
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    return x.tolist()


def _solve3(M, b):
    (a00, _, _), (a10, a11, _), (a20, a21, a22) = M
    if not a00 > 0.0:
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    return _ldl3(a00, a10, a11, a20, a21, a22, b[0], b[1], b[2])


def _ldl3(a00, a10, a11, a20, a21, a22, y0, y1, y2):
    """``x`` of the 3x3 SPD system given by its lower triangle (LDL', unrolled)."""
    l10 = a10 / a00
    l20 = a20 / a00
    d1 = a11 - l10 * a10
    t21 = a21 - l20 * a10
    l21 = t21 / d1
    d2 = a22 - l20 * a20 - l21 * t21
    if not (d1 > 0.0 and d2 > 0.0):
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    y1 -= l10 * y0
    y2 -= l20 * y0 + l21 * y1
    x2 = y2 / d2
    x1 = y1 / d1 - l21 * x2
    x0 = y0 / a00 - l10 * x1 - l20 * x2
    return [x0, x1, x2]


def _solve4(M, b):
    (a00, _, _, _), (a10, a11, _, _), (a20, a21, a22, _), (a30, a31, a32, a33) = M
    if not a00 > 0.0:
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    l10 = a10 / a00
    l20 = a20 / a00
    l30 = a30 / a00
    d1 = a11 - l10 * a10
    t21 = a21 - l20 * a10
    t31 = a31 - l30 * a10
    l21 = t21 / d1
    l31 = t31 / d1
    d2 = a22 - l20 * a20 - l21 * t21
    t32 = a32 - l30 * a20 - l31 * t21
    l32 = t32 / d2
    d3 = a33 - l30 * a30 - l31 * t31 - l32 * t32
    if not (d1 > 0.0 and d2 > 0.0 and d3 > 0.0):
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    y0, y1, y2, y3 = b
    y1 -= l10 * y0
    y2 -= l20 * y0 + l21 * y1
    y3 -= l30 * y0 + l31 * y1 + l32 * y2
    x3 = y3 / d3
    x2 = y2 / d2 - l32 * x3
    x1 = y1 / d1 - l21 * x2 - l31 * x3
    x0 = y0 / a00 - l10 * x1 - l20 * x2 - l30 * x3
    return [x0, x1, x2, x3]


def unconstrained_optimum(H: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``H^{-1} f`` for a symmetric positive definite ``H``: unrolled floats up to 4 variables,
    LAPACK (``dposv``) beyond."""
    if f.shape[0] <= _UNROLLED:
        return np.array(solve_spd(H.tolist(), f.tolist()))
    _, x, info = lapack.dposv(H, f, lower=1)
    if info != 0:
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    return x


def solve_box_qp(
    H, f, lo, hi, state=None, *, max_iter: int | None = None, path: str | None = None
):
    """Exact minimizer of ``1/2 u'Hu - f'u`` on ``lo <= u <= hi``.

    Parameters
    ----------
    H : symmetric positive definite (n, n), an array or nested lists.
    f, lo, hi : (n,); bounds may be infinite, ``lo <= hi``.
    state : warm start, the ``state`` returned by a previous call (or None).
    max_iter : equality solves before giving up (default ``10 n + 10``; the method ends long
        before on any problem seen).
    path : ``"compiled"`` or ``"python"`` to force one (default: compiled where installed).

    Returns
    -------
    u : (n,) array, the optimum, with bound variables exactly at their bounds.
    state : (n,) int8 array, per variable FREE, LOWER, UPPER or FIXED.
    iterations : equality solves done (1: the unconstrained optimum was inside).

    Raises
    ------
    AllocationError (a ValueError)
        when ``H`` is not positive definite or the iteration cap is reached.
    """
    H = np.ascontiguousarray(H, dtype=float)
    f = np.ascontiguousarray(f, dtype=float)
    lo = np.ascontiguousarray(lo, dtype=float)
    hi = np.ascontiguousarray(hi, dtype=float)
    n = f.shape[0]
    cap = -1 if max_iter is None else int(max_iter)
    if path is None:
        path = "compiled" if kernel.AVAILABLE else "python"
    if path == "compiled":
        if not kernel.AVAILABLE:
            raise MissingOptionalDependency(
                "numba", "fast", "the compiled box kernel (path 'compiled')"
            )
        if state is None or len(state) != n:
            out = np.zeros(n, np.int8)
        else:
            out = np.array(state, dtype=np.int8)
        u = np.empty(n)
        kernel.load()
        count = kernel.solve(H, f, lo, hi, out, u, *kernel.workspace(n), cap)
    elif path == "python":
        small = None
        if n <= _UNROLLED and cap < 0:
            small = _solve_small(H.tolist(), f.tolist(), lo.tolist(), hi.tolist(), state)
        elif n <= _SMALL and cap < 0:
            _, x, info = lapack.dposv(H, f, lower=1)
            if info == 0:
                small = _solve_small(
                    H.tolist(), f.tolist(), lo.tolist(), hi.tolist(), state, x.tolist(), (H, f)
                )
        if small is None:
            u, out, count = _solve_python(H, f, lo, hi, state, cap)
        else:
            u, out, count = np.array(small[0]), np.array(small[1], dtype=np.int8), small[2]
    else:
        raise ConfigError(
            "path", f"{path!r}; use 'compiled', 'python' or None (compiled where installed)"
        )
    if count == -1:
        raise AllocationError(NOT_POSITIVE_DEFINITE)
    if count == -2:
        raise AllocationError(ITERATION_CAP_REACHED)
    return u, out, count


_SPLITS: dict[tuple[int, ...], tuple[tuple[int, ...], tuple[int, ...]]] = {}


def _split(state) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(free, bound)`` index tuples of a state (cached up to ``_UNROLLED`` variables: there
    are 4^n states at most; larger ones, mostly new, would push those out of the cache)."""
    key = tuple(state)
    split = _SPLITS.get(key)
    if split is None:
        split = (
            tuple([i for i, s in enumerate(state) if s == FREE]),
            tuple([i for i, s in enumerate(state) if s != FREE]),
        )
        if len(key) <= _UNROLLED:
            _SPLITS[key] = split
    return split


def _point(H, f, lo, hi, state, arrays=()):
    """``u`` with bound variables at their bounds and the free ones optimal for the rest;
    with ``arrays`` (``H``, ``f`` as arrays), more than 4 free ones by LAPACK on the arrays."""
    free, bound = _split(state)
    if not bound:
        return solve_spd(H, f)
    k = len(free)
    if arrays and k > _UNROLLED:
        Hn, fn = arrays
        u = [0.0] * len(f)
        for j in bound:
            u[j] = hi[j] if state[j] == UPPER else lo[j]
        r = blas.dgemv(-1.0, Hn, u, 1.0, fn)  # f - H u with the free entries 0
        _, x, _ = lapack.dposv(Hn.take(free, 0).take(free, 1), r.take(free), lower=1)
        for i, xi in zip(free, x.tolist(), strict=True):
            u[i] = xi
        return u
    u = list(f)  # free entries are overwritten below
    for j in bound:
        u[j] = hi[j] if state[j] == UPPER else lo[j]
    if k == 0:
        return u
    rhs = []
    for i in free:
        Hi = H[i]
        r = f[i]
        for j in bound:
            r -= Hi[j] * u[j]
        rhs.append(r)
    # explicit small systems: building submatrices with comprehensions costs more than solving
    if k == 1:
        i = free[0]
        u[i] = rhs[0] / H[i][i]
    elif k == 2:
        i0, i1 = free
        a00, a01, a11 = H[i0][i0], H[i0][i1], H[i1][i1]
        r0, r1 = rhs
        d = a00 * a11 - a01 * a01
        u[i0] = (a11 * r0 - a01 * r1) / d
        u[i1] = (a00 * r1 - a01 * r0) / d
    elif k == 3:
        i0, i1, i2 = free
        h1, h2 = H[i1], H[i2]
        x = _ldl3(H[i0][i0], h1[i0], h1[i1], h2[i0], h2[i1], h2[i2], *rhs)
        u[i0], u[i1], u[i2] = x
    else:
        x = solve_spd([[H[i][j] for j in free] for i in free], rhs)
        for i, xi in zip(free, x, strict=True):
            u[i] = xi
    return u


def _next_state(H, f, lo, hi, tau, u, state, g=None):
    """The primal-dual active-set update of ``state`` at ``u`` (ties keep the current state);
    ``g``: the gradient ``H u - f`` where already computed."""
    new = list(state)
    for i, s in enumerate(state):
        if s == FREE:
            x = u[i]
            if x < lo[i] - tau:
                new[i] = LOWER
            elif x > hi[i] + tau:
                new[i] = UPPER
        elif s != FIXED:
            Hi = H[i]
            step = (sum(map(mul, Hi, u)) - f[i] if g is None else g[i]) / Hi[i]
            if s == LOWER:
                v = lo[i] - step
                if v > hi[i] + tau:
                    new[i] = UPPER
                elif v > lo[i] + tau:
                    new[i] = FREE
            else:
                v = hi[i] - step
                if v < lo[i] - tau:
                    new[i] = LOWER
                elif v < hi[i] - tau:
                    new[i] = FREE
    return new


def _solve_small(H, f, lo, hi, state, u0=None, arrays=()):
    """Up to 16 variables in Python: the primal-dual active-set iteration (Hintermueller, Ito &
    Kunisch, SIAM J. Optim. 13(3), 2003) on small explicit solves, faster there than the dual
    method in floats (medians on the benchmark family: about 2x at 4 variables, 1.3x at 8,
    1.1-1.2x at 12-16). Where it cycles or takes more than 10 solves (H is not an M-matrix:
    about 1 in 30,000 problems of the family at 4 variables, 4 in 100 at 8, 4-12 in 100 at 16)
    it returns None and the dual method takes over from the start.

    ``u0``: the unconstrained optimum where already computed; ``arrays``: ``(H, f)`` as arrays,
    for the gradient in one BLAS call (beyond 4 variables, cheaper than the sums in floats).
    """
    n = len(f)
    u = solve_spd(H, f) if u0 is None else u0  # the unconstrained optimum first: often inside
    for i in range(n):
        if not lo[i] < u[i] < hi[i]:
            break
    else:
        return u, [FREE] * n, 1
    # the bounds the optimum violates, and a tie tolerance from the size of its clipped value
    start = [FREE] * n
    scale = 1.0
    for i in range(n):
        x, a, b = u[i], lo[i], hi[i]
        if a == b:
            start[i] = FIXED
            x = a
        elif x < a:
            start[i] = LOWER
            x = a
        elif x > b:
            start[i] = UPPER
            x = b
        if x > scale:
            scale = x
        elif -x > scale:
            scale = -x
    if u0 is not None and not math.isfinite(sum(u)):
        return None  # the dual method reports it (data not finite)
    tau = TAU * scale
    if state is not None and len(state) == n:
        # The previous active set is the better start when it contains every bound the
        # unconstrained optimum violates (slowly varying problems); else start from those.
        # (inline, not the kernel's _start: about 1 us less at 4 variables, a fifth of a solve)
        warm = state.tolist() if isinstance(state, np.ndarray) else list(state)
        for i in range(n):
            s = start[i]
            w = warm[i]
            if s == FIXED:
                warm[i] = FIXED
            elif (
                w == FIXED or (w == LOWER and lo[i] == _NEG_INF) or (w == UPPER and hi[i] == _INF)
            ):
                warm[i] = FREE  # a warm bound that is infinite now is dropped
            if s != FREE and s != FIXED and s != warm[i]:
                break
        else:
            start = warm
    state = start
    cap = min(2 * n + 2, 10)  # past about 10 solves a cycle is likelier than an end
    seen = set()
    for it in range(1, cap + 1):  # counted as the kernel counts: set solves
        u = _point(H, f, lo, hi, state, arrays)
        g = blas.dgemv(1.0, arrays[0], u, -1.0, arrays[1]).tolist() if arrays else None
        new = _next_state(H, f, lo, hi, tau, u, state, g)
        if new == state:
            for i in range(n):  # free variables may sit outside by rounding (< tau)
                if u[i] < lo[i]:
                    u[i] = lo[i]
                elif u[i] > hi[i]:
                    u[i] = hi[i]
            return u, state, it
        key = tuple(state)
        if key in seen:
            break
        seen.add(key)
        state = new
    return None


def _solve_python(H, f, lo, hi, warm, cap):
    """:func:`kernel.solve`, step for step, in Python floats; ``M`` from LAPACK."""
    n = f.shape[0]
    fl, lol, hil = f.tolist(), lo.tolist(), hi.tolist()
    if n <= _UNROLLED:
        Hl = H.tolist()
        u0 = solve_spd(Hl, fl)
        x = None
    else:
        c_fac, x, info = lapack.dposv(H, f, lower=1)
        if info != 0:
            return None, None, -1
        u0 = x.tolist()
    outside, scale = _K["_clipped_scale"](u0, lol, hil, n)
    if not outside:
        return np.array(u0) if x is None else x, np.zeros(n, np.int8), 1
    if not math.isfinite(sum(u0)):
        return None, None, -1
    tau = TAU * scale
    if n <= _UNROLLED:
        _, Mnp, info = lapack.dposv(H, _eye(n), lower=1)
        if info != 0:
            return None, None, -1
        M = Mnp.T.tolist()  # rows of M' = columns of M, as the kernel reads them
        big = ()
    else:
        M = _Inverse(c_fac)
        big = (x, H, f, fl)  # x: u0 as dposv returned it
    # |H_ij| <= max_i H_ii for a positive definite H: the gradient's scale without n^2 work
    hmax = max(H.diagonal().tolist())
    tau_g = TAU * max(max(map(abs, fl)), hmax * scale)
    side = [FREE] * n
    no_warm = warm is None or len(warm) != n
    warm = [FREE] * n if no_warm else (warm.tolist() if hasattr(warm, "tolist") else list(warm))
    _K["_start"](u0, lol, hil, warm, side, n)
    T = [i for i in range(n) if side[i] != FREE]
    c = [hil[i] if side[i] == UPPER else lol[i] for i in T]
    count = 0
    # primal-dual phase: leave and join all at once; capped, as it may cycle
    for _ in range(kernel.PRIMAL_DUAL_STEPS):
        nu, u = _solve_set(M, u0, c, T, *big)
        count += 1
        joined = _K["_join"](side, u, lol, hil, tau, n)
        if not (_K["_leave"](side, T, len(T), nu, tau_g) or joined):
            return _finish(side, u, lol, hil, count)
        T = [i for i in range(n) if side[i] != FREE]
        c = [hil[i] if side[i] == UPPER else lol[i] for i in T]
    # drop phase: until every multiplier has its sign
    while True:
        nu, u = _solve_set(M, u0, c, T, *big)
        count += 1
        lam = [0.0] * len(T)
        k = _K["_worst"](side, T, len(T), nu, lam, tau_g)
        if k < 0:
            break
        side[T[k]] = FREE
        del T[k], c[k]
    # dual phase
    p = -1
    cap = 10 * n + 10 if cap < 0 else cap
    while True:
        if p < 0:
            p = _K["_most_violated"](side, u, lol, hil, tau, n)
            if p < 0:
                break
            T.append(p)
            if u[p] < lol[p]:
                side[p] = LOWER
                c.append(lol[p])
            else:
                side[p] = UPPER
                c.append(hil[p])
            lam.append(0.0)
        if count >= cap:
            return None, None, -2
        nu, u_end = _solve_set(M, u0, c, T, *big)
        count += 1
        step, k = _K["_sign_change"](side, T, len(T) - 1, lam, nu, tau_g)
        g_end = [_K["_signed"](side[i], g) for i, g in zip(T, nu, strict=True)]
        if k < 0:  # full step: p joins the working set
            u, lam, p = u_end, g_end, -1
        else:  # partial step: bound T[k] leaves; p is still on its way
            u = [x + step * (y - x) for x, y in zip(u, u_end, strict=True)]
            lam = [x + step * (y - x) for x, y in zip(lam, g_end, strict=True)]
            side[T[k]] = FREE
            del T[k], c[k], lam[k]
    return _finish(side, u, lol, hil, count)


def _finish(side, u, lo, hi, count):
    """``(u, state, count)``: bound variables exactly at their bounds, free ones clipped, by the
    kernel's own ending (:func:`boxqp_kernel._finish`)."""
    n = len(side)
    state = [FREE] * n
    _K["_finish"](side, u, lo, hi, state, n, count)
    return np.array(u, dtype=float), np.array(state, dtype=np.int8), count


def _eye(n: int) -> np.ndarray:
    eye = _EYE.get(n)
    if eye is None:
        eye = _EYE[n] = np.eye(n)
    return eye


class _Inverse(dict):
    """``M = H^{-1}`` from the Cholesky factor ``c_fac`` (LAPACK's), computed when first needed
    (a solve whose sets leave at most one variable free needs none of it); its columns as lists,
    each converted when first read: converting all of ``M`` costs as much as a set solve at 16
    variables."""

    def __init__(self, c_fac: np.ndarray) -> None:
        super().__init__()
        self._c_fac = c_fac
        self._M = None

    def array(self) -> np.ndarray:
        if self._M is None:
            self._M, _ = lapack.dpotrs(self._c_fac, _eye(self._c_fac.shape[0]), lower=1)
        return self._M

    def __missing__(self, i: int) -> list[float]:
        col = self[i] = self.array()[:, i].tolist()
        return col


def _solve_set(M, u0, c, T, u0np=None, H=None, f=None, fl=None):
    """``(nu, u)``: the equality solution with ``u_T = c`` (see the module doc).

    ``M``: the columns of ``H^{-1}`` (lists, or an :class:`_Inverse`). In floats for small sets;
    with ``u0np`` (an array) and ``M`` an :class:`_Inverse`, in numpy and LAPACK for larger
    ones, where Python's per-flop cost exceeds numpy's per-call cost. With ``H``, ``f`` (array)
    and ``fl`` (list) too, a set that leaves at most one variable free is solved directly
    (``u_T = c``, the free one from its row of ``H u = f``) and ``nu = (H u - f)_T`` comes from
    one BLAS call: half the cost of the ``t x t`` solve (more free variables cost more Python
    work than that saves).
    """
    t = len(T)
    if t == 0:
        return [], list(u0)
    n = len(u0)
    if H is not None and t >= n - 1:
        u = [0.0] * n
        for i, ci in zip(T, c, strict=True):
            u[i] = ci
        if t < n:  # the one free variable
            i = (set(range(n)) - set(T)).pop()
            row = H[i].tolist()
            u[i] = (fl[i] - sum(map(mul, row, u))) / row[i]
        g = blas.dgemv(1.0, H, u, -1.0, f).tolist()
        return [g[i] for i in T], u
    if u0np is not None and t > 2:
        # take, not fancy indexing: a third to a fifth of the cost at these sizes; M symmetric
        MT = M.array().take(T, 1)  # columns T of M
        rhs = [ci - u0[i] for ci, i in zip(c, T, strict=True)]
        _, nu, _ = lapack.dposv(MT.take(T, 0), rhs, lower=1)
        # u0 + M_T nu in one BLAS call (dgemv copies u0np: it is not overwritten)
        return nu.tolist(), blas.dgemv(1.0, MT, nu, 1.0, u0np).tolist()
    cols = [M[i] for i in T]
    rhs = [ci - u0[i] for ci, i in zip(c, T, strict=True)]
    if t == 1:
        nu = [rhs[0] / cols[0][T[0]]]
    else:
        nu = solve_spd([[col[j] for j in T] for col in cols], rhs)
    u = list(u0)
    for col, g in zip(cols, nu, strict=True):
        u = [x + g * y for x, y in zip(u, col, strict=True)]
    return nu, u

"""The compiled box-QP kernel: :mod:`tusk.allocation.boxqp`'s method in numba, one and many.

Optional: with numba installed (``pip install 'tusk-control[fast]'``) :data:`AVAILABLE` is True,
and after :func:`load` the functions :func:`solve` (one problem, with a :func:`workspace` the
caller holds) and :func:`solve_many` (a batch, on threads) of this module are compiled and run
the method of :mod:`tusk.allocation.boxqp` (the same steps and tolerances, so the same answers
to rounding). numba is imported by :func:`load`, not with this module, so
``import tusk.allocation`` stays numpy-only; compiled code is cached on disk (``cache=True``):
the first :func:`load` after an install compiles (20-60 s), later ones in a new process load
it (about a second). Beside the solver, the compiled path's standard form: :func:`build` (the
loops of :mod:`tusk.allocation.problem`'s numpy builder and box, which stay the reference),
used by :func:`solve_problem` (the ``box`` one-shot) and :func:`allocate_rows` (the batch's
rows). ``TUSK_NO_NUMBA=1`` switches the kernel off (the tests of the fallback use
it). Without numba these are plain Python functions, correct but slow;
:mod:`tusk.allocation.boxqp` then uses its own Python path.
"""

from __future__ import annotations

import os
import threading
from importlib.util import find_spec
from types import FunctionType

import numpy as np

FREE, LOWER, UPPER, FIXED = 0, -1, 1, 2
TAU = 1e-13  # relative tie tolerance on bounds (primal) and multipliers (dual)
PRIMAL_DUAL_STEPS = 6  # solves of the primal-dual phase before the dual method takes over

AVAILABLE = not os.environ.get("TUSK_NO_NUMBA") and find_spec("numba") is not None
# Compiled by load(), in this order (callees first); "inline": compiled into the callers.
_COMPILE = {
    "_factor": "inline",
    "_factor_solve": "inline",
    "_solve_set": "inline",
    "_signed": "inline",
    "_working_set": "inline",
    "_clipped_scale": "inline",
    "_start": "inline",
    "_join": "inline",
    "_leave": "inline",
    "_worst": "inline",
    "_most_violated": "inline",
    "_sign_change": "inline",
    "_finish": "inline",
    "_larger": "inline",
    "_smaller": "inline",
    "_rate_interval": "inline",
    "build": "inline",
    "_finite_data": "inline",
    "solve": "call",
    "_solve_inlined": "inline",
    "_many": "call",
    "solve_problem": "call",
    "_allocate_one": "inline",
    "_lane_factor": "inline",
    "_lane_factor_solve": "inline",
    "_lane_group": "inline",
    "allocate_rows": "call",
}
_loaded = False
_LOAD_LOCK = threading.Lock()


def load() -> None:
    """Import numba and compile (or load from the cache) the kernel; does nothing the second
    time. Call it before using the solve functions of this module (the box backend does so at
    construction, so a control loop never pays it on a tick).

    The kernel allocates nothing (the caller passes :func:`workspace`), so it is compiled
    without numba's reference counting (``_nrt=False``): with it, every array view and array
    argument inside costs an atomic increment and decrement, which was 60-80 % of a 4-variable
    solve (unconstrained ones 400 -> 80 ns, bounded ones 930 -> 400 ns) and a third of the
    call's dispatch. Where a numba version lacks the option, the same code is compiled with
    reference counting (slower).
    """
    global _loaded
    if _loaded:
        return
    if not AVAILABLE:
        raise ImportError("numba is not installed (pip install 'tusk-control[fast]')")
    with _LOAD_LOCK:  # threads of one batch may all ask first (allocate_batch's chunks)
        if _loaded:
            return
        import numba
        from numba.core.cpu import CPUTargetOptions

        # error_model "numpy": a division by 0 gives inf, with no test in the lanes' loops
        base = {"cache": True, "nogil": True, "error_model": "numpy"}
        if hasattr(CPUTargetOptions, "_nrt"):
            base["_nrt"] = False
        names = globals()
        names["_stack_rows"] = _stack_rows_intrinsic()
        for name, how in _COMPILE.items():
            extra = {"inline": "always"} if how == "inline" else {}
            names[name] = numba.njit(**base, **extra)(names[name])
        _loaded = True


def workspace(n: int, copies: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(work, iwork)``: the scratch arrays of one solve of ``n`` variables (held by the caller
    across solves), or with ``copies`` > 0 that many, stacked (one per thread of
    :func:`solve_many`)."""
    shape = (3 * n + 9, n + 1), (3 * n + 1,)
    if copies:
        shape = tuple((copies, *s) for s in shape)
    return np.empty(shape[0]), np.empty(shape[1], np.int64)


def build_workspace(n: int, k: int) -> tuple[np.ndarray, ...]:
    """``(H, BtQ, rows, r, flags)``: what :func:`allocate_rows` needs beside its outputs for one
    problem at a time of ``n`` variables and ``k`` wrench rows (one per thread): H (n, n), B'Q
    (n, k), rows for f, lo, hi and the held command (4, n), y - A (k,), the state and the pins
    (2, n). Separate C-contiguous arrays: the kernel indexes them faster than views."""
    return (
        np.empty((n, n)),
        np.empty((n, k)),
        np.empty((4, n)),
        np.empty(k),
        np.empty((2, n), np.int8),
    )


def one_shot_workspace(n: int, k: int) -> np.ndarray:
    """What :func:`solve_problem` needs beside its outputs, for problems of ``n`` variables and
    ``k`` wrench rows (held by the caller across calls), in one float array (one argument):
    :func:`workspace`'s ``work`` and ``iwork`` (read as int64 there), and :func:`build`'s
    B'Q (n, k), y - A (k,) and pins (n,)."""
    return np.empty((3 * n + 9) * (n + 1) + (3 * n + 1) + n * k + k + n)


def _factor(A, L, d, n):
    """LDL' of ``A[:n, :n]`` (A may be L): unit lower ``L`` below the diagonal, ``1/d`` on it,
    ``d`` in ``d``; False when ``A`` is not positive definite. No square roots, and one division
    per column, which is most of the cost at these sizes."""
    for j in range(n):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p] * d[p]
        if not s > 0.0:
            return False
        d[j] = s
        r = 1.0 / s
        for i in range(j + 1, n):
            s = A[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p] * d[p]
            L[i, j] = s * r
        L[j, j] = r
    return True


def _factor_solve(L, b, x, n):
    """``x`` with ``L D L' x = b`` for the factor of :func:`_factor` (first ``n`` entries)."""
    for i in range(n):
        s = b[i]
        for p in range(i):
            s -= L[i, p] * x[p]
        x[i] = s
    for i in range(n):
        x[i] *= L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, n):
            s -= L[p, i] * x[p]
        x[i] = s


def _solve_set(M, have, L, e, u0, c, T, t, n, Lt, dt, rhs, nu, u, H):
    """Equality solution on the working set ``T[:t]`` (values ``c``): ``nu`` and ``u``.

    ``nu = M_TT^{-1} (c_T - u0_T)`` are the gradients ``(H u - f)_T`` and
    ``u = u0 + M_{:,T} nu``; ``M = H^{-1}``, whose columns are computed from ``L`` the first
    time a bound of theirs enters (``have``): the cost grows with the bounds, not with n^3.
    Where every variable is bound (``t == n``, 40-46 % of bounded 4-variable problems at their
    end) ``u`` is the bounds and ``nu = H (u - u0)``, with no column of ``M``: 0.8-0.87x the
    time of a bounded problem. False if ``M_TT`` is not positive definite.
    """
    if t == n:
        for a in range(t):
            u[T[a]] = c[a]
        for a in range(t):
            s = 0.0
            for b in range(t):
                s += H[T[a], T[b]] * (c[b] - u0[T[b]])
            nu[a] = s
        return True
    for a in range(t):
        j = T[a]
        if not have[j]:
            e[:] = 0.0
            e[j] = 1.0
            _factor_solve(L, e, M[:, j], n)
            have[j] = 1
    for a in range(t):
        ia = T[a]
        rhs[a] = c[a] - u0[ia]
        for b in range(t):
            Lt[a, b] = M[ia, T[b]]
    if not _factor(Lt, Lt, dt, t):
        return False
    _factor_solve(Lt, rhs, nu, t)
    for i in range(n):
        s = u0[i]
        for a in range(t):
            s += M[i, T[a]] * nu[a]
        u[i] = s
    return True


def solve(H, f, lo, hi, state, u, work, iwork, cap):
    """Minimize ``1/2 u'Hu - f'u`` on ``lo <= u <= hi``; writes ``u`` and ``state``.

    ``state`` (int8, n) holds the warm start on entry (the previous state; all FREE for none)
    and the solution's state on exit; ``work``, ``iwork``: :func:`workspace`. ``cap``: equality
    solves before giving up (< 0: the default ``10 n + 10``). Returns the number of equality
    solves, or -1 when ``H`` is not positive definite, -2 at the cap (numerical trouble: ``u``
    is not to be used). See :mod:`tusk.allocation.boxqp` for the method.
    """
    n = f.shape[0]
    L = work[0:n, 0:n]
    M = work[n : 2 * n, 0:n]
    Lt = work[2 * n : 3 * n, 0:n]
    u0 = work[3 * n, 0:n]
    e = work[3 * n + 1, 0:n]
    c = work[3 * n + 2, :]
    lam = work[3 * n + 3, :]
    rhs = work[3 * n + 4, 0:n]
    nu = work[3 * n + 5, 0:n]
    u_end = work[3 * n + 6, 0:n]
    dH = work[3 * n + 7, 0:n]
    dt = work[3 * n + 8, 0:n]
    side = iwork[0:n]
    have = iwork[n : 2 * n]
    T = iwork[2 * n : 3 * n + 1]
    if not _factor(H, L, dH, n):
        return -1
    _factor_solve(L, f, u0, n)
    outside, scale = _clipped_scale(u0, lo, hi, n)
    if not outside:
        for i in range(n):
            u[i] = u0[i]
            state[i] = FREE
        return 1
    tau = TAU * scale
    # the multipliers' tolerance from the gradient's size
    hmax = 0.0
    fmax = 0.0
    for i in range(n):
        if H[i, i] > hmax:  # |H_ij| <= max_i H_ii for a positive definite H
            hmax = H[i, i]
        if abs(f[i]) > fmax:
            fmax = abs(f[i])
        have[i] = 0
    tau_g = TAU * max(fmax, hmax * scale)
    _start(u0, lo, hi, state, side, n)
    t = _working_set(side, lo, hi, T, c, n)
    count = 0
    # primal-dual phase (Hintermueller, Ito & Kunisch 2003, here on the range-space solve):
    # bounds with wrong-signed multipliers leave and violated ones join, all at once; a set that
    # does not change is optimal. Fast (a few solves at any n) but it may cycle, so it is capped
    # and the dual method below, which always ends, takes over from where it stopped.
    for _ in range(PRIMAL_DUAL_STEPS):
        if not _solve_set(M, have, L, e, u0, c, T, t, n, Lt, dt, rhs, nu, u, H):
            return -2
        count += 1
        joined = _join(side, u, lo, hi, tau, n)  # first: the bounds leaving now stay out
        if not (_leave(side, T, t, nu, tau_g) or joined):
            return _finish(side, u, lo, hi, state, n, count)
        t = _working_set(side, lo, hi, T, c, n)
    # drop phase: until every multiplier has its sign (the empty set always has)
    while True:
        if not _solve_set(M, have, L, e, u0, c, T, t, n, Lt, dt, rhs, nu, u, H):
            return -2
        count += 1
        k = _worst(side, T, t, nu, lam, tau_g)
        if k < 0:
            break
        side[T[k]] = FREE
        for a in range(k, t - 1):
            T[a] = T[a + 1]
            c[a] = c[a + 1]
        t -= 1
    # dual phase (Goldfarb-Idnani on bounds): add the most violated bound, dropping any
    # multiplier that would change sign on the way; the dual objective rises at every full step
    p = -1
    if cap < 0:
        cap = 10 * n + 10
    while True:
        if p < 0:
            p = _most_violated(side, u, lo, hi, tau, n)
            if p < 0:
                break
            T[t] = p
            if u[p] < lo[p]:
                side[p] = LOWER
                c[t] = lo[p]
            else:
                side[p] = UPPER
                c[t] = hi[p]
            lam[t] = 0.0
        if count >= cap:
            return -2
        if not _solve_set(M, have, L, e, u0, c, T, t + 1, n, Lt, dt, rhs, nu, u_end, H):
            return -2
        count += 1
        step, k = _sign_change(side, T, t, lam, nu, tau_g)
        if k < 0:  # full step: p joins the working set
            for i in range(n):
                u[i] = u_end[i]
            t += 1
            for a in range(t):
                lam[a] = _signed(side[T[a]], nu[a])
            p = -1
        else:  # partial step: bound T[k] leaves; p is still on its way
            for i in range(n):
                u[i] += step * (u_end[i] - u[i])
            for a in range(t + 1):
                lam[a] += step * (_signed(side[T[a]], nu[a]) - lam[a])
            side[T[k]] = FREE
            for a in range(k, t):
                T[a] = T[a + 1]
                c[a] = c[a + 1]
                lam[a] = lam[a + 1]
            t -= 1
    return _finish(side, u, lo, hi, state, n, count)


# solve again, compiled into allocate_rows (a call passes each array as its seven fields:
# inlined, the batch costs about 5 % less per problem)
_solve_inlined = solve


def _working_set(side, lo, hi, T, c, n):
    """The bound variables of ``side`` in ``T`` with their values in ``c``; returns their
    number."""
    t = 0
    for i in range(n):
        if side[i] != FREE:
            T[t] = i
            c[t] = hi[i] if side[i] == UPPER else lo[i]
            t += 1
    return t


def _signed(side, g):
    """The multiplier ``g`` with the sign that must be >= 0 at the optimum (0 for FIXED)."""
    return g if side == LOWER else (-g if side == UPPER else 0.0)


def _clipped_scale(u0, lo, hi, n):
    """``(outside, scale)``: whether the unconstrained optimum ``u0`` leaves the box (or a
    variable is fixed), and the largest magnitude of ``u0`` clipped into the box, at least 1
    (the scale of the primal tie tolerance)."""
    scale = 1.0
    outside = False
    for i in range(n):
        x = u0[i]
        if lo[i] == hi[i]:
            outside = True
            x = lo[i]
        elif x < lo[i]:
            outside = True
            x = lo[i]
        elif x > hi[i]:
            outside = True
            x = hi[i]
        if abs(x) > scale:
            scale = abs(x)
    return outside, scale


def _start(u0, lo, hi, warm, side, n):
    """The first working set, in ``side``: fixed variables (``lo == hi``), the bounds the
    unconstrained optimum ``u0`` violates, or instead the warm state ``warm`` (the previous
    solution's, all FREE for none) where it holds every one of those, as the previous active set
    of a slowly varying problem does; a warm bound that is infinite now is dropped."""
    use_warm = True
    for i in range(n):
        side[i] = FREE
        if lo[i] == hi[i]:
            side[i] = FIXED
        elif u0[i] < lo[i] or u0[i] > hi[i]:
            s = LOWER if u0[i] < lo[i] else UPPER
            side[i] = s
            if warm[i] != s:
                use_warm = False
    if use_warm:
        for i in range(n):
            if side[i] != FIXED:
                w = warm[i]
                if (w == LOWER and lo[i] > -np.inf) or (w == UPPER and hi[i] < np.inf):
                    side[i] = w
                else:
                    side[i] = FREE


def _join(side, u, lo, hi, tau, n):
    """The primal-dual step's joins: each free variable outside its box by more than ``tau``
    is bound at that side; True if any was."""
    changed = False
    for i in range(n):
        if side[i] == FREE:
            if u[i] < lo[i] - tau:
                side[i] = LOWER
                changed = True
            elif u[i] > hi[i] + tau:
                side[i] = UPPER
                changed = True
    return changed


def _leave(side, T, t, nu, tau_g):
    """The primal-dual step's leaves: each bound of ``T[:t]`` whose multiplier ``nu`` has the
    wrong sign (beyond ``tau_g``) is freed; True if any was."""
    changed = False
    for a in range(t):
        i = T[a]
        if _signed(side[i], nu[a]) < -tau_g:
            side[i] = FREE
            changed = True
    return changed


def _worst(side, T, t, nu, lam, tau_g):
    """The signed multipliers of ``T[:t]`` into ``lam``; the position of the most wrong-signed
    one (beyond ``tau_g``), or -1 when all have their sign."""
    worst = -tau_g
    k = -1
    for a in range(t):
        g = _signed(side[T[a]], nu[a])
        lam[a] = g
        if g < worst:
            worst = g
            k = a
    return k


def _most_violated(side, u, lo, hi, tau, n):
    """The free variable farthest outside its box (by more than ``tau``), or -1."""
    worst = tau
    p = -1
    for i in range(n):
        if side[i] == FREE:
            if lo[i] - u[i] > worst:
                worst = lo[i] - u[i]
                p = i
            elif u[i] - hi[i] > worst:
                worst = u[i] - hi[i]
                p = i
    return p


def _sign_change(side, T, t, lam, nu, tau_g):
    """The dual step toward the multipliers ``nu`` from ``lam`` (signed) on ``T[:t]``: the
    fraction at which the first multiplier reaches 0, and its position (1.0, -1: none does)."""
    step = 1.0
    k = -1
    for a in range(t):
        s = side[T[a]]
        if s == FIXED:
            continue
        g = _signed(s, nu[a])
        if g < -tau_g and lam[a] - g > 0.0:
            r = lam[a] / (lam[a] - g)
            if r < step:
                step = r
                k = a
    return step, k


def _finish(side, u, lo, hi, state, n, count):
    """The state out; bound variables exactly at their bounds, free ones clipped (rounding)."""
    for i in range(n):
        s = side[i]
        state[i] = s
        if s == LOWER or s == FIXED:
            u[i] = lo[i]
        elif s == UPPER:
            u[i] = hi[i]
        elif u[i] < lo[i]:
            u[i] = lo[i]
        elif u[i] > hi[i]:
            u[i] = hi[i]
    return count


def _many(H, f, lo, hi, u, state, work, iwork):
    """:func:`solve` for each of N problems (H (N, n, n), the rest (N, n)), each cold; returns
    the number that failed (their rows of ``state`` hold 3)."""
    N, n = f.shape
    bad = 0
    for k in range(N):
        for i in range(n):
            state[k, i] = FREE
        if solve(H[k], f[k], lo[k], hi[k], state[k], u[k], work, iwork, -1) < 0:
            bad += 1
            for i in range(n):
                state[k, i] = 3
    return bad


# The standard form, compiled: the same math as tusk.allocation.problem's numpy definitions
# (qp_terms, rate_step, rate_box and its empty-box policy), which stay the reference and the
# path without numba; tests hold the two to 1e-12. Weights come in from weight_terms, the limits
# and l0, l1 from the caller: nothing here is a constant of its own.


def _larger(a, b):
    """``np.maximum(a, b)`` of two floats (a NaN wins, as there)."""
    return a if (a > b or a != a) else b


def _smaller(a, b):
    """``np.minimum(a, b)`` of two floats (a NaN wins, as there)."""
    return a if (a < b or a != a) else b


def build(B, A, y, u_prev, u_trim, Q, l0, l1, lb, ub, rate, dt, H, f, lo, hi, BtQ, r, pin):
    """One problem's standard form into ``H`` (n, n), ``f``, ``lo``, ``hi`` (n,): the loops of
    :func:`~tusk.allocation.problem.qp_terms` (``H = B'QB + (l0 + l1) I``,
    ``f = B'Q (y - A) + l1 u_prev + l0 u_trim``), of
    :func:`~tusk.allocation.problem.rate_step` (``rate dt``, unbounded where the rate is not
    finite) and of :func:`~tusk.allocation.problem.rate_box` with its empty-box policy (the
    actuator pinned at the one point the rate allows nearest its range).

    ``Q``, from :func:`~tusk.allocation.problem.weight_terms`: (0, k) for no weights, (1, k)
    the squares of a diagonal W, (k, k) ``W'W``. ``BtQ`` (n, k), ``r`` (k,): scratch. ``pin``
    (n,) int8: 1 where the policy pinned the actuator (``recovering``). Returns how many it
    pinned.
    """
    k, n = B.shape
    nq = Q.shape[0]
    for j in range(k):
        r[j] = y[j] - A[j]
    if nq == 0:  # no weights: B'B, with no product by ones
        BtQ = B.T
    elif nq == 1:  # diagonal W: B' w2
        for i in range(n):
            for j in range(k):
                BtQ[i, j] = B[j, i] * Q[0, j]
    else:
        for i in range(n):
            for j in range(k):
                BtQ[i, j] = 0.0
            for p in range(k):
                for j in range(k):
                    BtQ[i, j] += B[p, i] * Q[p, j]
    ridge = l0 + l1
    for i in range(n):
        for c in range(i + 1):
            s = 0.0
            for j in range(k):
                s += BtQ[i, j] * B[j, c]
            H[i, c] = s
            H[c, i] = s
        H[i, i] += ridge
        s = 0.0
        for j in range(k):
            s += BtQ[i, j] * r[j]
        s += l1 * u_prev[i]
        s += l0 * u_trim[i]
        f[i] = s
    pinned = 0
    for i in range(n):
        a, b, pinned_i = _rate_interval(lb[i], ub[i], u_prev[i], rate[i], dt)
        lo[i] = a
        hi[i] = b
        pin[i] = pinned_i
        pinned += pinned_i
    return pinned


def _rate_interval(lb, ub, u_prev, rate, dt):
    """``(lo, hi, pinned)`` of one actuator: its box of one step (``rate dt``, unbounded where
    the rate is not finite) within ``[lb, ub]``, or where that is empty the one point the rate
    allows nearest its range (``pinned`` 1). Branch-free, so the lanes' loops vectorize."""
    step = rate * dt if abs(rate) < np.inf else np.inf
    a = _larger(lb, u_prev - step)
    b = _smaller(ub, u_prev + step)
    empty = a > b
    a = (u_prev - step if u_prev > ub else u_prev + step) if empty else a
    return a, (a if empty else b), (1 if empty else 0)


def _finite_data(B, A, y, u_prev, u_trim):
    """True when every entry is finite."""
    k, n = B.shape
    for j in range(k):
        if not (abs(A[j]) < np.inf and abs(y[j]) < np.inf):
            return False
        for i in range(n):
            if not abs(B[j, i]) < np.inf:
                return False
    for i in range(n):
        if not (abs(u_prev[i]) < np.inf and abs(u_trim[i]) < np.inf):
            return False
    return True


def solve_problem(B, A, y, u_prev, u_trim, Q, l0, l1, lb, ub, rate, dt, limit, out, state, ws):
    """One problem from its data to its answer, cold: :func:`build`, the size of the data
    (``unusable_data``'s test: finite, at most ``limit``), :func:`solve`; ``ws``:
    :func:`one_shot_workspace`.

    Writes ``out`` (n + 4, n): rows ``0..n-1`` H, then f, lo, hi (the standard form) and u;
    ``state``; and in ``ws``'s last n entries 1.0 where :func:`build` pinned the actuator.
    Few arguments, because numba's dispatch costs about 25 ns per array argument. Returns
    ``(count, code)``: :func:`solve`'s count, or 0 (not solved) where H or f are not finite or
    over ``limit`` or the box holds a NaN; ``code`` 2 where an actuator is pinned, else 1 where
    a variable is not free, else 0.
    """
    k, n = B.shape
    H = out[0:n]
    f = out[n]
    lo = out[n + 1]
    hi = out[n + 2]
    u = out[n + 3]
    rows, cols = 3 * n + 9, n + 1
    w = rows * cols
    work = ws[0:w].reshape((rows, cols))
    iwork = ws[w : w + 3 * n + 1].view(np.int64)
    s = w + 3 * n + 1
    BtQ = ws[s : s + n * k].reshape((n, k))
    r = ws[s + n * k : s + n * k + k]
    pin = ws[s + n * k + k : s + n * k + k + n]
    pinned = build(B, A, y, u_prev, u_trim, Q, l0, l1, lb, ub, rate, dt, H, f, lo, hi, BtQ, r, pin)
    peak = 0.0
    for i in range(n):
        for c in range(n):
            peak = _larger(abs(H[i, c]), peak)
        peak = _larger(abs(f[i]), peak)
        if lo[i] != lo[i] or hi[i] != hi[i]:
            peak = np.nan
        state[i] = FREE
    if not peak <= limit:
        return 0, 0
    count = _solve_inlined(H, f, lo, hi, state, u, work, iwork, -1)
    if pinned:
        return count, 2
    for i in range(n):
        if state[i] != FREE:
            return count, 1
    return count, 0


def allocate_rows(
    A,
    B,
    y,
    u_prev,
    u_trim,
    Q,
    l0,
    l1,
    lb,
    ub,
    rate,
    dt,
    codes,
    u,
    code,
    lower,
    upper,
    wrench,
    residual,
    work,
    iwork,
    H,
    BtQ,
    rows,
    r,
    flags,
    lanes,
):
    """``allocate_batch``'s box rows, from the data to the results, allocating nothing.

    Per problem p: the data screen (a non-finite entry of its B, A, y, u_prev or u_trim, or a
    dt not finite or negative, gives the safe command: u_prev, its non-finite entries 0, clamped
    into the box of dt = 0, status ``codes[3]``, wrench NaN), :func:`build`, :func:`solve`
    cold, the status (``codes``: optimal, saturated, recovering, fallback-nan), the active
    masks (pinned in both), the wrench ``A + B u`` and its residual. A (N, k); B (N, k, n) or
    (1, k, n) for all; y (N, k); u_prev, u_trim, lb, ub, rate (N, n) or (1, n); dt (N,) or
    (1,); the rest: :func:`workspace` and :func:`build_workspace`. Returns the number of
    problems whose solve failed (H not positive definite).

    Up to ``n`` = :data:`LANE_MAX_N` variables and ``k`` = :data:`LANE_MAX_K` wrench rows the
    problems go in groups of ``lanes`` (at most :data:`LANES`; 0: none) through the lane steps
    (:func:`_lane_group`), which hand back the few they do not finish; those, the last
    ``N % lanes`` and larger problems are solved one at a time (:func:`_allocate_one`).
    """
    N, k = A.shape
    n = u.shape[1]
    failed = 0
    nl = min(lanes, LANES) if (n <= LANE_MAX_N and k <= LANE_MAX_K) else 0
    first = last = todo = 0  # the lane group [first, last) and the problems it left
    for p in range(N):  # one loop, so that the scalar kernel is compiled in once
        if p == last and nl > 0 and p + nl <= N:
            todo = _lane_group(
                p,
                A,
                B,
                y,
                u_prev,
                u_trim,
                Q,
                l0,
                l1,
                lb,
                ub,
                rate,
                dt,
                codes,
                u,
                code,
                lower,
                upper,
                wrench,
                residual,
                nl,
            )
            first, last = p, p + nl
        if p >= last or (todo >> (p - first)) & 1:
            failed += _allocate_one(
                p,
                A,
                B,
                y,
                u_prev,
                u_trim,
                Q,
                l0,
                l1,
                lb,
                ub,
                rate,
                dt,
                codes,
                u,
                code,
                lower,
                upper,
                wrench,
                residual,
                work,
                iwork,
                H,
                BtQ,
                rows,
                r,
                flags,
            )
    return failed


def _allocate_one(
    p,
    A,
    B,
    y,
    u_prev,
    u_trim,
    Q,
    l0,
    l1,
    lb,
    ub,
    rate,
    dt,
    codes,
    u,
    code,
    lower,
    upper,
    wrench,
    residual,
    work,
    iwork,
    H,
    BtQ,
    rows,
    r,
    flags,
):
    """Problem ``p`` of :func:`allocate_rows`, alone; returns 1 if its solve failed."""
    k = A.shape[1]
    n = u.shape[1]
    f = rows[0]
    lo = rows[1]
    hi = rows[2]
    held = rows[3]
    state = flags[0]
    pin = flags[1]
    Bp = B[p if B.shape[0] > 1 else 0]
    up = u_prev[p if u_prev.shape[0] > 1 else 0]
    ut = u_trim[p if u_trim.shape[0] > 1 else 0]
    d = dt[p if dt.shape[0] > 1 else 0]
    good = abs(d) < np.inf and d >= 0.0
    if not good:
        d = 0.0
    if good:
        good = _finite_data(Bp, A[p], y[p], up, ut)
    if not good:
        for i in range(n):
            held[i] = up[i] if abs(up[i]) < np.inf else 0.0
        up = held
    il = p if lb.shape[0] > 1 else 0
    iu = p if ub.shape[0] > 1 else 0
    ir = p if rate.shape[0] > 1 else 0
    pinned = build(
        Bp, A[p], y[p], up, ut, Q, l0, l1, lb[il], ub[iu], rate[ir], d, H, f, lo, hi, BtQ, r, pin
    )
    if not good:
        for i in range(n):
            x = _smaller(_larger(up[i], lo[i]), hi[i])
            u[p, i] = x
            lower[p, i] = x <= lo[i]
            upper[p, i] = x >= hi[i]
        for j in range(k):
            wrench[p, j] = np.nan
            residual[p, j] = np.nan
        code[p] = codes[3]
        return 0
    for i in range(n):
        state[i] = FREE
    failed = 1 if _solve_inlined(H, f, lo, hi, state, u[p], work, iwork, -1) < 0 else 0
    active = False
    for i in range(n):
        s = state[i]
        active = active or s != FREE
        lower[p, i] = s == LOWER or s == FIXED
        upper[p, i] = s == UPPER or s == FIXED
    code[p] = codes[2] if pinned else (codes[1] if active else codes[0])
    for j in range(k):
        s = 0.0
        for i in range(n):
            s += Bp[j, i] * u[p, i]
        s += A[p, j]
        wrench[p, j] = s
        residual[p, j] = y[p, j] - s
    return failed


# The lane steps: allocate_rows's problems LANES at a time, each scratch row holding one
# quantity of LANES problems (the problem innermost), so that every loop over the lanes is a
# few vector instructions. They are a second form of the steps above, for speed alone: the
# same build (the same sums in the same order, and _rate_interval), the same unconstrained
# solve (the LDL' of _factor, operation for operation, so unbounded problems get the very
# same u), the same first set (_start's, cold) and the same primal-dual rule with TAU and
# PRIMAL_DUAL_STEPS (_join, _leave: violated free variables join, bounds whose multiplier
# (H u - f) has the wrong sign leave, a set that repeats is optimal), the end of _finish. The
# set's solve differs: the masked system (bound variables an identity row and their value, the
# free ones H_FF), factored without pivoting, where the kernel uses columns of H^-1; the
# answers agree to rounding. Lanes the steps do not finish (a set still changing after
# PRIMAL_DUAL_STEPS solves, a pivot not positive and finite, a NaN or an infinite fixed value
# in the box) and lanes holding non-finite data (whose safe command it gives) go to the scalar
# kernel.
#
# Two things make LLVM vectorize the lane loops: the scratch rows are arrays on the stack
# (_stack_rows), which it knows overlap nothing else, and the loops run to a lane count read
# at run time (`nl`), which it cannot unroll into scalar code first (numba leaves LLVM's SLP
# vectorizer, which would vectorize the unrolled code, off).
LANES = 16  # problems per group (two AVX-512 registers of doubles): the loops' overhead shared
LANE_MAX_N = 8  # the lane steps take problems of up to this many variables
LANE_MAX_K = 8  # and of up to this many wrench rows
# the scratch rows of a quantity per variable, per wrench row, per pair (constants in compiled
# code, as _stack_rows needs)
_ROWS_N = LANE_MAX_N
_ROWS_K = LANE_MAX_K
_ROWS_NN = LANE_MAX_N * LANE_MAX_N
_ROWS_NK = LANE_MAX_N * LANE_MAX_K
_ROWS_ONE = 12


def _stack_rows(rows):
    """A (rows, LANES) float scratch array. Compiled (:func:`load`), an array on the stack of
    the calling function, made at its entry: no allocation, and LLVM knows it aliases nothing
    (``rows`` must be a constant)."""
    return np.empty((rows, LANES))


def _stack_rows_intrinsic():
    """:func:`_stack_rows` for compiled code (numba imported)."""
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    array = types.Array(types.float64, 2, "C")

    @intrinsic
    def stack_rows(typingctx, rows):
        if not isinstance(rows, types.IntegerLiteral):
            return None
        count = rows.literal_value

        def codegen(context, builder, signature, args):
            ptr = cgutils.alloca_once(
                builder, context.get_data_type(types.float64), size=count * LANES
            )
            ptr.align = 64
            ary = make_array(array)(context, builder)
            intp = context.get_value_type(types.intp)
            populate_array(
                ary,
                data=ptr,
                shape=[intp(count), intp(LANES)],
                strides=[intp(8 * LANES), intp(8)],
                itemsize=intp(8),
                meminfo=None,
            )
            return ary._getvalue()

        return array(rows), codegen

    return stack_rows


def _lane_factor(K, L, d, one, ok, acc, n, nl):
    """:func:`_factor` on lanes: the LDL' of the rows ``i n + j`` (j <= i) of ``K`` into ``L``
    (may be ``K``), the same operations in the same order; ``one[ok]`` is set to 0 in lanes
    whose pivot is not positive and finite."""
    for j in range(n):
        jj = j * n + j
        for ln in range(nl):
            one[acc, ln] = K[jj, ln]
        for p in range(j):
            jp = j * n + p
            for ln in range(nl):
                one[acc, ln] -= L[jp, ln] * L[jp, ln] * d[p, ln]
        for ln in range(nl):
            s = one[acc, ln]
            one[ok, ln] = one[ok, ln] if (s > 0.0 and s < np.inf) else 0.0
            d[j, ln] = s
            L[jj, ln] = 1.0 / s
        for i in range(j + 1, n):
            for ln in range(nl):
                one[acc, ln] = K[i * n + j, ln]
            for p in range(j):
                ip = i * n + p
                jp = j * n + p
                for ln in range(nl):
                    one[acc, ln] -= L[ip, ln] * L[jp, ln] * d[p, ln]
            for ln in range(nl):
                L[i * n + j, ln] = one[acc, ln] * L[jj, ln]


def _lane_factor_solve(L, b, x, n, nl):
    """:func:`_factor_solve` on lanes (the same operations in the same order)."""
    for i in range(n):
        for ln in range(nl):
            x[i, ln] = b[i, ln]
        for p in range(i):
            for ln in range(nl):
                x[i, ln] -= L[i * n + p, ln] * x[p, ln]
    for i in range(n):
        for ln in range(nl):
            x[i, ln] *= L[i * n + i, ln]
    for i in range(n - 1, -1, -1):
        for p in range(i + 1, n):
            for ln in range(nl):
                x[i, ln] -= L[p * n + i, ln] * x[p, ln]


def _lane_group(
    p0,
    A,
    B,
    y,
    u_prev,
    u_trim,
    Q,
    l0,
    l1,
    lb,
    ub,
    rate,
    dt,
    codes,
    u,
    code,
    lower,
    upper,
    wrench,
    residual,
    nl,
):
    """Problems ``p0 .. p0 + nl - 1`` (``nl`` <= LANES) of :func:`allocate_rows` on lanes:
    writes the results of those it finishes; returns the others as a bit mask (bit ln: problem
    ``p0 + ln``)."""
    k = A.shape[1]
    n = u.shape[1]
    nq = Q.shape[0]
    Bl = _stack_rows(_ROWS_NK)  # B, row j n + i
    BQ = _stack_rows(_ROWS_NK)  # B'Q, row i k + j
    H = _stack_rows(_ROWS_NN)  # row i n + j
    L = _stack_rows(_ROWS_NN)  # the set's factor
    Al = _stack_rows(_ROWS_K)
    yl = _stack_rows(_ROWS_K)
    r = _stack_rows(_ROWS_K)  # y - A
    wr = _stack_rows(_ROWS_K)  # the wrench
    up = _stack_rows(_ROWS_N)
    ut = _stack_rows(_ROWS_N)
    lbl = _stack_rows(_ROWS_N)
    ubl = _stack_rows(_ROWS_N)
    ratel = _stack_rows(_ROWS_N)
    f = _stack_rows(_ROWS_N)
    lo = _stack_rows(_ROWS_N)
    hi = _stack_rows(_ROWS_N)
    u0 = _stack_rows(_ROWS_N)
    ul = _stack_rows(_ROWS_N)
    side = _stack_rows(_ROWS_N)
    new = _stack_rows(_ROWS_N)
    c = _stack_rows(_ROWS_N)
    rhs = _stack_rows(_ROWS_N)
    x = _stack_rows(_ROWS_N)
    d = _stack_rows(_ROWS_N)
    one = _stack_rows(_ROWS_ONE)  # one row each:
    DT, ACC, OK, PINNED, SCALE, LIVE = 0, 1, 2, 3, 4, 5
    TAU_, TAU_G, CHANGED, ENDS, TODO = 6, 7, 8, 9, 10
    for ln in range(LANES):  # the data in, the problem innermost
        if ln >= nl:
            break
        p = p0 + ln
        b = p if B.shape[0] > 1 else 0
        iu = p if u_prev.shape[0] > 1 else 0
        it = p if u_trim.shape[0] > 1 else 0
        il = p if lb.shape[0] > 1 else 0
        ih = p if ub.shape[0] > 1 else 0
        ir = p if rate.shape[0] > 1 else 0
        for j in range(k):
            Al[j, ln] = A[p, j]
            yl[j, ln] = y[p, j]
            for i in range(n):
                Bl[j * n + i, ln] = B[b, j, i]
        for i in range(n):
            up[i, ln] = u_prev[iu, i]
            ut[i, ln] = u_trim[it, i]
            lbl[i, ln] = lb[il, i]
            ubl[i, ln] = ub[ih, i]
            ratel[i, ln] = rate[ir, i]
        one[DT, ln] = dt[p if dt.shape[0] > 1 else 0]
    # the screen: x - x is 0 for a finite x and NaN otherwise; a lane with bad data goes to
    # the scalar kernel (whose screen gives its safe command), the others stay on the lanes
    for ln in range(nl):
        t = one[DT, ln]
        one[ACC, ln] = 0.0 if (abs(t) < np.inf and t >= 0.0) else np.nan
    for j in range(k):
        for ln in range(nl):
            one[ACC, ln] += (Al[j, ln] - Al[j, ln]) + (yl[j, ln] - yl[j, ln])
        for i in range(n):
            for ln in range(nl):
                one[ACC, ln] += Bl[j * n + i, ln] - Bl[j * n + i, ln]
    for i in range(n):
        for ln in range(nl):
            one[ACC, ln] += (up[i, ln] - up[i, ln]) + (ut[i, ln] - ut[i, ln])
    for ln in range(nl):
        one[OK, ln] = 1.0 if one[ACC, ln] == 0.0 else 0.0
        one[PINNED, ln] = 0.0
    # build: the sums of build, in its order
    for j in range(k):
        for ln in range(nl):
            r[j, ln] = yl[j, ln] - Al[j, ln]
    for i in range(n):
        for j in range(k):
            bq = i * k + j
            if nq == 0:
                for ln in range(nl):
                    BQ[bq, ln] = Bl[j * n + i, ln]
            elif nq == 1:
                q = Q[0, j]
                for ln in range(nl):
                    BQ[bq, ln] = Bl[j * n + i, ln] * q
            else:
                for ln in range(nl):
                    BQ[bq, ln] = 0.0
                for p in range(k):
                    q = Q[p, j]
                    for ln in range(nl):
                        BQ[bq, ln] += Bl[p * n + i, ln] * q
    ridge = l0 + l1
    for i in range(n):
        for cc in range(i + 1):
            h = i * n + cc
            for ln in range(nl):
                one[ACC, ln] = 0.0
            for j in range(k):
                for ln in range(nl):
                    one[ACC, ln] += BQ[i * k + j, ln] * Bl[j * n + cc, ln]
            for ln in range(nl):
                H[h, ln] = one[ACC, ln]
                H[cc * n + i, ln] = one[ACC, ln]
        for ln in range(nl):
            H[i * n + i, ln] += ridge
            one[ACC, ln] = 0.0
        for j in range(k):
            for ln in range(nl):
                one[ACC, ln] += BQ[i * k + j, ln] * r[j, ln]
        for ln in range(nl):
            s = one[ACC, ln]
            s += l1 * up[i, ln]
            s += l0 * ut[i, ln]
            f[i, ln] = s
    for i in range(n):
        for ln in range(nl):
            a, b, pin = _rate_interval(
                lbl[i, ln], ubl[i, ln], up[i, ln], ratel[i, ln], one[DT, ln]
            )
            lo[i, ln] = a
            hi[i, ln] = b
            one[PINNED, ln] += pin
            usable = a == a and b == b and (a != b or abs(a) < np.inf)
            one[OK, ln] = one[OK, ln] if usable else 0.0
    # the unconstrained optimum, as solve's
    _lane_factor(H, L, d, one, OK, ACC, n, nl)
    _lane_factor_solve(L, f, u0, n, nl)
    # solve's first steps: _clipped_scale, the tolerances, _start (cold)
    for ln in range(nl):
        one[SCALE, ln] = 1.0
        one[LIVE, ln] = 0.0
        one[TAU_G, ln] = 0.0  # the largest H_ii here, and the largest |f_i| in ACC
        one[ACC, ln] = 0.0
    for i in range(n):
        for ln in range(nl):
            v = u0[i, ln]
            a = lo[i, ln]
            b = hi[i, ln]
            fixed = a == b
            below = v < a
            above = v > b
            v = a if (fixed or below) else (b if above else v)
            one[SCALE, ln] = abs(v) if abs(v) > one[SCALE, ln] else one[SCALE, ln]
            one[LIVE, ln] = 1.0 if (fixed or below or above) else one[LIVE, ln]
            side[i, ln] = FIXED if fixed else (LOWER if below else (UPPER if above else FREE))
            ul[i, ln] = u0[i, ln]
            hii = H[i * n + i, ln]
            one[TAU_G, ln] = hii if hii > one[TAU_G, ln] else one[TAU_G, ln]
            fi = abs(f[i, ln])
            one[ACC, ln] = fi if fi > one[ACC, ln] else one[ACC, ln]
    for ln in range(nl):
        scale = one[SCALE, ln]
        one[TAU_, ln] = TAU * scale
        one[TAU_G, ln] = TAU * max(one[ACC, ln], one[TAU_G, ln] * scale)
        good = one[OK, ln] != 0.0
        one[TODO, ln] = 0.0 if good else 1.0
        one[LIVE, ln] = one[LIVE, ln] if good else 0.0
    # the primal-dual phase on every lane at once, until each lane's set repeats
    for _ in range(PRIMAL_DUAL_STEPS):
        live = 0
        for ln in range(nl):
            live += one[LIVE, ln] != 0.0
        if live == 0:
            break
        for i in range(n):
            for ln in range(nl):
                s = side[i, ln]
                v = hi[i, ln] if s == UPPER else lo[i, ln]
                c[i, ln] = 0.0 if s == FREE else v
        for i in range(n):
            for j in range(i + 1):
                e = 1.0 if i == j else 0.0
                for ln in range(nl):
                    bound = side[i, ln] != FREE or side[j, ln] != FREE
                    L[i * n + j, ln] = e if bound else H[i * n + j, ln]
            for ln in range(nl):
                rhs[i, ln] = f[i, ln]
            for j in range(n):
                for ln in range(nl):
                    rhs[i, ln] -= H[i * n + j, ln] * c[j, ln]
            for ln in range(nl):
                rhs[i, ln] = c[i, ln] if side[i, ln] != FREE else rhs[i, ln]
        for ln in range(nl):
            one[OK, ln] = 1.0
            one[CHANGED, ln] = 0.0
        _lane_factor(L, L, d, one, OK, ACC, n, nl)
        _lane_factor_solve(L, rhs, x, n, nl)
        for i in range(n):  # _join and _leave: on (H u - f) of the bound variables
            for ln in range(nl):
                one[ACC, ln] = -f[i, ln]
            for j in range(n):
                for ln in range(nl):
                    one[ACC, ln] += H[i * n + j, ln] * x[j, ln]
            for ln in range(nl):
                s = side[i, ln]
                v = x[i, ln]
                free = s == FREE
                join_lo = free and v < lo[i, ln] - one[TAU_, ln]
                join_hi = free and v > hi[i, ln] + one[TAU_, ln]
                g = one[ACC, ln]
                signed = g if s == LOWER else (-g if s == UPPER else 0.0)
                leave = signed < -one[TAU_G, ln]
                new[i, ln] = LOWER if join_lo else (UPPER if join_hi else (FREE if leave else s))
                one[CHANGED, ln] += 1.0 if (join_lo or join_hi or leave) else 0.0
        for ln in range(nl):
            was = one[LIVE, ln] != 0.0
            failed = was and one[OK, ln] == 0.0
            changed = one[CHANGED, ln] != 0.0
            one[TODO, ln] = 1.0 if failed else one[TODO, ln]
            one[LIVE, ln] = 1.0 if (was and not failed and changed) else 0.0
            # the lanes ending now keep this solve's u; the ones going on take the next set
            one[ENDS, ln] = 1.0 if (was and not failed and not changed) else 0.0
        for i in range(n):
            for ln in range(nl):
                ul[i, ln] = x[i, ln] if one[ENDS, ln] != 0.0 else ul[i, ln]
                side[i, ln] = new[i, ln] if one[LIVE, ln] != 0.0 else side[i, ln]
    # _finish, the wrench, and the rows out
    for i in range(n):
        for ln in range(nl):
            s = side[i, ln]
            v = ul[i, ln]
            a = lo[i, ln]
            b = hi[i, ln]
            v = a if v < a else (b if v > b else v)
            ul[i, ln] = a if (s == LOWER or s == FIXED) else (b if s == UPPER else v)
    for j in range(k):
        for ln in range(nl):
            one[ACC, ln] = 0.0
        for i in range(n):
            for ln in range(nl):
                one[ACC, ln] += Bl[j * n + i, ln] * ul[i, ln]
        for ln in range(nl):
            wr[j, ln] = one[ACC, ln] + Al[j, ln]
    todo = 0
    for ln in range(LANES):
        if ln >= nl:
            break
        if one[TODO, ln] != 0.0 or one[LIVE, ln] != 0.0:  # failed, or still changing
            todo |= 1 << ln
            continue
        p = p0 + ln
        active = False
        for i in range(n):
            s = side[i, ln]
            active = active or s != FREE
            u[p, i] = ul[i, ln]
            lower[p, i] = s == LOWER or s == FIXED
            upper[p, i] = s == UPPER or s == FIXED
        code[p] = codes[2] if one[PINNED, ln] != 0.0 else (codes[1] if active else codes[0])
        for j in range(k):
            wrench[p, j] = wr[j, ln]
            residual[p, j] = yl[j, ln] - wr[j, ln]
    return todo


def solve_many(H, f, lo, hi, u, state, threads: int | None = None) -> int:
    """:func:`solve` for each of N problems, each cold, on ``threads`` threads (default: one
    per CPU, for batches of at least 4096); writes ``u`` and ``state`` (N, n).

    The kernel holds no Python lock (``nogil``), so contiguous slices of the problems run in
    parallel. Returns the number of problems that failed (-1 or -2 from :func:`solve`); their
    rows of ``state`` hold 3.
    """
    N, n = f.shape
    if threads is None:
        threads = (os.cpu_count() or 1) if N >= 4096 else 1
    threads = max(1, min(threads, N))
    work, iwork = workspace(n, threads)
    if threads == 1:
        return _many(H, f, lo, hi, u, state, work[0], iwork[0])
    from concurrent.futures import ThreadPoolExecutor

    edges = np.linspace(0, N, threads + 1).astype(int)
    parts = [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    with ThreadPoolExecutor(threads) as pool:
        runs = [
            pool.submit(_many, H[s], f[s], lo[s], hi[s], u[s], state[s], work[t], iwork[t])
            for t, s in enumerate(parts)
        ]
        return sum(r.result() for r in runs)


def _plain_python() -> dict:
    """The kernel's functions as plain Python calling each other, whatever :func:`load` has
    compiled since: the Python path (:mod:`tusk.allocation.boxqp`) runs the steps they define
    on lists through these, so each step has one definition."""
    names = dict(globals())
    for name in _COMPILE:
        fn = names[name]
        names[name] = FunctionType(fn.__code__, names, name, fn.__defaults__)
    return {name: names[name] for name in _COMPILE}


PYTHON = _plain_python()

"""Exact solver for small box-constrained QPs, in plain Python floats.

Solves ``min 1/2 u'Hu - f'u`` subject to ``lo <= u <= hi`` for a symmetric positive definite
``H`` of a few variables (tusk: 4). For such sizes numpy's per-call overhead (about 1 us per
operation) dominates the arithmetic, so the work here is unrolled float code on lists.

Method: a primal-dual active-set iteration (Hintermueller, Ito & Kunisch, SIAM J. Optim. 13(3),
2003; the semismooth Newton method for the KKT system ``u = clip(u - D g, lo, hi)`` with
``g = Hu - f`` and ``D = diag(1/H_ii)``). Each iteration fixes the active variables at their bounds
and solves the free ones exactly (an unrolled LDL' factorization of ``H_FF``). When the active set
repeats, the KKT conditions hold: free variables are within their bounds and the gradient of each
bound variable points out of the box. The unconstrained optimum comes first (done if it is in
the box); the iteration then starts from the bounds it violates, or from the caller's warm-start
state (the previous solution's active set) when that contains all of them, as it does for the
slowly varying problems of a control loop. Because it can cycle on
matrices that are not M-matrices, a repeated state or an iteration cap switches to enumerating
all ``3^n`` active sets with the same KKT test, so the result is always the exact optimum of the
strictly convex problem, to rounding, and deterministic.

States: ``FREE = 0``, ``LOWER = -1``, ``UPPER = 1``, ``FIXED = 2`` (``lo == hi``).
"""

from __future__ import annotations

from itertools import product
from operator import mul

FREE, LOWER, UPPER, FIXED = 0, -1, 1, 2
_TAU = 1e-13  # relative tie tolerance on bounds: exact solves land within rounding of this


def solve_spd(M: list[list[float]], b: list[float]) -> list[float]:
    """Solve ``M x = b`` for a small symmetric positive definite ``M`` (LDL', no pivoting)."""
    k = len(b)
    if k == 4:
        return _solve4(M, b)
    if k == 3:
        return _solve3(M, b)
    if k == 2:
        (a00, a01), (a10, a11) = M
        d = a00 * a11 - a01 * a10
        return [(a11 * b[0] - a01 * b[1]) / d, (a00 * b[1] - a10 * b[0]) / d]
    if k == 1:
        return [b[0] / M[0][0]]
    if k == 0:
        return []
    return _solve_general(M, b)


def _solve3(M, b):
    (a00, _, _), (a10, a11, _), (a20, a21, a22) = M
    return _ldl3(a00, a10, a11, a20, a21, a22, b[0], b[1], b[2])


def _ldl3(a00, a10, a11, a20, a21, a22, y0, y1, y2):
    """``x`` of the 3x3 SPD system given by its lower triangle (LDL', unrolled)."""
    l10 = a10 / a00
    l20 = a20 / a00
    d1 = a11 - l10 * a10
    t21 = a21 - l20 * a10
    l21 = t21 / d1
    d2 = a22 - l20 * a20 - l21 * t21
    y1 -= l10 * y0
    y2 -= l20 * y0 + l21 * y1
    x2 = y2 / d2
    x1 = y1 / d1 - l21 * x2
    x0 = y0 / a00 - l10 * x1 - l20 * x2
    return [x0, x1, x2]


def _solve4(M, b):
    (a00, _, _, _), (a10, a11, _, _), (a20, a21, a22, _), (a30, a31, a32, a33) = M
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
    y0, y1, y2, y3 = b
    y1 -= l10 * y0
    y2 -= l20 * y0 + l21 * y1
    y3 -= l30 * y0 + l31 * y1 + l32 * y2
    x3 = y3 / d3
    x2 = y2 / d2 - l32 * x3
    x1 = y1 / d1 - l21 * x2 - l31 * x3
    x0 = y0 / a00 - l10 * x1 - l20 * x2 - l30 * x3
    return [x0, x1, x2, x3]


def _solve_general(M, b):
    k = len(b)
    L = [[0.0] * k for _ in range(k)]
    d = [0.0] * k
    for j in range(k):
        Lj = L[j]
        d[j] = M[j][j] - sum(Lj[p] * Lj[p] * d[p] for p in range(j))
        for i in range(j + 1, k):
            Li = L[i]
            Li[j] = (M[i][j] - sum(Li[p] * Lj[p] * d[p] for p in range(j))) / d[j]
    y = list(b)
    for i in range(k):
        y[i] -= sum(L[i][p] * y[p] for p in range(i))
    x = [y[i] / d[i] for i in range(k)]
    for i in range(k - 1, -1, -1):
        x[i] -= sum(L[p][i] * x[p] for p in range(i + 1, k))
    return x


_SPLITS: dict[tuple[int, ...], tuple[tuple[int, ...], tuple[int, ...]]] = {}


def _split(state) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """``(free, bound)`` index tuples of a state (cached: there are 4^n states at most)."""
    key = tuple(state)
    split = _SPLITS.get(key)
    if split is None:
        split = (
            tuple(i for i, s in enumerate(state) if s == FREE),
            tuple(i for i, s in enumerate(state) if s != FREE),
        )
        if len(_SPLITS) < 4096:
            _SPLITS[key] = split
    return split


def _point(H, f, lo, hi, state):
    """``u`` with bound variables at their bounds and the free ones optimal for the rest."""
    free, bound = _split(state)
    if not bound:
        return solve_spd(H, f)
    u = list(f)  # free entries are overwritten below
    for j in bound:
        u[j] = hi[j] if state[j] == UPPER else lo[j]
    k = len(free)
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


def _next_state(H, f, lo, hi, tau, u, state):
    """The primal-dual active-set update of ``state`` at ``u`` (ties keep the current state)."""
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
            step = (sum(map(mul, Hi, u)) - f[i]) / Hi[i]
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


def _violation(H, f, lo, hi, tau, u, state) -> float:
    """How far ``(u, state)`` is from KKT, in [deg] (0 when every condition holds within tau)."""
    worst = 0.0
    for i, s in enumerate(state):
        if s == FREE:
            e = max(lo[i] - u[i], u[i] - hi[i])
        elif s == FIXED:
            continue
        else:
            Hi = H[i]
            step = (sum(map(mul, Hi, u)) - f[i]) / Hi[i]
            e = -step if s == LOWER else step
        if e - tau > worst:
            worst = e - tau
    return worst


def solve_box_qp(
    H: list[list[float]],
    f: list[float],
    lo: list[float],
    hi: list[float],
    state: list[int] | None = None,
    *,
    max_iter: int | None = None,
) -> tuple[list[float], list[int], int]:
    """Exact minimizer of ``1/2 u'Hu - f'u`` on ``lo <= u <= hi``.

    Parameters
    ----------
    H : symmetric positive definite (n, n), as nested lists of floats.
    f, lo, hi : (n,) lists; bounds may be infinite, ``lo <= hi``.
    state : warm start, the ``state`` returned by a previous call (or None).
    max_iter : active-set iterations after the first solve, before enumeration (default
        ``2 n + 2``).

    Returns
    -------
    u : the optimum, with bound variables exactly at their bounds.
    state : per variable FREE, LOWER, UPPER or FIXED.
    iterations : reduced solves done (enumeration counts each candidate).
    """
    n = len(f)
    u = solve_spd(H, f)  # the unconstrained optimum first: often inside, and it guides the rest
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
    tau = _TAU * scale
    if state and len(state) == n:
        # The previous active set is the better start when it contains every bound the
        # unconstrained optimum violates (slowly varying problems); else start from those.
        warm = list(state)
        for i in range(n):
            s = start[i]
            if s == FIXED:
                warm[i] = FIXED
            elif warm[i] == FIXED:
                warm[i] = FREE
            if s != FREE and s != FIXED and s != warm[i]:
                break
        else:
            start = warm
    state = start
    cap = 2 * n + 2 if max_iter is None else max_iter
    seen = set()
    for it in range(2, cap + 2):
        u = _point(H, f, lo, hi, state)
        new = _next_state(H, f, lo, hi, tau, u, state)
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
    u, state, count = _enumerate(H, f, lo, hi, tau)
    return u, state, cap + 1 + count


def _enumerate(H, f, lo, hi, tau):
    """Try every active set (fewest bounds first); return the KKT point (least violation)."""
    n = len(f)
    choices = []
    for i in range(n):
        if lo[i] == hi[i]:
            choices.append((FIXED,))
        else:
            options = [FREE]
            if lo[i] > -1e300:
                options.append(LOWER)
            if hi[i] < 1e300:
                options.append(UPPER)
            choices.append(tuple(options))
    candidates = sorted(product(*choices), key=lambda s: sum(x in (LOWER, UPPER) for x in s))
    best = None
    count = 0
    for cand in candidates:
        count += 1
        state = list(cand)
        u = _point(H, f, lo, hi, state)
        v = _violation(H, f, lo, hi, tau, u, state)
        if best is None or v < best[0]:
            best = (v, u, state)
        if v <= 0.0:
            break
    _, u, state = best
    return _clip(u, lo, hi), state, count


def _clip(u, lo, hi):
    out = list(u)
    for i in range(len(u)):
        x = u[i]
        if x < lo[i]:
            out[i] = lo[i]
        elif x > hi[i]:
            out[i] = hi[i]
    return out

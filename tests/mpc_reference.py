"""An independent dense build of the MPC allocation QP, for the MPC tests and benchmark.

Written apart from :mod:`tusk.allocation.mpc`: the servo is simulated step by step on affine
expressions (a coefficient matrix over the plan plus a constant), the cost and every
constraint are summed row by row, and the QP goes to qpsolvers (DAQP or quadprog). It covers
ticks whose length equals the MPC grid step, so the delay line is the list of commands sent.
"""

from __future__ import annotations

import math

import numpy as np


def reference_plan(
    *,
    A,
    B,
    targets,
    x0,
    sent,
    u_prev,
    u_trim,
    lb,
    ub,
    rate_dps,
    dt_s,
    delay_s,
    lag_s,
    servo_rate_dps,
    w2,
    w_rate,
    w_trim,
    w_terminal=0.0,
    solver="daqp",
):
    """The optimal plan (N, n) of the horizon QP.

    ``sent`` is the list of commands sent before now, oldest first, one per grid step (the last
    is ``u_prev``); ``targets`` (N, k); ``w2`` the squared wrench weights (k,).
    """
    from qpsolvers import solve_qp

    N, n = len(targets), len(x0)
    nz = N * n
    a = math.exp(-dt_s / lag_s) if lag_s > 0 else 0.0
    D = int(math.floor(delay_s / dt_s + 1e-9))
    phi = delay_s / dt_s - D
    phi = 0.0 if phi < 1e-9 else phi

    def command(j):
        """Affine expression (coef (n, nz), const (n,)) of the command of cell j."""
        if j >= 0:
            coef = np.zeros((n, nz))
            coef[:, j * n : (j + 1) * n] = np.eye(n)
            return coef, np.zeros(n)
        return np.zeros((n, nz)), np.asarray(sent[j], dtype=float)  # sent[-1] is u_prev

    xs = [(np.zeros((n, nz)), np.asarray(x0, dtype=float))]
    moves = []
    for k in range(N):
        c1, k1 = command(k - D)
        c2, k2 = command(k - D - 1)
        vc, vk = (1 - phi) * c1 + phi * c2, (1 - phi) * k1 + phi * k2
        xc, xk = xs[-1]
        moves.append(((1 - a) * (vc - xc), (1 - a) * (vk - xk), k - D >= 0))
        xs.append((a * xc + (1 - a) * vc, a * xk + (1 - a) * vk))

    P = np.zeros((nz, nz))
    q = np.zeros(nz)
    Q = np.diag(w2)
    for k in range(1, N + 1):
        wk = 1.0 + (w_terminal if k == N else 0.0)
        xc, xk = xs[k]
        Ec = B @ xc  # wrench error = targets - A - B xk - B xc z
        e0 = np.asarray(targets[k - 1]) - A - B @ xk
        P += wk * Ec.T @ Q @ Ec
        q -= wk * Ec.T @ Q @ e0
    for j in range(N):
        Sj = np.zeros((n, nz))
        Sj[:, j * n : (j + 1) * n] = np.eye(n)
        P += w_trim * Sj.T @ Sj
        q -= w_trim * Sj.T @ np.asarray(u_trim)
        if j == 0:
            P += w_rate * Sj.T @ Sj
            q -= w_rate * Sj.T @ np.asarray(u_prev)
        else:
            Dj = Sj.copy()
            Dj[:, (j - 1) * n : j * n] = -np.eye(n)
            P += w_rate * Dj.T @ Dj

    lo = np.full(nz, float(lb))
    hi = np.full(nz, float(ub))
    lo[:n] = np.maximum(lb, np.asarray(u_prev) - rate_dps * dt_s)
    hi[:n] = np.minimum(ub, np.asarray(u_prev) + rate_dps * dt_s)
    G, h = [], []
    for j in range(1, N):
        Dj = np.zeros((n, nz))
        Dj[:, j * n : (j + 1) * n] = np.eye(n)
        Dj[:, (j - 1) * n : j * n] = -np.eye(n)
        G += [Dj, -Dj]
        h += [np.full(n, rate_dps * dt_s)] * 2
    if math.isfinite(servo_rate_dps):
        R = servo_rate_dps * dt_s
        hold = np.tile(np.clip(u_prev, lo[:n], hi[:n]), N)
        for mc, mk, planned in moves:
            if not planned:
                continue
            at_hold = mc @ hold + mk
            G += [mc, -mc]
            h += [np.maximum(R, at_hold + 1e-9) - mk, np.maximum(R, -at_hold + 1e-9) + mk]
    P = 0.5 * (P + P.T)
    z = solve_qp(
        P,
        q,
        np.vstack(G) if G else None,
        np.concatenate(h) if h else None,
        lb=lo,
        ub=hi,
        solver=solver,
    )
    if z is None:
        raise RuntimeError(f"{solver}: no solution")
    return z.reshape(N, n)

"""Allocation problems with known answers, for the allocation tests.

Each function returns ``(problem, u_expected)``; the expected answers follow from the problem's
structure, not from any solver:

- a diagonal ``H`` makes the box problem separable, so its optimum is the clipped unconstrained
  optimum (computed in closed form here);
- ``y_des = A + B u0`` with ``u_prev = u_trim = u0`` makes ``u0`` the unconstrained optimum
  whatever the conditioning of ``B``;
- for ``H = c I`` and one row ``a'u <= b`` the optimum is the projection onto a half-space.
"""

from __future__ import annotations

import numpy as np

from tusk.allocation import AllocationProblem

K, N = 6, 4


def diagonal_problem(*, saturate: bool, seed: int = 0):
    """``B = [diag(d); 0]``: the box optimum is ``clip((d y + l1 u_prev) / (d^2 + l0 + l1))``."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 2.0, N)
    B = np.vstack([np.diag(d), np.zeros((K - N, N))])
    A = rng.normal(size=K)
    target = rng.uniform(-40, 40, N) if saturate else rng.uniform(-10, 10, N)
    y_des = A + B @ target
    u_prev = rng.uniform(-5, 5, N)
    l0, l1 = 1e-3, 1e-2
    free = (d * d * target + l1 * u_prev) / (d * d + l0 + l1)
    problem = AllocationProblem(
        A=A, B=B, y_des=y_des, u_prev=u_prev, l0=l0, l1=l1, lb=-25.0, ub=25.0
    )
    return problem, np.clip(free, -25.0, 25.0)


def recovering_problem():
    """``u_prev`` outside the limits by more than a rate step: actuators 0 and 1 are pinned."""
    B = np.vstack([np.eye(N), np.zeros((K - N, N))])
    problem = AllocationProblem(
        A=np.zeros(K),
        B=B,
        y_des=np.zeros(K),
        u_prev=[40.0, -40.0, 26.0, 0.0],
        l0=1e-3,
        l1=1e-3,
        lb=-25.0,
        ub=25.0,
        rate=150.0,
        dt=0.01,
    )
    # 0: 40 - 1.5 = 38.5 (pinned); 1: -38.5 (pinned); 2: box [24.5, 25] so it lands at 24.5
    # (the optimum wants 26 * l1 / (1 + l0 + l1) ~ 0.026); 3: unconstrained ~ 0.
    return problem, np.array([38.5, -38.5, 24.5, 0.0])


def dead_actuator_problem(seed: int = 1):
    """Column 2 of ``B`` is zero: that actuator goes to ``(l1 u_prev + l0 u_trim) / (l0 + l1)``."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(K, N))
    B[:, 2] = 0.0
    u0 = np.array([3.0, -2.0, 0.0, 1.0])
    u_prev = np.array([3.0, -2.0, 4.0, 1.0])
    u_trim = np.array([3.0, -2.0, -1.0, 1.0])
    l0, l1 = 1e-3, 3e-3
    A = rng.normal(size=K)
    problem = AllocationProblem(
        A=A, B=B, y_des=A + B @ u0, u_prev=u_prev, u_trim=u_trim, l0=l0, l1=l1, lb=-25.0, ub=25.0
    )
    expected = u0.copy()
    expected[2] = (l1 * 4.0 + l0 * -1.0) / (l0 + l1)
    return problem, expected


def rank_deficient_problem():
    """Two identical columns (the flaperons seen by a symmetric target): an equal split."""
    rng = np.random.default_rng(2)
    B = rng.normal(size=(K, N))
    B[:, 1] = B[:, 0]
    A = rng.normal(size=K)
    y_des = A + B @ np.array([6.0, 6.0, -1.0, 2.0])
    problem = AllocationProblem(A=A, B=B, y_des=y_des, l0=1e-4, l1=1e-4, lb=-25.0, ub=25.0)
    return problem  # the answer has u[0] == u[1]; its value comes from the solvers


def ill_conditioned_problem(cond: float = 1e8, *, seed: int = 3):
    """``cond(H) ~ cond``, built so that ``u0`` is the optimum (``y_des = A + B u0``)."""
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(K, N)))
    V, _ = np.linalg.qr(rng.normal(size=(N, N)))
    s = np.sqrt(np.geomspace(1.0, 1.0 / cond, N))  # singular values of B: cond(B'B) = cond
    B = U @ np.diag(s) @ V.T
    lam = 1e-3 / cond  # regularization below the smallest eigenvalue keeps cond(H) ~ cond
    u0 = np.array([5.0, -3.0, 2.0, 7.0])
    A = rng.normal(size=K)
    problem = AllocationProblem(
        A=A, B=B, y_des=A + B @ u0, u_prev=u0, u_trim=u0, l0=lam / 2, l1=lam / 2, lb=-25.0, ub=25.0
    )
    return problem, u0


def halfspace_problem():
    """``H = c I`` (B = [I; 0]) and ``u0 + u1 <= 1``: the projection of the free optimum."""
    B = np.vstack([np.eye(N), np.zeros((K - N, N))])
    y_des = np.array([3.0, 2.0, -1.0, 0.5, 0.0, 0.0])
    l0, l1 = 1e-3, 0.0
    c = y_des[:N] / (1.0 + l0)
    a = np.array([1.0, 1.0, 0.0, 0.0])
    expected = c - max(0.0, a @ c - 1.0) / (a @ a) * a
    problem = AllocationProblem(
        A=np.zeros(K), B=B, y_des=y_des, l0=l0, l1=l1, lb=-25.0, ub=25.0, G=a[None, :], h=[1.0]
    )
    return problem, expected


def tracking_terms():
    """``(A, B)`` for 12 problems along a made-up run, for ``tusk allocate bench --model``."""
    from tusk.allocation.family import airframe_B

    speeds = np.linspace(8.0, 13.0, 12)
    B = np.stack([airframe_B(0.5 * 1.2 * v * v) for v in speeds])
    A = np.zeros((12, 6))
    A[:, 2] = -0.5 * 1.2 * speeds**2 * 0.3097 * 0.3
    return A, B

"""One QP builder: the allocator's tick (with its cached weights and ridge) and the batch build
exactly the QP that AllocationProblem.to_qp builds from the same data."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import AllocationProblem, Allocator
from tusk.allocation.family import random_family
from tusk.allocation.problem import qp_terms, weight_terms

FAMILY = random_family(200, seed=3)


@pytest.mark.parametrize("W", [None, np.array([0, 0, 1, 2, 3, 4.0]), "matrix"])
def test_the_allocator_tick_builds_the_problems_qp(W):
    if isinstance(W, str):
        M = np.random.default_rng(1).normal(size=(6, 6))
        W = M @ M.T + np.eye(6)
    alloc = Allocator(None, weights=W, l0=2e-4, l1=3e-3, u_trim=[0.0, 0.5, -0.5, 1.0])
    for i in range(len(FAMILY)):
        A, B, y, dt = FAMILY.A[i], FAMILY.B[i], FAMILY.y_des[i], FAMILY.dt[i]
        u_prev = alloc.u_prev
        mine = alloc._qp(A, B, y, dt)
        ref = AllocationProblem(
            A=A,
            B=B,
            y_des=y,
            u_prev=u_prev,
            u_trim=alloc.u_trim,
            W=W,
            l0=2e-4,
            l1=3e-3,
            lb=alloc.lb,
            ub=alloc.ub,
            rate=alloc.rate,
            dt=dt,
        ).to_qp()
        for name in ("H", "f", "lo", "hi"):
            np.testing.assert_allclose(getattr(mine, name), getattr(ref, name), rtol=1e-13)
        alloc.step_terms(A, B, y, dt)  # move on: the next tick's u_prev is this command


def test_the_batch_build_is_the_builder_per_problem():
    w2, Q = weight_terms(np.array([0.5, 0.5, 1, 2, 3, 4.0]))
    r = FAMILY.y_des - FAMILY.A
    up = np.random.default_rng(2).normal(size=(len(FAMILY), 4))
    H, f = qp_terms(FAMILY.B, r, up, np.zeros(4), l0=1e-4, l1=1e-3, w2=w2, Q=Q)
    for i in range(0, len(FAMILY), 17):
        Hi, fi = qp_terms(FAMILY.B[i], r[i], up[i], np.zeros(4), l0=1e-4, l1=1e-3, w2=w2, Q=Q)
        np.testing.assert_allclose(H[i], Hi, rtol=1e-14)
        np.testing.assert_allclose(f[i], fi, rtol=1e-14)
    # and the cached ridge is the uncached one
    H2, _ = qp_terms(
        FAMILY.B, r, up, np.zeros(4), l0=1e-4, l1=1e-3, w2=w2, ridge=1.1e-3 * np.eye(4)
    )
    np.testing.assert_allclose(H2, H, rtol=1e-15)

"""allocate_batch's lane steps (boxqp_kernel._lane_group): the scalar kernel's answers."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import allocate_batch, boxqp_kernel
from tusk.allocation.family import sized_family

pytestmark = pytest.mark.skipif(not boxqp_kernel.AVAILABLE, reason="numba is not installed")


def lanes_and_scalar(monkeypatch, **kw):
    """allocate_batch with the lane steps, and with every problem by the scalar kernel."""
    lanes = allocate_batch(**kw)
    with monkeypatch.context() as m:
        m.setattr(boxqp_kernel, "LANES", 0)  # allocate_rows then solves each problem alone
        scalar = allocate_batch(**kw)
    return lanes, scalar


def assert_same(a, b):
    assert np.array_equal(a.status, b.status)
    assert np.array_equal(a.active_lower, b.active_lower)
    assert np.array_equal(a.active_upper, b.active_upper)
    assert np.max(np.abs(a.u - b.u) / np.maximum(1.0, np.abs(b.u))) <= 1e-12
    scale = np.maximum(1.0, np.abs(np.nan_to_num(b.wrench)))
    assert np.array_equal(np.isnan(a.wrench), np.isnan(b.wrench))
    assert np.nanmax(np.abs(a.wrench - b.wrench) / scale) <= 1e-12


def spoiled(kw: dict, seed: int) -> dict:
    """``kw`` with non-finite data in a few rows (B, y_des, u_prev, dt)."""
    rng = np.random.default_rng(seed)
    kw = {name: (v.copy() if isinstance(v, np.ndarray) else v) for name, v in kw.items()}
    N = len(kw["A"])
    rows = rng.choice(N, 4 * 7, replace=False).reshape(4, 7)
    kw["B"][rows[0], 0, -1] = np.nan
    kw["y_des"][rows[1], 1] = np.inf
    kw["u_prev"][rows[2], 0] = -np.inf
    kw["dt"][rows[3]] = np.nan
    return kw


# 3001 problems: not a multiple of the lane count, so the last ones go alone
@pytest.mark.parametrize(
    "n, k, degenerate",
    [(4, 6, False), (4, 6, True), (8, 3, True), (3, 6, True), (1, 6, True), (6, 6, True)],
)
def test_the_lanes_give_the_scalar_kernels_answers(monkeypatch, n, k, degenerate):
    # degenerate: dead surfaces, duplicate columns (rank-deficient B), empty rate boxes
    # (pinned actuators, lo == hi); k = 3 with n = 8: B'B of rank 3
    ps = sized_family(3001, n=n, k=k, seed=20 + n + k, degenerate=degenerate)
    kw = spoiled(ps.batch_kwargs(), seed=n)
    lanes, scalar = lanes_and_scalar(monkeypatch, **kw)
    assert_same(lanes, scalar)
    assert (lanes.status == "fallback-nan").sum() == 28
    if degenerate:
        assert (lanes.status == "recovering").any()
    assert (lanes.status == "saturated").any() and (lanes.status == "optimal").any()


@pytest.mark.parametrize("weights", ["diagonal", "full"])
def test_the_lanes_with_weights_a_shared_B_and_limits_per_problem(monkeypatch, weights):
    ps = sized_family(1003, n=4, k=6, seed=31, degenerate=True)
    kw = ps.batch_kwargs()
    rng = np.random.default_rng(5)
    W = rng.uniform(0.5, 2.0, 6)
    kw["W"] = W if weights == "diagonal" else np.diag(W) + 0.1 * rng.normal(size=(6, 6))
    kw["lb"] = -rng.uniform(5.0, 25.0, (1003, 4))
    kw["ub"] = rng.uniform(5.0, 25.0, (1003, 4))
    kw["u_prev"] = np.clip(kw["u_prev"], kw["lb"] - 20.0, kw["ub"] + 20.0)
    assert_same(*lanes_and_scalar(monkeypatch, **kw))
    kw["B"] = kw["B"][0]  # one B for all
    assert_same(*lanes_and_scalar(monkeypatch, **kw))


def test_the_lanes_on_problems_whose_active_set_iteration_cycles(monkeypatch):
    # random non-M-matrix problems: some sets still change after PRIMAL_DUAL_STEPS solves,
    # and those lanes go to the scalar kernel's dual phase
    rng = np.random.default_rng(3)
    N, k, n = 4000, 6, 4
    B = rng.normal(size=(N, k, n)) * 3
    kw = {"A": np.zeros((N, k)), "B": B, "y_des": rng.normal(size=(N, k)) * 20}
    kw |= {"lb": -1.0, "ub": 1.0, "l0": 1e-3, "l1": 0.0}
    lanes, scalar = lanes_and_scalar(monkeypatch, **kw)
    assert_same(lanes, scalar)
    assert (lanes.active_lower | lanes.active_upper).sum(1).max() >= 3


def test_read_only_and_writable_inputs_share_one_compiled_version():
    # numba compiles allocate_rows once per argument type, and an array's writability is part
    # of its type: broadcast (read-only) limits, B or u_prev must not cost another compile
    # (70-90 s on a cold cache each, once seven of them in one test run)
    rng = np.random.default_rng(7)
    N, k, n = 40, 6, 4
    A, y = rng.normal(size=(N, k)), rng.normal(size=(N, k))
    B, U = 0.1 * rng.normal(size=(N, k, n)), rng.normal(size=(N, n))
    allocate_batch(A, B, y, u_prev=U, lb=-25, ub=25, rate=150, dt=0.01)
    compiled = len(boxqp_kernel.allocate_rows.signatures)
    frozen = B.copy()
    frozen.flags.writeable = False
    variants = [
        dict(B=np.broadcast_to(B[0], (N, k, n)), u_prev=U, lb=np.full((N, n), -25.0), dt=0.01),
        dict(B=frozen, u_prev=np.broadcast_to(U[0], (N, n)), lb=-25, dt=np.full(N, 0.01)),
        dict(B=B[0], u_prev=U, lb=np.full(n, -25.0), dt=None, rate=np.inf, W=np.ones(k)),
        dict(B=B, u_prev=U, lb=-25, dt=0.01, rate=np.broadcast_to(150.0, (N, n)), W=np.eye(k)),
    ]
    for v in variants:
        out = allocate_batch(A, v.pop("B"), np.asfortranarray(y), ub=25, **{"rate": 150, **v})
        assert np.isfinite(out.u).all()
    assert len(boxqp_kernel.allocate_rows.signatures) == compiled

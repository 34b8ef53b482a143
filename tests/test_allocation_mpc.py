"""The MPC allocator: the one-step QP at horizon 1, an independent build at horizon 10, bounds on
random ticks, the servo dynamics that make it worth it, the preview and the safe fallbacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.allocation_problems import (
    dead_actuator_problem,
    diagonal_problem,
    ill_conditioned_problem,
    rank_deficient_problem,
    recovering_problem,
)
from tests.mpc_reference import reference_plan
from tusk.allocation import Allocator, Status
from tusk.allocation.family import airframe_B, random_family
from tusk.allocation.mpc import MpcAllocator, ServoTrack
from tusk.allocation.servo import MpcSettings, ServoModel
from tusk.errors import ConfigError

pytest.importorskip("casadi")

EXACT = ("qpoases", "daqp")
SLOW_SERVO = ServoModel(delay_s=0.02, lag_s=0.06, rate_dps=100.0)


def _pair(problem, solver, horizon=1):
    lim = {"lb": problem.lb, "ub": problem.ub, "rate": problem.rate}
    kw = dict(limits=lim, l0=problem.l0, l1=problem.l1, u_trim=problem.u_trim)
    box = Allocator(None, **kw)
    mpc = MpcAllocator(None, **kw, mpc=MpcSettings(horizon=horizon, solver=solver))
    return box, mpc


@pytest.mark.parametrize("solver", EXACT)
def test_horizon_1_without_servo_dynamics_is_the_box_solution(solver):
    """On the shared problem family and the problems with known answers, to 1e-9 deg."""
    fam = random_family(300, seed=4)
    problems = [fam.problem(i) for i in range(len(fam))]
    problems += [diagonal_problem(saturate=s)[0] for s in (False, True)]
    problems += [recovering_problem()[0], dead_actuator_problem()[0]]
    problems += [rank_deficient_problem(), ill_conditioned_problem(1e4)[0]]
    worst = 0.0
    for p in problems:
        box, mpc = _pair(p, solver)
        dt = p.dt if p.dt is not None else 0.01
        box.reset(p.u_prev)
        mpc.reset(p.u_prev)
        a = box.step_terms(p.A, p.B, p.y_des, dt)
        b = mpc.step_terms(p.A, p.B, p.y_des, dt)
        assert b.status == a.status
        worst = max(worst, float(np.max(np.abs(a.u - b.u))))
    assert worst <= 1e-9


def _scenario(seed, *, delay_s=0.02, lag_s=0.06, servo_rate=100.0, horizon=10, ticks=40):
    """An MPC flown for ``ticks`` ticks of random targets; the record to rebuild its QP."""
    rng = np.random.default_rng(seed)
    B = airframe_B(0.5 * 1.2 * rng.uniform(8, 14) ** 2) * (1 + 0.2 * rng.normal(size=(6, 4)))
    A = rng.normal(size=6)
    w = rng.uniform(0.5, 2.0, 6)
    servo = ServoModel(delay_s=delay_s, lag_s=lag_s, rate_dps=servo_rate)
    settings = MpcSettings(horizon=horizon, dt_s=0.01, w_terminal=2.0, solver="qpoases")
    lim = {"lb": -20.0, "ub": 20.0, "rate": 150.0}
    mpc = MpcAllocator(None, limits=lim, weights=w, l0=1e-3, l1=1e-2, mpc=settings, servo=servo)
    sent = [np.zeros(4)] * 8
    for _ in range(ticks):
        y = A + B @ rng.uniform(-25, 25, 4)
        sent.append(mpc.step_terms(A, B, y, 0.01).u)
    targets = A + (B @ rng.uniform(-25, 25, (4, horizon))).T
    record = dict(
        A=A,
        B=B,
        targets=targets,
        x0=mpc.servo_estimate_deg,
        sent=sent,
        u_prev=mpc.u_prev,
        u_trim=np.zeros(4),
        lb=-20.0,
        ub=20.0,
        rate_dps=150.0,
        dt_s=0.01,
        delay_s=delay_s,
        lag_s=lag_s,
        servo_rate_dps=servo_rate,
        w2=w * w,
        w_rate=1e-2,
        w_trim=1e-3,
        w_terminal=2.0,
    )
    return mpc, record


@pytest.mark.parametrize(
    "delay_s, lag_s, servo_rate",
    [(0.02, 0.06, 100.0), (0.025, 0.03, 150.0), (0.0, 0.04, math.inf), (0.03, 0.0, 120.0)],
)
@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_horizon_10_matches_an_independent_dense_build(delay_s, lag_s, servo_rate, solver):
    pytest.importorskip("qpsolvers")
    for seed in range(3):
        mpc, rec = _scenario(seed, delay_s=delay_s, lag_s=lag_s, servo_rate=servo_rate)
        sol = mpc.step_terms(rec["A"], rec["B"], rec["targets"][0], 0.01, preview=rec["targets"])
        ref = reference_plan(**rec, solver=solver)
        assert sol.status.solved
        assert np.max(np.abs(mpc.plan_deg - ref)) <= 1e-6
        assert np.max(np.abs(sol.u - ref[0])) <= 1e-6


def _check_bounds(mpc, ticks, seed, lb=-25.0, ub=25.0, rate=150.0):
    """Random ticks (targets, terms, tick lengths, resets out of the limits); bound violations."""
    rng = np.random.default_rng(seed)
    fam = random_family(64, seed=seed)
    violations = fallbacks = 0
    for t in range(ticks):
        if t % 97 == 0:
            mpc.reset(rng.uniform(-40, 40, 4))  # some out of the limits: recovering
        i = int(rng.integers(len(fam)))
        dt = float(rng.choice([0.0025, 0.01, 0.02]))
        u_prev = mpc.u_prev
        y = fam.A[i] + fam.B[i] @ rng.uniform(-45, 45, 4)
        sol = mpc.step_terms(fam.A[i], fam.B[i], y, dt)
        fallbacks += sol.failed
        step, tol = rate * dt, 1e-9
        # within the limits, or (recovering, problem.py's policy) no farther out than one rate
        # step back toward them
        hi = np.maximum(ub, u_prev - step) + tol
        lo = np.minimum(lb, u_prev + step) - tol
        bad = (np.abs(sol.u - u_prev) > step + tol) | (sol.u > hi) | (sol.u < lo)
        violations += int(bad.any())
    return violations, fallbacks


@pytest.mark.parametrize("solver", ["qpoases", "daqp", "osqp"])
def test_no_bound_violated_over_random_ticks(solver):
    mpc = MpcAllocator(None, mpc=MpcSettings(horizon=8, solver=solver), servo=SLOW_SERVO)
    violations, fallbacks = _check_bounds(mpc, 1000, seed=7)
    assert violations == 0  # fallbacks included: they hold the command clamped into the box
    # OSQP (iterative) stops at its iteration limit on 1 tick in 1000 here: a fallback, counted
    assert fallbacks <= (0 if solver in EXACT else 2)
    assert Status.RECOVERING in mpc.counts


class _LinearPlant:
    """y = A + B x, x the applied deflections of the virtual tunnel's servo model."""

    def __init__(self, servo: ServoModel, dt_s: float):
        from tusk.tunnel.servo import ServoParams, Servos

        p = ServoParams(25.0, True, servo.delay_s, servo.lag_s, servo.rate_dps, 0.0, 0.0)
        self.servos = Servos(p, dt_s / 4)
        self.servos.reset(np.zeros(4))

    def step(self, u):
        return self.servos.run(np.tile(u, (4, 1)))[-1]


def _closed_loop(alloc, A, B, targets, servo, dt=0.01, preview=False):
    plant = _LinearPlant(servo, dt)
    err = []
    for j in range(len(targets)):
        kw = {}
        if preview:
            idx = np.minimum(j + np.arange(alloc.mpc.horizon), len(targets) - 1)
            kw["preview"] = targets[idx]
        sol = alloc.step_terms(A, B, targets[j], dt, **kw)
        x = plant.step(sol.u)
        err.append(targets[j] - (A + B @ x))
    return np.asarray(err)


def test_mpc_tracks_steps_through_slow_servos_better_than_one_step():
    """Fz steps at 1 Hz through a 20 ms delay, 60 ms lag, 100 deg/s servo. Held targets: the
    MPC removes the lag's tail (a few % of the RMSE, which the delay and the rate limit
    dominate); with the steps previewed it cuts the Fz RMSE by more than 30 %."""
    B = airframe_B(0.5 * 1.2 * 10.0**2)
    A = np.zeros(6)
    t = np.arange(300) * 0.01
    targets = np.zeros((300, 6))
    targets[:, 2] = np.where((t // 0.5) % 2 == 1, -2.0, 1.0)
    w = np.array([0.1, 0.1, 1.0, 1.0, 1.0, 1.0])
    kw = dict(weights=w, l0=1e-4, l1=1e-3)

    def fz_rmse(alloc, **preview):
        return np.sqrt(
            np.mean(_closed_loop(alloc, A, B, targets, SLOW_SERVO, **preview)[:, 2] ** 2)
        )

    one = fz_rmse(Allocator(None, **kw))
    mpc = MpcAllocator(None, **kw, mpc=MpcSettings(horizon=14), servo=SLOW_SERVO)
    held = fz_rmse(mpc)
    mpc.reset()
    previewed = fz_rmse(mpc, preview=True)
    assert held < one
    assert previewed < 0.7 * one


def test_preview_moves_the_command_before_a_known_step():
    B = airframe_B(0.5 * 1.2 * 10.0**2)
    mpc = MpcAllocator(None, mpc=MpcSettings(horizon=10), servo=SLOW_SERVO)
    y0 = np.zeros(6)
    future = np.zeros((10, 6))
    future[5:, 2] = -2.0  # a lift step 50 ms ahead
    held = mpc.step_terms(np.zeros(6), B, y0, 0.01)
    mpc.reset()
    ahead = mpc.step_terms(np.zeros(6), B, y0, 0.01, preview=future)
    assert np.allclose(held.u, 0.0, atol=1e-9)
    assert np.abs(ahead.u).max() > 0.1
    mpc.reset()  # a callable of the offsets gives the same
    same = mpc.step_terms(
        np.zeros(6), B, y0, 0.01, preview=lambda tau: future[np.rint(tau / 0.01).astype(int)]
    )
    assert np.allclose(same.u, ahead.u, atol=1e-12)


def test_loop_side_never_raises_and_falls_back_like_the_one_step_allocator():
    class Broken:
        def affine_terms(self, o):
            raise RuntimeError("model exploded")

    B = airframe_B(300.0)
    mpc = MpcAllocator(Broken(), mpc=MpcSettings(horizon=5), servo=SLOW_SERVO)
    mpc.reset([30.0, 0.0, 0.0, 0.0])
    assert mpc.step(np.full(13, np.nan), np.zeros(6), 0.01).status == Status.FALLBACK_NAN
    s = mpc.step(np.zeros(13), np.zeros(6), 0.01)
    assert s.status == Status.FALLBACK_INPUT and "model exploded" in s.info
    assert s.u[0] == 27.0  # back toward the box at the rate, 1.5 deg a tick, as Allocator does
    bad = mpc.step_terms(np.zeros(6), B, np.zeros(6), 0.01, preview=np.zeros((3, 6)))
    assert bad.status == Status.FALLBACK_INPUT and "preview" in bad.info
    nan = mpc.step_terms(np.zeros(6), B, np.zeros(6), 0.01, preview=np.full((5, 6), np.nan))
    assert nan.status == Status.FALLBACK_NAN
    assert mpc.step_terms(np.zeros(6), B, np.zeros(6), -1.0).status == Status.FALLBACK_INPUT
    assert mpc.step_terms(np.zeros(6), B[:3], np.zeros(6), 0.01).status == Status.FALLBACK_INPUT
    assert sum(mpc.counts.values()) == 6


def test_bad_settings_name_the_key():
    with pytest.raises(ConfigError, match="mpc.horizon"):
        MpcSettings(horizon=0)
    with pytest.raises(ConfigError, match="servo.lag_s"):
        ServoModel(lag_s=-0.01)
    with pytest.raises(ConfigError, match="servo.delay_s.*raise mpc.horizon"):
        MpcAllocator(None, mpc=MpcSettings(horizon=2), servo=ServoModel(delay_s=0.02))


def test_servo_track_follows_the_tunnel_servo():
    """The open-loop estimate reproduces the tunnel's servo (no deadband, no backlash), also at
    400 Hz ticks with a delay that is not a whole number of ticks."""
    from tusk.tunnel.servo import ServoParams, Servos

    servo = ServoModel(delay_s=0.0225, lag_s=0.05, rate_dps=100.0)
    track = ServoTrack(servo, 4)
    ref = Servos(ServoParams(90.0, True, 0.0225, 0.05, 100.0, 0.0, 0.0), 0.0025)
    ref.reset(np.zeros(4))
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(400):
        u = rng.uniform(-10, 10, 4)
        track.advance(u, 0.0025)
        worst = max(worst, float(np.max(np.abs(track.x - ref.run(u[None])[-1]))))
    assert worst < 1e-9

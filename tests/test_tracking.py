"""Closed-loop force tracking in the virtual tunnel: noise floor, bounds, saturation."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import AllocationProblem, solve_allocation
from tusk.controller import ControllerSetup
from tusk.runs import CONTROLS, TARGETS, TIME, WRENCH, Run, validate_run
from tusk.tracking import (
    ORACLE,
    TunnelOracle,
    balance_noise_floor,
    group_metrics,
    track_run,
)
from tusk.tracking.loop import ALLOC_U, PRED, STATUS_CODES
from tusk.tunnel import TunnelConfig, VirtualTunnel
from tusk.tunnel.params import WING_AREA_M2

RATE_HZ = 100.0
ALPHA_DEG = 3.0
# The perfect-model recipe of docs/tunnel.md, plus what a model one tick behind cannot cancel:
# freestream turbulence changes the wrench within a tick, and the vane is parked (removed).
STEADY = TunnelConfig.preset("clean").updated(
    {
        "airframe.unsteady": False,
        "balance.bandwidth": False,
        "freestream.turbulence": False,
        "gust.enabled": False,
    }
)


# the allocation defaults on the set-up's own target (what these tests are stated for)
FIXED = ControllerSetup(weights_rule="fixed", target_rule="setup")


def wrench_at(u_deg, config=STEADY, speed_mps: float = 10.0) -> np.ndarray:
    """The tunnel's noise-free steady wrench at deflection ``u_deg`` (6,) [N, N m]."""
    probe = VirtualTunnel(config, speed_mps=speed_mps, sample_rate_hz=RATE_HZ)
    probe.reset(u_deg=u_deg, rig_alpha_deg=ALPHA_DEG)
    A, B = probe.true_affine_terms()
    return A + B @ np.asarray(u_deg, dtype=float)


def fixed_setup(targets: np.ndarray, *, speed_mps: float = 10.0, config=STEADY) -> Run:
    """A set-up at a fixed attitude (vane parked) with the given target rows (n, 6)."""
    n = len(targets)
    data = {
        TIME: (np.arange(n) + 1) / RATE_HZ,
        "rig_alpha_deg": np.full(n, ALPHA_DEG),
        "rig_beta_deg": np.zeros(n),
        "gust_yaw_deg": np.zeros(n),
        "gust_x_m": np.zeros(n),
        **dict(zip(TARGETS, targets.T, strict=True)),
    }
    meta = {
        "role": "tracking",
        "tunnel_speed_mps": speed_mps,
        "sample_rate_hz": RATE_HZ,
        "stage": "II",
        "name": "fixed",
        "effects": TunnelConfig.coerce(config).to_dict(),
    }
    return Run(data, meta)


def test_perfect_model_tracks_at_the_balance_noise_floor():
    # attainable targets: the tunnel's own wrench at two deflection sets, 3 s each
    u1, u2 = np.array([4.0, -3.0, 1.5, 1.0]), np.array([8.0, -7.0, -2.0, 2.5])
    targets = np.repeat([wrench_at(u1), wrench_at(u2)], 300, axis=0)
    run = track_run(
        ORACLE,
        fixed_setup(targets),
        config=STEADY,
        seed=1,
        controller=ControllerSetup.unbounded(
            weights_rule="fixed", l0=1e-9, l1=1e-9, target_rule="setup"
        ),
    )
    m = group_metrics([run])
    sigma, floor = balance_noise_floor(STEADY)
    assert floor == pytest.approx(
        np.sqrt(np.mean(np.square([0.03, 0.03, 0.04, 0.003, 0.004, 0.003])))
    )
    # at the floor: the error is the balance's own noise, channel by channel
    assert 0.8 * floor <= m["rmse"] <= 1.2 * floor
    np.testing.assert_array_less(m["rmse_per_channel"], 1.3 * sigma)
    np.testing.assert_allclose(m["rmse_per_channel"], m["floor_per_channel"], rtol=0.05)
    assert m["saturated_share"] == 0.0 and m["failed_share"] == 0.0
    # and the commands reached the deflections that make the targets (to what the density
    # wander with the air temperature, a few 0.1 % over seconds, asks in addition)
    u = run.matrix(CONTROLS)
    np.testing.assert_allclose(u[250], u1, atol=0.1)
    np.testing.assert_allclose(u[-1], u2, atol=0.1)


def test_tight_rate_bounds_are_never_exceeded():
    from tusk.tracking import tunnel_setups

    setup = tunnel_setups([10.0], stages=("I",), quick=True)[0]
    setup = Run({k: v[:300] for k, v in setup.data.items()}, dict(setup.meta))
    controller = FIXED.replace(lower_deg=-10.0, upper_deg=10.0, rate_dps=20.0)
    run = track_run(ORACLE, setup, controller=controller, seed=3)
    u = run.matrix(CONTROLS)
    step = np.abs(np.diff(np.vstack([np.zeros(4), u]), axis=0))  # from the trim command on
    assert step.max() <= 20.0 * 0.01 + 1e-9
    assert np.abs(u).max() <= 10.0 + 1e-9
    m = group_metrics([run])
    assert m["saturated_share"] > 0.5  # the bounds really bind
    assert m["failed_share"] == 0.0


def test_unattainable_target_is_saturated_at_the_best_the_bounds_allow():
    trim = wrench_at(np.zeros(4))
    q_s = 0.5 * 1.2 * 10.0**2 * WING_AREA_M2
    target = trim.copy()
    target[2] -= 3.0 * q_s  # three times the wing's q S more lift: out of reach
    run = track_run(
        ORACLE, fixed_setup(np.tile(target, (200, 1))), config=STEADY, seed=2, controller=FIXED
    )
    m = group_metrics([run.slice(slice(50, None))])  # after the 150 deg/s ramp to the bounds
    assert m["saturated_share"] == 1.0 and m["failed_share"] == 0.0
    counts = run.meta["tracking"]["status_counts"]
    assert set(counts) == {"saturated"}
    u_end = run.matrix(CONTROLS)[-1]
    assert u_end[0] == pytest.approx(25.0) and u_end[1] == pytest.approx(-25.0)  # lift both
    # as close as the bounds allow: the box-constrained optimum of the true (A, B) is where
    # the loop settled, and the balance reads what that command can give
    tunnel = VirtualTunnel(STEADY, speed_mps=10.0, sample_rate_hz=RATE_HZ)
    tunnel.reset(u_deg=u_end, rig_alpha_deg=ALPHA_DEG)
    A, B = TunnelOracle(tunnel).affine_terms()
    s = FIXED
    best = solve_allocation(
        AllocationProblem(
            A=A,
            B=B,
            y_des=target,
            u_prev=u_end,
            lb=s.lower_deg,
            ub=s.upper_deg,
            rate=s.rate_dps,
            dt=0.01,
            l0=s.l0,
            l1=s.l1,
        )
    )
    assert best.saturated
    # the surfaces that give the lift sit where the optimum puts them; the rudder barely moves
    # the weighted objective here and the loop creeps along it (a 1e-15 difference in the solve
    # grows to a millidegree drift), so for the rudder what must hold is the wrench it gives
    np.testing.assert_allclose(best.u[:3], u_end[:3], atol=1e-3)
    np.testing.assert_allclose(A + B @ u_end, best.wrench, atol=1e-2)
    fz = run["Fz_n"][100:]  # equal to within the density wander (air temperature), 0.5 %
    assert abs(fz.mean() - best.wrench[2]) < 0.005 * abs(best.wrench[2])
    assert abs(fz.mean() - target[2]) > 10.0  # far from the target: it was out of reach


def test_recorded_run_is_a_valid_tracking_run():
    targets = np.tile(wrench_at(np.array([2.0, -2.0, 0.0, 0.0])), (60, 1))
    setup = fixed_setup(targets)
    run = track_run(ORACLE, setup, config=STEADY, seed=0, label="perfect", controller=FIXED)
    validate_run(run)
    assert len(run) == len(setup) - 1
    assert run.role == "tracking" and run.name == "fixed_perfect"
    for cols in (CONTROLS, WRENCH, TARGETS, PRED, ALLOC_U):
        assert all(c in run for c in cols)
    np.testing.assert_array_equal(run.matrix(CONTROLS), run.matrix(ALLOC_U))
    # row j holds the set-point its command was allocated for (the set-up's one tick earlier)
    np.testing.assert_allclose(run.matrix(TARGETS), setup.matrix(TARGETS)[:-1], atol=1e-6)
    np.testing.assert_allclose(run[TIME], setup[TIME][1:])
    meta = run.meta["tracking"]
    assert meta["status_codes"] == STATUS_CODES and meta["model"] == "perfect"
    assert sum(meta["status_counts"].values()) == len(run)
    assert set(run["alloc_status"]) <= set(STATUS_CODES.values())


class Halve:
    """A command filter: sends half the allocated deflection."""

    def __init__(self):
        self.reset_to = None

    def reset(self, u):
        self.reset_to = np.array(u)

    def step(self, u):
        return 0.5 * np.asarray(u)


def test_command_filter_sits_between_allocator_and_servos():
    targets = np.tile(wrench_at(np.array([6.0, -6.0, 0.0, 0.0])), (40, 1))
    f = Halve()
    run = track_run(
        ORACLE, fixed_setup(targets), config=STEADY, command_filter=f, controller=FIXED
    )
    np.testing.assert_allclose(run.matrix(CONTROLS), 0.5 * run.matrix(ALLOC_U), atol=1e-6)
    np.testing.assert_array_equal(f.reset_to, np.zeros(4))
    assert run.meta["tracking"]["command_filter"] == "Halve"


def test_a_model_that_cannot_see_falls_back_and_is_counted_as_failed():
    class Blind:
        name, taps, affine = "blind", True, True

        def airspeed_mps(self, o):
            return float("nan")

        def observation_frame(self, p, taps, rho):
            return np.full(13, np.nan)

        def affine_terms(self, o):
            raise AssertionError("not reached: the allocator rejects a NaN observation")

    targets = np.tile(wrench_at(np.zeros(4)), (30, 1))
    run = track_run(Blind(), fixed_setup(targets), config=STEADY, controller=FIXED)
    m = group_metrics([run])
    assert m["failed_share"] == 1.0 and m["saturated_share"] == 0.0
    np.testing.assert_array_equal(run.matrix(CONTROLS), 0.0)  # the safe hold at trim
    assert np.isfinite(run.matrix(PRED)).all()

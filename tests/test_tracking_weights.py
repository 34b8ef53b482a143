"""The tracking allocator's weights rule and the attitude-following target."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.test_tracking import RATE_HZ, STEADY, fixed_setup
from tusk.allocation import Allocator
from tusk.cli import main
from tusk.controller import ControllerSetup
from tusk.controller.setup import DEFAULT_L0_REL
from tusk.runs import TARGETS, WRENCH
from tusk.tracking import (
    ORACLE,
    attitude_target,
    balance_noise_floor,
    coefficient_weights,
    group_metrics,
    reference_control_power,
    track_run,
    trim_wrench,
    tunnel_setups,
    with_target,
)
from tusk.tracking.setups import schedule
from tusk.tracking.targets import reference_tunnel
from tusk.tunnel import VirtualTunnel
from tusk.tunnel.params import CHORD_M, SPAN_M

FY, FZ, TZ = WRENCH.index("Fy_n"), WRENCH.index("Fz_n"), WRENCH.index("Tz_nm")


def reference_b(speed_mps: float) -> np.ndarray:
    tunnel = reference_tunnel(speed_mps)
    tunnel.reset()
    return tunnel.true_affine_terms(aero_only=True)[1]


def test_weights_are_coefficients_of_the_four_controlled_channels():
    w, l0, l1 = coefficient_weights(10.0)
    assert w[0] == 0.0 and w[1] == 0.0  # drag and side force: no surface sets them alone
    assert w[4] / w[2] == pytest.approx(1 / CHORD_M)  # C_m against C_Z
    assert w[3] / w[2] == pytest.approx(1 / SPAN_M) and w[5] == w[3]  # C_l, C_n
    ref = reference_control_power()
    assert l1 == pytest.approx(ref["lambda0"])
    # l0 per surface (la, ra, el, ru): the pull toward trim that the flaperons need, not the tail
    np.testing.assert_allclose(l0, np.multiply(DEFAULT_L0_REL, ref["lambda0"]), rtol=1e-12)
    assert l0[0] == l0[1] > 10 * max(l0[2], l0[3])
    # W scales with 1 / q and B with q: the same control power, so the same smoothing, at the
    # paper's slowest and fastest speeds as at the reference
    for v in (7.0, 14.0):
        wv, _, l1v = coefficient_weights(v)
        Bw = wv[:, None] * reference_b(v)
        assert np.trace(Bw.T @ Bw) / 4 == pytest.approx(ref["lambda0"], rel=0.03)
        assert l1v == l1


def test_the_command_moves_half_way_each_tick_at_the_mean_control_power():
    ref = reference_control_power()
    B0 = np.asarray(ref["B0"])
    s = ControllerSetup(l0_rel=1e-3).resolved(10.0)  # one l0 for all: the directions stay
    W = np.asarray(s.W)
    lam, vec = np.linalg.eigh((W[:, None] * B0).T @ (W[:, None] * B0))
    np.testing.assert_allclose(lam / ref["lambda0"], ref["relative_power"], rtol=1e-9)
    assert np.mean(lam) == pytest.approx(ref["lambda0"])
    A0 = np.zeros(6)
    for k in range(4):  # a target 1 deg away along each direction of the surfaces
        alloc = Allocator(None, weights=W, l0=s.l0, l1=s.l1)
        u = alloc.step_terms(A0, B0, B0 @ vec[:, k], 0.01).u
        moved = float(u @ vec[:, k])
        assert moved == pytest.approx(lam[k] / (lam[k] + s.l0 + s.l1), rel=1e-6)
        remaining = s.l1 / (lam[k] + s.l1)  # without the tiny pull toward trim
        assert -1 / np.log(remaining) == pytest.approx(ref["time_constant_ticks"][k], rel=1e-9)
    # relative power 1 (the mean) would move 1 / (1 + kappa) = half-way
    assert min(ref["relative_power"]) < 1.0 < max(ref["relative_power"])


def test_the_rudder_holds_the_yaw_moment_not_the_side_force():
    # at 6 deg sideslip, a target trimmed at zero sideslip: the fin's side force and yaw moment
    # come from the one rudder in a fixed ratio, so both cannot be met
    def steady_at(beta_deg):
        probe = VirtualTunnel(STEADY, speed_mps=10.0, sample_rate_hz=RATE_HZ)
        probe.reset(rig_alpha_deg=3.0, rig_beta_deg=beta_deg)
        return probe.true_affine_terms()[0]

    target = np.tile(steady_at(0.0), (150, 1))
    setup = fixed_setup(target)
    setup.data["rig_beta_deg"] = np.full(len(target), 6.0)
    err = {}
    rule = ControllerSetup(target_rule="setup")
    for name, controller in (("rule", rule), ("I", rule.replace(weights_rule="fixed"))):
        run = track_run(ORACLE, setup, config=STEADY, seed=4, controller=controller)
        late = run.slice(slice(100, None))  # settled
        err[name] = np.abs(np.mean(late.matrix(WRENCH) - late.matrix(TARGETS), axis=0))
    yaw_from_beta = abs(steady_at(6.0)[TZ] - target[0, TZ])
    assert err["rule"][TZ] < 0.05 * yaw_from_beta  # the rule holds the yaw moment
    # W = I spends the rudder on side force and leaves more yaw moment than no rudder would
    assert err["I"][TZ] > yaw_from_beta
    assert err["I"][FY] < err["rule"][FY]


def test_attitude_target_keeps_the_program_on_the_trim_of_each_instant():
    setup = tunnel_setups([14.0], stages=("I",), quick=True)[0]
    moved = attitude_target(setup)
    assert moved.meta["target_mode"] == "attitude" and attitude_target(moved) is moved
    sched = schedule(setup)
    mean_trim = trim_wrench(14.0, sched[:, 0].mean(), sched[:, 1].mean())
    program = setup.matrix(TARGETS) - mean_trim
    for i in (0, 333, 777, len(setup) - 1):  # against the exact trim at that row's attitude
        exact = program[i] + trim_wrench(14.0, sched[i, 0], sched[i, 1])
        got = moved.matrix(TARGETS)[i]
        assert abs(got[FZ] - exact[FZ]) < 0.02  # under the balance noise (0.04 N)
        np.testing.assert_allclose(got, exact, atol=0.01 if i else 0.02)
    assert np.ptp(program[:, [0, 1, 3, 4, 5]], axis=0).max() < 1e-5  # the program is Fz only
    assert with_target([setup], "setup")[0] is setup
    with pytest.raises(ValueError, match="attitude"):
        with_target([setup], "mean")


def test_the_attitude_target_is_reachable_by_design():
    # Stage I, the rig sweeping, in a tunnel a perfect model can follow (tests/test_tracking):
    # the oracle tracks the attitude target at the balance floor, not the mean-attitude one
    setup = tunnel_setups([10.0], stages=("I",), quick=True)[0]
    m = {
        mode: group_metrics(
            [
                track_run(
                    ORACLE,
                    with_target([setup], mode)[0],
                    config=STEADY,
                    seed=1,
                    controller=ControllerSetup(target_rule="setup"),
                )
            ]
        )
        for mode in ("attitude", "setup")
    }
    _, floor = balance_noise_floor(STEADY)
    assert m["attitude"]["rmse"] < 1.5 * floor and m["attitude"]["saturated_share"] < 0.01
    assert m["setup"]["rmse"] > 10 * m["attitude"]["rmse"]
    assert m["setup"]["saturated_share"] > 0.05


def test_track_command_weights_and_targets(tmp_path, capsys):
    out = tmp_path / "t.json"
    base = [
        "track",
        "oracle",
        "--speed",
        "14",
        "--stage",
        "II",
        "--quick",
        "--seeds",
        "1",
        "--workers",
        "1",
        "--duration",
        "1",
        "--quiet",
    ]
    assert main([*base, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["controller"]["weights"]["rule"] == "coefficients"
    w = res["allocator"]["14"]["weights"]["W"]
    assert w[:2] == [0.0, 0.0] and w[2] == pytest.approx(coefficient_weights(14.0)[0][2])
    assert res["weights_reference"]["lambda0"] > 0
    assert "coefficients rule (kappa 1)" in capsys.readouterr().out
    assert (
        main(
            [*base, "--weights", "fixed", "--l1", "0.01", "--target", "setup", "--json", str(out)]
        )
        == 0
    )
    res = json.loads(out.read_text())
    fixed = res["allocator"]["14"]["weights"]
    assert fixed["l1"] == 0.01 and "W" not in fixed and fixed["rule"] == "fixed"
    assert "l1 0.01" in capsys.readouterr().out
    assert main([*base, "--l1", "0.01"]) == 2
    assert "'--l1': does not apply to the coefficients weights rule" in capsys.readouterr().err
    assert main([*base, "--target", str(tmp_path / "none.csv")]) == 2
    assert "neither attitude nor setup nor a file" in capsys.readouterr().err

"""The controller set-up: one validated value, its TOML file, the CLI that reads and writes it,
and the coefficients rule at the airspeed measured each tick."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from tusk.cli import main
from tusk.controller import ControllerSetup
from tusk.errors import ConfigError
from tusk.tracking import coefficient_weights


def test_the_default_is_the_reference_servos_coefficients_and_attitude():
    s = ControllerSetup()
    assert s.lower_deg == (-25.0,) * 4 and s.upper_deg == (25.0,) * 4
    assert s.rate_dps == (150.0,) * 4 and s.backend == "box"
    assert s.weights_rule == "coefficients" and s.target_rule == "attitude"
    assert not s.is_unbounded and ControllerSetup.unbounded().is_unbounded


@pytest.mark.parametrize(
    "setup",
    [
        ControllerSetup(),
        ControllerSetup.unbounded(weights_rule="fixed", l0=1e-9, l1=1e-9),
        ControllerSetup(
            backend="osqp",
            trim_deg=[0, 0, 1, 0],
            lower_deg=[-20, -20, -15, -10],
            upper_deg=[20, 20, 15, 10],
            rate_dps=[90, 90, 60, math.inf],
            weights_rule="explicit",
            W=[0, 0, 1, 2, 3, 4],
            l0=1e-5,
            l1=2e-3,
            target_rule="file",
            target_file="target.csv",
            linearize="trim",
        ),
    ],
)
def test_toml_round_trip(setup, tmp_path):
    path = tmp_path / "c.toml"
    setup.to_toml(path)
    back = ControllerSetup.from_toml(path)
    assert back == setup and back.source == str(path)
    assert path.read_text().count("#") > 10  # commented


def test_resolved_weights_are_the_coefficients_rule_at_the_speed():
    s = ControllerSetup().resolved(14.0)
    w, l0, l1 = coefficient_weights(14.0)
    assert s.weights_rule == "explicit" and s.l1 == l1
    np.testing.assert_array_equal(s.W, w)
    np.testing.assert_array_equal(s.l0, l0)  # one per surface
    with pytest.raises(ConfigError, match="give a speed"):
        ControllerSetup().resolved(None)
    fixed = ControllerSetup(weights_rule="fixed")
    assert fixed.resolved(10.0) is fixed and fixed.weights_at(None) == (None, 1e-4, 1e-3)


def test_the_allocator_it_builds():
    s = ControllerSetup(rate_dps=90, lower_deg=-20, upper_deg=20, trim_deg=[0, 0, 1, 0])
    alloc = s.allocator(None, speed_mps=10.0)
    assert alloc.lb.tolist() == [-20] * 4 and alloc.rate.tolist() == [90] * 4
    assert alloc.u_prev.tolist() == [0, 0, 1, 0]
    w, l0, l1 = coefficient_weights(10.0)
    np.testing.assert_allclose(alloc._w2, w * w)
    assert alloc.l1 == l1
    np.testing.assert_array_equal(alloc.l0, l0)
    # l0 per actuator on the QP's diagonal, as l1 is
    np.testing.assert_allclose(np.diag(alloc._cI), l0 + l1)


def test_l0_per_surface_in_the_file(tmp_path):
    s = ControllerSetup(l0_rel=[0.2, 0.2, 0.01, 0.0])
    back = ControllerSetup.from_toml(write(tmp_path, s.to_toml()))
    assert back == s and back.l0_rel == (0.2, 0.2, 0.01, 0.0)
    assert ControllerSetup(l0_rel=[0.3] * 4).l0_rel == 0.3  # the same for all: one number
    fixed = ControllerSetup(weights_rule="fixed", l0=[1e-4, 1e-4, 0.0, 0.0])
    assert fixed.weights_at(None)[1].tolist() == [1e-4, 1e-4, 0.0, 0.0]
    with pytest.raises(ConfigError, match="weights.l0_rel.*4 values"):
        ControllerSetup(l0_rel=[0.1, 0.1])
    with pytest.raises(ConfigError, match="l0_rel >= 0"):
        ControllerSetup(l0_rel=[0.1, -0.1, 0.0, 0.0])


def test_mpc_backend_without_the_mpc_allocator_names_the_fix(monkeypatch):
    s = ControllerSetup(backend="mpc")
    monkeypatch.setitem(sys.modules, "tusk.allocation.mpc", None)  # as where it cannot import
    with pytest.raises(ConfigError, match="use a one-step backend"):
        s.allocator(None)


def write(tmp_path, text: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "key", "fix"),
    [
        ("[limits]\nlower = -25\n", "limits.lower", "unknown key"),
        ("[limits]\nlower_rad = -0.4\n", "limits.lower_rad", "name it lower_deg"),
        ('[limits]\nrate_dps = "150 deg/s"\n', "limits.rate_dps", "give it in [deg/s]"),
        ("[limits]\nlower_deg = 10\nupper_deg = -10\n", "limits.lower_deg", "lower_deg <= up"),
        ("[limits]\nrate_dps = -150\n", "limits.rate_dps", "a rate limit is > 0"),
        ('[allocation]\nbackend = "gurobi"\n', "allocation.backend", "use one of ['closed"),
        ('[allocation]\nbackend = "qpsolvers:nope"\n', "allocation.backend", "installed"),
        ("[weight]\nrule = 'fixed'\n", "weight", "unknown section"),
        ("[weights]\nrule = 'explicit'\n", "weights.W", "needs W"),
        ("[target]\nrule = 'file'\n", "target.file", 'give file = "PATH"'),
        ("[limits]\nlower_deg = -inf\n", "limits.lower_deg", "unbounded = true"),
        ("[mpc]\nhorizon = 0\n", "mpc.horizon", "integer >= 1"),
        ("[servo]\nlag_ms = 30\n", "servo.lag_ms", "name it lag_s"),
        ("[limits\n", "file", "not valid TOML"),
    ],
)
def test_bad_files_stop_with_status_2_naming_file_key_and_fix(tmp_path, capsys, text, key, fix):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        ControllerSetup.from_toml(path)
    assert err.value.key == key and err.value.path == path and fix in str(err.value)
    assert main(["controller", "show", str(path)]) == 2
    line = capsys.readouterr().err.strip()
    assert str(path) in line and key in line and fix in line and "\n" not in line
    model = tmp_path / "m.safetensors"
    model.write_bytes(b"")
    rc = main(["track", "oracle", "--speed", "10", "--controller", str(path), "--quiet"])
    assert rc == 2 and str(path) in capsys.readouterr().err


def test_init_writes_the_default_and_show_resolves_it(tmp_path, capsys):
    out = tmp_path / "controller.toml"
    assert main(["controller", "init", "--out", str(out)]) == 0
    assert ControllerSetup.from_toml(out) == ControllerSetup()
    assert main(["controller", "init", "--out", str(out)]) == 2  # no silent overwrite
    assert "--force" in capsys.readouterr().err
    rc = main(["controller", "init", "--out", str(out), "--force", "--weights", "fixed"])
    assert rc == 0 and ControllerSetup.from_toml(out).weights_rule == "fixed"
    capsys.readouterr()
    assert main(["controller", "init", "--out", str(out), "--force", "--rate-limit", "-1"]) == 2
    assert "--rate-limit" in capsys.readouterr().err
    ControllerSetup().to_toml(out)
    assert main(["controller", "show", str(out), "--speed", "10", "14"]) == 0
    text = capsys.readouterr().out
    w10, w14 = coefficient_weights(10.0)[0], coefficient_weights(14.0)[0]
    assert f"at 10 m/s, 100 Hz: W = [0, 0, {w10[2]:.4g}" in text
    assert f"at 14 m/s, 100 Hz: W = [0, 0, {w14[2]:.4g}" in text
    assert 'backend = "box"' in text


def test_flags_override_the_file(tmp_path):
    import argparse

    from tusk.commands.controller import add_controller_options, controller_from_args

    path = tmp_path / "c.toml"
    ControllerSetup(weights_rule="fixed", l1=0.01, rate_dps=100).to_toml(path)
    p = argparse.ArgumentParser()
    add_controller_options(p)
    args = p.parse_args(["--controller", str(path), "--rate-limit", "60", "--limit", "20"])
    s = controller_from_args(args, target="setup")
    assert s.rate_dps == (60.0,) * 4 and s.upper_deg == (20.0,) * 4 and s.l1 == 0.01
    assert s.target_rule == "setup" and s.weights_rule == "fixed"
    args = p.parse_args(["--controller", str(path), "--kappa", "2"])
    with pytest.raises(ConfigError, match="does not apply to the fixed"):
        controller_from_args(args)


class Probe:
    """A model whose observation is the flow [V0, a0, b0, V1, a1, b1] from the frame itself."""

    name, taps, affine = "probe", False, True
    B = np.vstack([np.zeros((2, 4)), np.eye(4)])

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        return np.asarray(pressures_pa[:6], dtype=float)

    def airspeed_mps(self, o):
        from tusk.contract import measured_speed_mps

        return measured_speed_mps(o)

    def affine_terms(self, o, u0=None):
        return np.zeros(6), self.B


def test_the_coefficients_rule_weighs_at_the_airspeed_measured_each_tick():
    from tusk.controller import WrenchTarget

    ctrl = ControllerSetup().controller(
        Probe(), WrenchTarget.constant(np.zeros(6)), speed_mps=10.0
    )
    w10 = coefficient_weights(10.0)[0]
    np.testing.assert_allclose(ctrl.allocator._w2, w10 * w10)
    for v0, v1 in ((12.0, 13.0), (7.0, 7.0)):
        ctrl.step(0.0, np.r_[v0, 0, 0, v1, 0, 0, np.zeros(4)], None, 1.2, 0.01)
        w = coefficient_weights(0.5 * (v0 + v1))[0]
        np.testing.assert_allclose(ctrl.allocator._w2, w * w, rtol=1e-12)
    # no valid flow: the weights of the last valid tick stay, the allocator falls back
    step = ctrl.step(0.0, np.full(10, np.nan), None, 1.2, 0.01)
    assert step.status == "fallback-nan"
    np.testing.assert_allclose(ctrl.allocator._w2, w * w, rtol=1e-12)
    # a speed below the floor weighs as at it (a stopped tunnel must not blow W up)
    ctrl.step(0.0, np.r_[0.5, 0, 0, 0.5, 0, 0, np.zeros(4)], None, 1.2, 0.01)
    w3 = coefficient_weights(3.0)[0]
    np.testing.assert_allclose(ctrl.allocator._w2, w3 * w3, rtol=1e-12)


def test_the_coefficients_rule_smooths_with_one_time_constant_at_every_rate():
    from tusk.controller.setup import kappa_at

    assert kappa_at(1.0, 100.0) == pytest.approx(1.0)
    assert kappa_at(1.0, 400.0) == pytest.approx(0.5**0.25 / (1 - 0.5**0.25))  # 5.285
    for kappa in (0.5, 1.0, 3.0):
        r100 = kappa / (1 + kappa)
        for rate in (50.0, 400.0):
            k = kappa_at(kappa, rate)
            tau = -1 / (rate * np.log(k / (1 + k)))
            assert tau == pytest.approx(-1 / (100.0 * np.log(r100)), rel=1e-12)
    s = ControllerSetup()
    _, l0_100, l1_100 = s.weights_at(10.0, 100.0)
    _, l0_400, l1_400 = s.weights_at(10.0, 400.0)
    assert np.array_equal(l0_400, l0_100)  # the pull toward trim is a steady state: no rate
    assert l1_400 == pytest.approx(kappa_at(1.0, 400.0) * l1_100)
    assert s.allocator(None, 10.0, 400.0).l1 == pytest.approx(l1_400)

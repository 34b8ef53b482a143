"""The MPC in the closed loop: the fast-target set-ups, the preview from the schedule, the
controller file's backend = "mpc", and --servo-from / --horizon on the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tusk.allocation.servo import MpcSettings
from tusk.controller import ControllerSetup, WrenchTarget
from tusk.errors import ConfigError
from tusk.tracking.programs import SLOW_SERVO, program_fz_n, servo_setups, with_program

pytest.importorskip("casadi")


def test_programs_step_every_half_second_and_sweep_half_to_two_hertz():
    t = np.linspace(0.0, 6.0, 601)  # the sines' thirds: 0-2, 2-4, 4-6 s
    steps = program_fz_n(t, "steps", 1.0)
    assert set(np.unique(steps)) == {-1.0, 1.0}
    flips = t[1:][np.diff(steps) != 0]
    assert np.allclose(np.diff(flips), 0.5)
    sines = program_fz_n(t, "sines", 1.0)
    last = t >= 4.0  # the last third: 2 Hz, a period of 0.5 s
    assert np.allclose(sines[last][:50], np.sin(2 * np.pi * 2.0 * (t[last][:50] - 4.0)), atol=1e-9)
    with pytest.raises(ConfigError, match="program"):
        program_fz_n(t, "chirp", 1.0)


def test_servo_setups_carry_the_slow_servo_preset_and_the_program_on_fz():
    setups = servo_setups([10.0], duration_s=2.0)
    assert [s.meta["program"] for s in setups] == ["steps", "sines"]
    for s in setups:
        ad = s.meta["effects"]["actuator_dynamics"]
        assert (ad["delay_s"], ad["lag_s"], ad["rate_dps"]) == (0.02, 0.06, 100.0)
        fz = s["target_Fz_n"]
        amp = s.meta["program_amplitude_n"]
        assert np.isclose(0.5 * (fz.max() - fz.min()), amp, rtol=0.01)
        assert np.ptp(s["target_Tx_nm"]) == 0.0  # the program is on Fz only
    with pytest.raises(ConfigError, match="amplitude_rel"):
        with_program(setups[0], "steps", amplitude_rel=0.0)


def test_target_along_is_at_for_each_time():
    target = WrenchTarget(np.array([0.0, 1.0, 2.0]), np.arange(18.0).reshape(3, 6))
    times = np.array([-1.0, 0.0, 0.5, 1.0, 1.99, 5.0])
    assert np.array_equal(target.along(times), np.stack([target.at(t) for t in times]))


@pytest.mark.slow
def test_the_tracking_loop_flies_the_mpc_from_a_controller_set_up():
    """2 s of Fz steps through slow servos with the oracle: the MPC with the schedule previewed
    beats the one-step allocator on the same seed, and never falls back."""
    from tusk.tracking import track_run

    setup = servo_setups([10.0], programs=("steps",), duration_s=2.0)[0]
    one = ControllerSetup()
    mpc = one.replace(backend="mpc", mpc=MpcSettings(horizon=14), servo=SLOW_SERVO)
    err = {}
    for name, ctl in (("one", one), ("mpc", mpc)):
        run = track_run("oracle", setup, controller=ctl, seed=3)
        assert run["alloc_failed"].sum() == 0
        e = (run["Fz_n"] - run["target_Fz_n"])[50:]
        err[name] = float(np.sqrt(np.mean(e**2)))
    assert err["mpc"] < 0.8 * err["one"]


def _tusk(*args):
    return subprocess.run(
        [sys.executable, "-m", "tusk.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_controller_init_takes_the_servo_from_a_diagnosis(tmp_path):
    diag = tmp_path / "diag.json"
    estimate = {"delay_s": 0.02, "lag_s": 0.058, "rate_dps": 104.0, "backlash_deg": 0.8}
    diag.write_text(
        json.dumps({"effects": [{"family": "actuator-dynamics", "parameters": estimate}]})
    )
    out = tmp_path / "mpc.toml"
    r = _tusk(
        "controller",
        "init",
        "--out",
        str(out),
        "--backend",
        "mpc",
        "--servo-from",
        str(diag),
        "--horizon",
        "14",
    )
    assert r.returncode == 0, r.stderr
    setup = ControllerSetup.from_toml(out)
    assert setup.servo.lag_s == 0.058 and setup.mpc.horizon == 14
    assert "diag.json" in setup.servo.source


@pytest.mark.parametrize(
    "args, names",
    [
        (["--horizon", "0"], "--horizon"),
        (["--horizon", "2"], "servo.delay_s"),  # 2 x 10 ms cannot hold the 20 ms delay
        (["--servo-from", "NONE"], "no actuator-dynamics estimate"),
    ],
)
def test_bad_mpc_input_exits_2_naming_the_key_and_the_fix(tmp_path, args, names):
    empty = tmp_path / "clean.json"
    empty.write_text(json.dumps({"verdict": "clean", "effects": []}))
    args = [str(empty) if a == "NONE" else a for a in args]
    r = _tusk("controller", "init", "--out", str(tmp_path / "c.toml"), "--backend", "mpc", *args)
    assert r.returncode == 2
    assert names in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_tusk_track_flies_the_mpc_on_the_fast_targets_through_slow_servos(tmp_path):
    out = tmp_path / "track.json"
    args = ["track", "oracle", "--speed", "10", "--stage", "II", "--program", "steps"]
    args += ["--config", "slow-servo", "--backend", "mpc", "--horizon", "14", "--duration", "1"]
    r = _tusk(*args, "--seeds", "1", "--workers", "1", "--quiet", "--json", str(out))
    assert r.returncode == 0, r.stderr
    result = json.loads(out.read_text())
    assert result["controller"]["allocation"]["backend"] == "mpc"
    assert result["controller"]["mpc"]["horizon"] == 14
    summary = result["models"]["oracle"]["summary"]["overall"]
    assert summary["failed_share"]["mean"] == 0.0

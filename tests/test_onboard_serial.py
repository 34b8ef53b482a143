"""The whole system over a pseudo-terminal: `tusk tunnel serve --pty` in its own process,
`tusk onboard` against it, with a small model trained on the quick paper campaign.

- The onboard log reads back as a tracking run; joined with the tunnel's log by seq it is a
  campaign that `tusk evaluate --role tracking` reads, and its predicted wrench is what the
  model gives for its own observation and command.
- Serial vs in-process: replaying the serial run's own timing (skipped frames, late commands,
  read from the logs) in process, with the wire's float32 rounding, gives the same commands
  and the same balance, to the bit. With the nominal timing (every frame, each command one
  sample later) and the tunnel's density, that in-process loop is tusk.tracking's; the serial
  run's tracking RMSE agrees with tusk.tracking's within 2 % (docs/onboard.md, "Serial vs
  in-process", for why 2 %).
- Ctrl-C ends `tusk onboard` cleanly: statistics printed, device disarmed, log readable.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from tusk import cli
from tusk.io.device import PtyProcess
from tusk.runs import CONTROLS, TARGETS, WRENCH, read_run, write_run

pytest.importorskip("torch")
pytest.importorskip("serial")

RATE_HZ = 50.0  # slack for a loaded 2-core machine; the benchmark runs 400 Hz
RHO = 1.2041
SEED = 1
SETUP = "track_v10_stage1"
NOMINAL_RMSE_TOL = 0.02  # relative; see docs/onboard.md "Serial vs in-process"
NOMINAL_MAX_OFF = 0.03  # share of off-nominal samples up to which that tolerance was measured


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small affine-sym model (quick paper calibration runs and two training runs) and the
    quick campaign's Stage I tracking set-up at 10 m/s, at 50 Hz."""
    from tusk.errors import TuskWarning
    from tusk.learning import TrainConfig, fit
    from tusk.runs import Campaign
    from tusk.tunnel import TunnelConfig
    from tusk.tunnel.campaign import paper_specs, simulate_run

    cfg = TunnelConfig.coerce(None)
    keep = [
        s
        for s in paper_specs(quick=True)
        if s.role in ("calibration", "training") or s.name == SETUP
    ]
    campaign = Campaign("paper-small", [simulate_run(s, cfg, 3) for s in keep], {})
    root = tmp_path_factory.mktemp("onboard")
    with warnings.catch_warnings():  # a few samples without a flow estimate are left out
        warnings.simplefilter("ignore", TuskWarning)
        model = fit(
            campaign,
            "affine-sym",
            seed=0,
            quiet=True,
            config=TrainConfig(width=16, max_epochs=15, patience=5),
        )
    model_file = model.save(root / "model.safetensors")
    # the set-up at the test's rate: every other row of the 100 Hz set-up (t = 0.02, 0.04, ...)
    full = next(r for r in campaign.runs if r.name == SETUP)
    setup = full.slice(slice(1, None, 2))
    setup.meta.update(sample_rate_hz=RATE_HZ, name=SETUP)
    return root, model_file, write_run(setup, root / f"{SETUP}.csv")


@pytest.fixture(scope="module")
def controller_file(trained):
    """One controller file for the serial loop, its in-process replay and tusk.tracking: not the
    default (slower servos, more smoothing), so that each must really read it."""
    from tusk.controller import ControllerSetup

    path = trained[0] / "controller.toml"
    ControllerSetup(rate_dps=120.0, kappa=1.5).to_toml(path)
    return path


@pytest.fixture(scope="module")
def serial_run(trained, controller_file):
    """3 s of closed-loop tracking through the pty; the logs and the onboard JSON."""
    root, model_file, setup = trained
    logs = root / "logs"
    server = PtyProcess.tunnel(
        "--rate",
        f"{RATE_HZ:g}",
        "--setup",
        str(setup),
        "--seed",
        str(SEED),
        "--log",
        str(logs / "tunnel"),
    )
    port = server.start()
    try:
        rc = cli.main(
            [
                "onboard",
                "--port",
                port,
                "--model",
                str(model_file),
                "--target",
                str(setup),
                "--controller",
                str(controller_file),
                "--duration",
                "3",
                "--rho",
                str(RHO),
                "--log",
                str(logs / "onboard"),
                "--balance-log",
                str(logs / "tunnel"),
                "--json",
                str(root / "onboard.json"),
                # no per-solve budget: a solve late on a loaded machine would fall back, which
                # the replay (the serial run's frame timing) cannot know
                "--solve-budget",
                "0",
            ]
        )
    finally:
        served = server.stop()
    assert rc == 0 and "served" in served and "1 run(s)" in served
    result = json.loads((root / "onboard.json").read_text())
    return logs, result


@pytest.mark.slow
def test_onboard_log_is_a_tracking_run_and_the_joined_campaign_evaluates(
    trained, serial_run, tmp_path
):
    from tusk.learning import load_model

    _, model_file, _ = trained
    logs, result = serial_run
    log = read_run(logs / "onboard" / "onboard_000.csv", required=[*TARGETS, *CONTROLS])
    assert log.role == "tracking" and log.meta["air_density_kgm3"] == RHO
    assert log.meta["loop_stats"]["ticks"] == len(log) and result["loop_stats"]["ticks"] > 100
    live = log["run_t_s"] > 0
    assert live.sum() > 100 and (log["air_density_kgm3"] == RHO).all()
    joined = read_run(logs / "onboard" / "onboard_000_tracked.csv", required=WRENCH)
    assert result["tracking"]["rows"] == len(joined) >= live.sum() - 3
    assert (joined.meta["stage"], joined.meta["setup"]) == ("I", SETUP)
    # the predicted wrench logged is the model's own for that frame and command
    model = load_model(model_file)
    o = model.observation(joined)
    host_u = joined.matrix([f"host_{c}" for c in CONTROLS])
    pred = joined.matrix([f"pred_{c}" for c in WRENCH])
    np.testing.assert_allclose(model.predict(o, host_u), pred, rtol=1e-6, atol=1e-6)
    rc = cli.main(
        [
            "evaluate",
            str(model_file),
            str(logs / "onboard"),
            "--role",
            "tracking",
            "--json",
            str(tmp_path / "eval.json"),
        ]
    )
    assert rc == 0
    result = json.loads((tmp_path / "eval.json").read_text())
    overall = result["overall"]
    assert overall["n_samples"] == len(joined) and np.isfinite(overall["rmse"])
    assert list(result["per_speed"]["10"]["per_stage"]) == ["I"]


def in_process(trained, timing, *, wire_float32: bool, n: int, rho_kgm3: float | None = RHO):
    """The onboard loop's in-process reference with the controller file of the serial run."""
    from tusk.controller import ControllerSetup
    from tusk.io.device.tunnel_plant import TunnelPlant, tunnel_from_options
    from tusk.io.host.pipeline import for_device
    from tusk.io.logs.inprocess import track_in_process
    from tusk.learning import load_model
    from tusk.tracking.setups import setup_speed_mps

    _, model_file, setup_file = trained
    setup = read_run(setup_file)
    model = load_model(model_file)
    tunnel, schedule, _ = tunnel_from_options(seed=SEED, rate_hz=RATE_HZ, setup=setup)
    limits = ([-25.0] * 4, [25.0] * 4)
    setup_file_controller = ControllerSetup.from_toml(trained[0] / "controller.toml")
    flown = for_device(
        setup_file_controller, lower_deg=limits[0], upper_deg=limits[1], trim_deg=[0.0] * 4
    )
    controller = flown.controller(
        model, flown.target_for(setup), speed_mps=setup_speed_mps(setup), rate_hz=RATE_HZ
    )
    return track_in_process(
        TunnelPlant(tunnel, schedule),
        controller,
        n_samples=n,
        rho_kgm3=rho_kgm3,
        timing=timing,
        wire_float32=wire_float32,
        limits_deg=limits,
    )


@pytest.mark.slow
def test_serial_path_is_the_in_process_loop_with_the_serial_timing(trained, serial_run):
    """One controller file, the same commands: the serial loop and its in-process replay (the
    closed loop of tusk.tracking with the serial run's timing and the wire's rounding)."""
    from tusk.io.logs.inprocess import compare, serial_timing

    logs, _ = serial_run
    joined = read_run(logs / "onboard" / "onboard_000_tracked.csv")
    timing = serial_timing(joined, read_run(logs / "tunnel" / "tunnel_000.csv"))
    ref = in_process(trained, timing, wire_float32=True, n=len(timing.processed))
    c = compare(joined, ref)
    assert c["n_samples"] == len(joined)
    assert c["host_max_abs_diff_deg"] == 0.0 and c["applied_max_abs_diff_deg"] == 0.0
    assert c["balance_rms_diff"] == 0.0


def tracking_reference(trained):
    """tusk.tracking's own closed loop on the same set-up, seed and model, in the joined
    run's conventions: the target at each row's own sample, ``host_u_*`` the command computed
    from that sample (the next row's ``u_*_deg``)."""
    tracking = pytest.importorskip("tusk.tracking")
    from tusk.controller import ControllerSetup
    from tusk.learning import load_model
    from tusk.runs import TIME, Run

    _, model_file, setup_file = trained
    setup = read_run(setup_file)
    controller = ControllerSetup.from_toml(trained[0] / "controller.toml")
    run = tracking.track_run(load_model(model_file), setup, seed=SEED, controller=controller)
    data = dict(run.data)
    for c in CONTROLS:
        data[f"host_{c}"] = np.append(run[c][1:], np.nan)
    target = controller.target_for(setup)  # the file's rule: attitude
    data.update(zip(TARGETS, np.array([target.at(t) for t in run[TIME]]).T, strict=True))
    return Run({k: v[:-1] for k, v in data.items()}, dict(run.meta))


@pytest.mark.slow
def test_the_in_process_reference_is_tusk_tracking(trained, controller_file):
    """With the nominal timing and the tunnel's own density, tusk.io.logs.inprocess is the
    closed loop of tusk.tracking (which records 6 decimals)."""
    ref = tracking_reference(trained)
    n = len(read_run(trained[2]))
    mine = in_process(trained, None, wire_float32=False, n=n, rho_kgm3=None)
    common = np.intersect1d(np.round(mine["t_s"], 9), np.round(ref["t_s"], 9))
    assert len(common) == len(ref) == n - 2
    rows_mine = np.isin(np.round(mine["t_s"], 9), common)
    for c in (*CONTROLS, *WRENCH, "probe0_p1_pa"):
        np.testing.assert_allclose(mine[c][rows_mine], ref[c], rtol=0, atol=1e-6, err_msg=c)


@pytest.mark.slow
def test_serial_tracking_matches_nominal_in_process_tracking(trained, serial_run):
    """Serial vs tusk.tracking: the timing (late and skipped frames) and the density (the
    onboard's fixed --rho, the tunnel's own in process) differ; the tracking RMSE agrees."""
    from tusk.io.logs.inprocess import compare, serial_timing

    logs, _ = serial_run
    joined = read_run(logs / "onboard" / "onboard_000_tracked.csv")
    timing = serial_timing(joined, read_run(logs / "tunnel" / "tunnel_000.csv"))
    off = timing.off_nominal() / len(timing.processed)
    if off > NOMINAL_MAX_OFF:
        pytest.skip(
            f"the machine was too loaded: {100 * off:.1f} % of the samples had "
            f"off-nominal timing (the 2 % tolerance holds up to "
            f"{100 * NOMINAL_MAX_OFF:.0f} %); the exact replay test still ran"
        )
    c = compare(joined, tracking_reference(trained))
    assert c["n_samples"] >= len(joined) - 2
    assert c["rmse_rel_diff"] <= NOMINAL_RMSE_TOL, c


@pytest.mark.slow
def test_ctrl_c_ends_onboard_cleanly_with_statistics(trained, tmp_path):
    root, model_file, _ = trained
    server = PtyProcess.tunnel("--rate", "100", "--config", "ideal", "--alpha", "2")
    port = server.start()
    try:
        onboard = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tusk.cli",
                "onboard",
                "--port",
                port,
                "--model",
                str(model_file),
                "--log",
                str(tmp_path),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 30
        log = tmp_path / "onboard_000.csv"
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20000):
            time.sleep(0.1)  # running: rows are flushed while it runs
        onboard.send_signal(signal.SIGINT)
        out, err = onboard.communicate(timeout=20)
    finally:
        served = server.stop()
    assert onboard.returncode == 0, err
    assert "air density 1.2041 kg/m^3" in out and "default" in out, out
    assert "ticks in" in out and "compute p50" in out and "allocation:" in out, out
    run = read_run(log)
    stats = json.loads(log.with_suffix(".json").read_text())["loop_stats"]
    assert stats["ticks"] == len(run)
    assert "stop" in [e["kind"] for e in stats["events"]], stats["events"]
    assert "1 run(s)" in served

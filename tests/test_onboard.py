"""The onboard wiring without a serial link: the tunnel as a plant (schedule, run start on
arming), the pipeline compute (trim while not live, run time from the device counter, dt,
allocator reset), the join with the tunnel's log, the in-process reference's timing, and the
options of `tusk onboard` and `tusk tunnel serve`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import cli
from tusk.allocation import Allocator
from tusk.controller import WrenchController, WrenchTarget
from tusk.errors import ConfigError, RunFormatError
from tusk.io import protocol as P
from tusk.io.device.tunnel_plant import RigSchedule, TunnelPlant, tunnel_from_options
from tusk.io.host.pipeline import EXTRAS, OnboardCompute, for_device
from tusk.io.logs.inprocess import Timing, track_in_process
from tusk.io.logs.join import (
    join_balance,
    next_log_path,
    run_rows,
    tracking_metrics,
    write_tracked,
)
from tusk.runs import CONTROLS, PROBE_PORTS, TAPS, TARGETS, WRENCH, Run, read_campaign
from tusk.tunnel import VirtualTunnel

ARMED, FAILSAFE, WATCHDOG = int(P.Status.ARMED), int(P.Status.FAILSAFE), int(P.Status.WATCHDOG)
LIVE = ARMED


# -- the rig schedule ---------------------------------------------------------------------
def test_schedule_interpolates_and_holds_its_ends():
    s = RigSchedule([0.01, 0.02], [[0.0, 1.0, 10.0, 0.1], [2.0, 3.0, 30.0, 0.3]])
    assert s.at(0.015) == pytest.approx(
        {"rig_alpha_deg": 1.0, "rig_beta_deg": 2.0, "gust_yaw_deg": 20.0, "gust_x_m": 0.2}
    )
    assert s.at(0.0)["rig_alpha_deg"] == 0.0 and s.at(5.0)["gust_yaw_deg"] == 30.0
    c = RigSchedule.constant(rig_alpha_deg=4.0, gust_yaw_deg=20.0)
    assert c.at(123.0) == {
        "rig_alpha_deg": 4.0,
        "rig_beta_deg": 0.0,
        "gust_yaw_deg": 20.0,
        "gust_x_m": 0.0,
    }


def test_schedule_from_a_run_and_its_errors():
    run = Run(
        {
            "t_s": np.array([0.01, 0.02]),
            "rig_alpha_deg": np.array([1.0, 2.0]),
            "rig_beta_deg": np.zeros(2),
        }
    )
    s = RigSchedule.from_run(run)
    assert s.at(0.02)["rig_alpha_deg"] == 2.0 and s.at(0.02)["gust_yaw_deg"] == 0.0  # parked
    with pytest.raises(RunFormatError, match="rig_beta_deg"):
        RigSchedule.from_run(Run({"t_s": np.zeros(1), "rig_alpha_deg": np.zeros(1)}))
    with pytest.raises(ConfigError, match="strictly"):
        RigSchedule([0.0, 0.0], np.zeros((2, 4)))


# -- the tunnel plant ---------------------------------------------------------------------
class FakeDevice:
    """What TunnelPlant reads from the emulator: ``core.safety.status``."""

    def __init__(self) -> None:
        self.core = type("Core", (), {})()
        self.core.safety = type("Safety", (), {"status": FAILSAFE})()


def ideal_tunnel(seed: int = 2) -> VirtualTunnel:
    return VirtualTunnel("ideal", seed=seed, speed_mps=10.0, sample_rate_hz=100.0)


SCHEDULE = RigSchedule([0.01, 0.5], [[2.0, 0.0, 0.0, 0.0], [6.0, 2.0, 20.0, 0.05]])


def test_plant_idles_until_armed_then_runs_as_a_freshly_reset_tunnel():
    device = FakeDevice()
    plant = TunnelPlant(ideal_tunnel(), SCHEDULE)
    plant.bind(device)
    for _ in range(5):  # not armed: idle at the start, servos at trim, no run
        row = plant.step(np.zeros(4))
        assert row["run_t_s"] == 0.0 and row["rig_alpha_deg"] == 2.0 and "t_s" not in row
    device.core.safety.status = LIVE
    u = [np.array([1.0, -1.0, 2.0, 0.5]) * k for k in range(1, 8)]
    served = [plant.step(np.zeros(4)), *(plant.step(x) for x in u)]
    # the same run in process: reset at the schedule's start, the same inputs
    ref = ideal_tunnel()
    ref.reset(u_deg=np.zeros(4), **SCHEDULE.at(0.0))
    expected = [
        ref.step(x, **SCHEDULE.at((j + 1) / 100.0)) for j, x in enumerate([np.zeros(4), *u])
    ]
    for j, (a, b) in enumerate(zip(served, expected, strict=True)):
        assert a["run_t_s"] == pytest.approx((j + 1) / 100.0)
        for c in (*PROBE_PORTS, *TAPS, *WRENCH, "rig_alpha_deg", "applied_la_deg"):
            assert a[c] == b[c], (j, c)


def test_plant_continues_after_a_watchdog_and_restarts_after_a_new_session():
    device = FakeDevice()
    plant = TunnelPlant(ideal_tunnel(), SCHEDULE)
    plant.bind(device)
    device.core.safety.status = LIVE
    plant.step(np.zeros(4))
    plant.step(np.zeros(4))
    device.core.safety.status = ARMED | FAILSAFE | WATCHDOG
    assert plant.step(np.zeros(4))["run_t_s"] == pytest.approx(0.03)
    device.core.safety.status = LIVE  # re-armed: the same run goes on
    row = plant.step(np.zeros(4))
    assert (row["run_t_s"], row["run_index"]) == (pytest.approx(0.04), 0.0)
    device.core.safety.status = FAILSAFE  # a new session (HELLO) or DISARM
    plant.step(np.zeros(4))
    device.core.safety.status = LIVE
    row = plant.step(np.zeros(4))
    assert (row["run_t_s"], row["run_index"]) == (pytest.approx(0.01), 1.0)


def test_plant_without_a_device_starts_at_once():
    plant = TunnelPlant(ideal_tunnel(), SCHEDULE)
    assert plant.step(np.zeros(4))["run_t_s"] == pytest.approx(0.01)


def test_tunnel_options_take_the_setup_speed_unless_given():
    setup = Run(
        {"t_s": np.array([0.01]), "rig_alpha_deg": np.zeros(1), "rig_beta_deg": np.zeros(1)},
        {"tunnel_speed_mps": 14.0},
    )
    _, schedule, speed = tunnel_from_options(config="ideal", rate_hz=100.0, setup=setup)
    assert speed == 14.0 and schedule is not None
    tunnel, schedule, speed = tunnel_from_options(config="ideal", speed_mps=7.0, setup=setup)
    assert speed == 7.0 == tunnel.speed_mps and tunnel.sample_rate_hz == 400.0
    assert tunnel_from_options(config="ideal")[1:] == (None, 10.0)


# -- the pipeline compute -----------------------------------------------------------------
class LinearModel:
    """o = the first six pressures / 10 and the taps; A = 0.1 o[:6] padded, B fixed."""

    B = np.vstack([np.eye(4), np.zeros((2, 4))])

    def __init__(self) -> None:
        self.calls = 0

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        self.calls += 1
        p = np.asarray(pressures_pa, dtype=float)
        if not np.isfinite(p).all():
            return np.full(13, np.nan)
        return np.concatenate([p[:6] / 10.0, np.asarray(taps_pa, dtype=float)])

    def affine_terms(self, o):
        return 0.1 * np.asarray(o)[:6], self.B


def frame(seq: int, status: int, p: float = 1.0) -> P.Sensor:
    return P.Sensor(seq, 2500 * seq, (p,) * 10, (0.0,) * 7, (0.0,) * 4, 0, status)


def make_compute(target=None, *, rate=150.0, trim=(0.0,) * 4):
    model = LinearModel()
    alloc = Allocator(
        model, limits={"lb": -25, "ub": 25, "rate": rate}, l0=1e-6, l1=1e-6, u_trim=trim
    )
    ctrl = WrenchController(model, alloc, target)
    return OnboardCompute(ctrl, rate_hz=100.0, rho_kgm3=1.2, trim_deg=trim), model


Y = WrenchTarget([0.0, 0.05], [[10, 10, 10, 10, 0, 0], [-10, -10, -10, -10, 0, 0]])


def test_compute_sends_trim_until_live_and_starts_the_run_at_the_first_live_frame():
    compute, model = make_compute(Y, trim=(1.0, 0.0, 0.0, 0.0))
    u, extras = compute(frame(7, FAILSAFE))
    assert list(u) == [1.0, 0, 0, 0] and extras["run_t_s"] == 0.0 and extras["alloc_status"] == -1
    assert list(extras) == list(EXTRAS) and extras["air_density_kgm3"] == 1.2
    assert compute.controller.status_counts == {}  # the controller was not stepped
    u, extras = compute(frame(8, ARMED))
    assert extras["run_t_s"] == pytest.approx(0.01) and compute.start_seq == 8
    # rate limit 150 deg/s over one 10 ms period, from trim: 1.5 deg toward 10 (la from 1)
    np.testing.assert_allclose(u, [2.5, 1.5, 1.5, 1.5], atol=1e-9)
    assert extras["target_Fx_n"] == 10 and extras["alloc_saturated"] == 1.0
    np.testing.assert_allclose(
        [extras[f"pred_{c}"] for c in WRENCH], 0.1 * np.full(6, 0.1) + LinearModel.B @ u
    )


def test_compute_dt_follows_the_device_counter_and_run_time_its_samples():
    compute, _ = make_compute(Y)
    compute(frame(0, FAILSAFE))
    u1, _ = compute(frame(1, ARMED))
    u2, e2 = compute(frame(4, ARMED))  # two frames skipped: 30 ms since the last command
    np.testing.assert_allclose(u2[:4] - u1[:4], 4.5, atol=1e-9)
    assert e2["run_t_s"] == pytest.approx(0.04)
    _, e3 = compute(frame(6, ARMED))  # 0.06 s: past the target's switch at 0.05 s
    assert e3["target_Fx_n"] == -10


def test_compute_resumes_a_run_after_a_watchdog_and_restarts_after_a_new_session():
    compute, _ = make_compute(Y)
    compute(frame(0, FAILSAFE))
    compute(frame(1, ARMED))
    compute(frame(2, ARMED))
    u, e = compute(frame(3, ARMED | FAILSAFE | WATCHDOG))
    assert list(u) == [0.0] * 4 and e["run_t_s"] == pytest.approx(0.03)
    u, e = compute(frame(4, ARMED))  # re-armed: same run, the allocator restarts from trim
    assert e["run_t_s"] == pytest.approx(0.04) and e["run_index"] == 0
    np.testing.assert_allclose(u[:4], 1.5, atol=1e-9)
    compute(frame(5, FAILSAFE))
    _, e = compute(frame(6, ARMED))
    assert e["run_t_s"] == pytest.approx(0.01) and e["run_index"] == 1


def test_compute_holds_the_trim_wrench_without_a_target_and_logs_bad_frames_finite():
    compute, _ = make_compute(None)
    compute(frame(0, FAILSAFE))
    u, e = compute(frame(1, ARMED, p=float("nan")))  # no trim wrench in this frame: wait
    assert list(u) == [0.0] * 4 and e["alloc_status"] == -1 and e["obs_valid"] == 0
    u, e = compute(frame(2, ARMED, p=2.0))
    assert e["run_t_s"] == pytest.approx(0.02)  # the run started at frame 1
    np.testing.assert_allclose([e[c] for c in TARGETS], 0.1 * np.full(6, 0.2))
    np.testing.assert_allclose(u, 0.0, atol=1e-6)  # trim already meets it
    u, e = compute(frame(3, ARMED, p=float("nan")))
    assert e["obs_valid"] == 0.0 and all(np.isfinite(list(e.values())))
    assert np.isfinite(u).all()


def test_the_set_up_on_a_device_takes_its_limits_and_trim():
    from tusk.controller import ControllerSetup

    setup = ControllerSetup(weights_rule="fixed", rate_dps=90, lower_deg=[-30, -20, -10, -25])
    flown = for_device(
        setup,
        lower_deg=[-20, -20, -15, -10],
        upper_deg=[20, 20, 15, 10],
        trim_deg=[0, 0, 1, 0],
    )
    alloc = flown.allocator(LinearModel())
    # the tighter of the set-up's and the device's limits; the device's trim
    assert alloc.lb.tolist() == [-20, -20, -10, -10] and alloc.ub.tolist() == [20, 20, 15, 10]
    assert alloc.rate.tolist() == [90] * 4
    assert alloc.u_prev.tolist() == [0, 0, 1, 0] and alloc.backend_name == "box"


# -- the join with the tunnel's log -------------------------------------------------------
def onboard_log(n: int = 6) -> Run:
    seq = np.arange(100, 100 + n, dtype=float)
    run_t = np.where(seq >= 102, (seq - 101) * 0.01, 0.0)
    data = {
        "t_s": 0.003 + 0.01 * np.arange(n),
        "seq": seq,
        "run_t_s": run_t,
        "run_index": np.zeros(n),
        "status": np.full(n, float(ARMED)),
        **{c: np.full(n, 1.0 + i) for i, c in enumerate(CONTROLS)},
        **{c: np.full(n, 5.0) for c in TARGETS},
        "air_density_kgm3": np.full(n, 1.2),
    }
    return Run(data, {"role": "tracking", "sample_rate_hz": 100.0, "air_density_kgm3": 1.2})


def tunnel_log(seqs) -> Run:
    seq = np.asarray(seqs, dtype=float)
    data = {
        "t_s": seq * 0.01,
        "seq": seq,
        "status": np.full(len(seq), 1.0),
        **{c: seq * 0.1 for c in CONTROLS},
        **{c: 5.0 + (seq - 100) for c in WRENCH},
        "air_density_kgm3": np.full(len(seq), 1.19),
        "tunnel_speed_mps": np.full(len(seq), 9),
    }
    return Run(data, {"sample_rate_hz": 100.0})


def test_join_matches_rows_by_seq_and_renames_what_collides():
    joined = join_balance(onboard_log(), tunnel_log(range(95, 105)))
    assert joined["seq"].tolist() == [102, 103, 104]  # run rows the tunnel log holds
    assert joined.meta["join"]["unmatched"] == 1 and joined.meta["tunnel_speed_mps"] == 9
    np.testing.assert_allclose(joined["t_s"], [0.01, 0.02, 0.03])
    np.testing.assert_allclose(joined["u_la_deg"], [10.2, 10.3, 10.4])  # the tunnel's input
    assert joined["host_u_ra_deg"].tolist() == [2.0] * 3  # what the host sent
    assert joined["Fz_n"].tolist() == [7.0, 8.0, 9.0]
    assert joined["air_density_kgm3"][0] == 1.2 and joined["tunnel_air_density_kgm3"][0] == 1.19
    assert "tunnel_status" in joined and joined.role == "tracking"
    m = tracking_metrics(joined)
    assert m["rmse_per_channel"][2] == pytest.approx(np.sqrt((4 + 9 + 16) / 3))
    assert m["rmssd_per_input"] == pytest.approx([0.1] * 4)


def test_join_errors_name_the_problem():
    with pytest.raises(RunFormatError, match="no sample matches"):
        join_balance(onboard_log(), tunnel_log(range(0, 50)))
    never = onboard_log().with_columns(run_t_s=np.zeros(6))
    with pytest.raises(RunFormatError, match="never went live"):
        run_rows(never)
    with pytest.raises(RunFormatError, match="Fx_n"):
        join_balance(onboard_log(), Run({"t_s": np.ones(1), "seq": np.ones(1)}))


def test_tracked_runs_make_the_log_folder_a_campaign(tmp_path):
    assert next_log_path(tmp_path, "onboard").name == "onboard_000.csv"
    (tmp_path / "onboard_000.csv").write_text("t_s\n0\n")
    (tmp_path / "onboard_x.csv").write_text("t_s\n0\n")
    log = next_log_path(tmp_path, "onboard")
    assert log.name == "onboard_001.csv"
    write_tracked(join_balance(onboard_log(), tunnel_log(range(95, 110))), log)
    campaign = read_campaign(tmp_path)
    assert [r.name for r in campaign.runs] == ["onboard_001_tracked"]
    assert campaign.runs[0].role == "tracking" and campaign.runs[0].meta["tunnel_speed_mps"] == 9


# -- the in-process reference -------------------------------------------------------------
class RecordingPlant:
    """Pressures from the sample index; records the command of every step."""

    rate_hz = 100.0
    trim_deg = np.zeros(4)

    def __init__(self) -> None:
        self.inputs = []

    def step(self, u):
        self.inputs.append(np.array(u, dtype=float))
        row = {c: 1.0 for c in (*PROBE_PORTS, *TAPS)}
        row.update({c: 0.0 for c in (*WRENCH, *CONTROLS)}, air_density_kgm3=1.2)
        return row


def test_in_process_nominal_timing_applies_each_command_one_sample_later():
    compute, _ = make_compute(Y)
    plant = RecordingPlant()
    run = track_in_process(plant, compute.controller, n_samples=4)
    host = run.matrix([f"host_{c}" for c in CONTROLS])
    assert plant.inputs[0].tolist() == [0.0] * 4
    np.testing.assert_array_equal(np.array(plant.inputs[1:]), host[:-1])
    np.testing.assert_allclose(host[:, 0], [1.5, 3.0, 4.5, 6.0])  # 1.5 deg per 10 ms


def test_in_process_replays_skipped_frames_and_late_commands():
    compute, _ = make_compute(WrenchTarget.constant([10, 10, 10, 10, 0, 0]))
    plant = RecordingPlant()
    timing = Timing(np.array([True, False, True, True, True]), np.array([-1, 0, 0, 2, 2]))
    assert timing.off_nominal() == 3
    run = track_in_process(plant, compute.controller, n_samples=5, timing=timing)
    host = run["host_u_la_deg"]
    # sample 1 skipped: no controller step (logged as trim, what the host sends while the
    # device is not live); sample 2 then has 20 ms of rate (3 deg)
    np.testing.assert_allclose(host, [1.5, 0.0, 4.5, 6.0, 7.5])
    applied = [x[0] for x in plant.inputs]
    np.testing.assert_allclose(applied, [0.0, 1.5, 1.5, 4.5, 4.5])  # command 3 came late


# -- the emulator's hook and log -----------------------------------------------------------
def test_emulator_binds_the_plant_and_logs_the_device_state(tmp_path):
    import time

    from tusk.io import OnboardLoop, SerialLink
    from tusk.io.device import DeviceEmulator, StandInPlant
    from tusk.runs import read_run

    class Bound(StandInPlant):
        def bind(self, device):
            self.device = device

    plant = Bound()
    log = tmp_path / "device.csv"
    with DeviceEmulator(plant, log_path=log) as emu:
        assert plant.device is emu
        with SerialLink(emu.start()) as link:
            OnboardLoop(link, lambda f: ((1.0, 0.0, 0.0, 0.0), {})).run(duration_s=0.3)
            time.sleep(0.03)
    run = read_run(log, required=["status", "last_cmd_seq"])
    live = (run["status"].astype(int) & (ARMED | FAILSAFE)) == ARMED
    assert live.sum() > 20 and (run["u_la_deg"][live] == 1.0).all()
    assert (np.diff(run["last_cmd_seq"][live]) >= 0).all() and run["last_cmd_seq"][live][0] > 0


# -- command-line options ------------------------------------------------------------------
def test_density_default_is_printed_and_options_override_it(capsys):
    from tusk.commands.onboard import air_density

    class A:
        rho = air_temp = static_pa = None

    rho, how = air_density(A())
    assert rho == pytest.approx(1.2041, abs=1e-4) and "default" in how
    a = A()
    a.air_temp, a.static_pa = 30.0, 95000.0
    assert air_density(a)[0] == pytest.approx(95000 / (287.05 * 303.15))
    a = A()
    a.rho = 5.0
    with pytest.raises(ConfigError, match="not an air density"):
        air_density(a)


def test_cli_option_errors(tmp_path, capsys):
    rc = cli.main(["onboard", "--port", "/dev/null", "--model", "m", "--balance-log", "x"])
    assert rc == 2 and "needs --log" in capsys.readouterr().err
    rc = cli.main(["tunnel", "serve", "--pty", "--setup", "s.csv", "--alpha", "3"])
    assert rc == 2 and "not both" in capsys.readouterr().err
    rc = cli.main(
        [
            "onboard",
            "--port",
            str(tmp_path / "none"),
            "--model",
            str(tmp_path / "none.safetensors"),
        ]
    )
    assert rc == 2 and "none.safetensors" in capsys.readouterr().err


def test_serve_prints_the_pty_and_its_counters(tmp_path, capsys):
    rc = cli.main(
        [
            "tunnel",
            "serve",
            "--pty",
            "--config",
            "ideal",
            "--rate",
            "100",
            "--alpha",
            "3",
            "--duration",
            "0.3",
            "--log",
            str(tmp_path),
            "--json",
            str(tmp_path / "s.json"),
        ]
    )
    out = capsys.readouterr()
    assert rc == 0 and out.out.startswith("PTY /dev/")
    assert "rig_alpha_deg 3" in out.err and "tunnel_000.csv" in out.err
    stats = json.loads((tmp_path / "s.json").read_text())
    assert stats["frames"] >= 20 and stats["runs"] == 0  # nobody armed it


def test_loop_reports_only_what_happened_while_it_ran():
    import time

    from tusk.io import OnboardLoop, SerialLink
    from tusk.io.device import DeviceEmulator, StandInPlant

    with DeviceEmulator(StandInPlant()) as emu, SerialLink(emu.start()) as link:
        time.sleep(0.1)  # frames pile up (a warm-up, say); the first read skips them
        link.read_sensor(0.5)
        before = link.stats.skipped
        assert before >= 10
        loop = OnboardLoop(link, lambda f: ((0.0,) * 4, {}))
        stats = loop.run(max_ticks=20)
    assert stats.skipped_frames == link.stats.skipped - before < before

"""The Python device emulator's own features: its plant log, plant errors, the foreground
server and ``python -m tusk.io``."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from tusk.errors import ConfigError
from tusk.io import OnboardLoop, SerialLink
from tusk.io import protocol as P
from tusk.io.device import DeviceEmulator, StandInPlant, serve_pty
from tusk.runs import PROBE_PORTS, read_run


def test_emulator_logs_what_the_plant_saw_and_did(tmp_path):
    log = tmp_path / "device.csv"
    with DeviceEmulator(StandInPlant(seed=1), log_path=log) as emu:
        with SerialLink(emu.start()) as link:
            OnboardLoop(link, lambda f: ((4.0, -4.0, 2.0, 0.0), {})).run(max_ticks=160)
            time.sleep(0.03)  # a few samples after the loop's DISARM
    run = read_run(log, required=["u_la_deg", "applied_la_deg", *PROBE_PORTS])
    assert run.meta["sample_rate_hz"] == 400.0
    live = run["u_la_deg"] == 4.0
    assert live.sum() >= 60 and run["u_la_deg"][0] == 0.0 == run["u_la_deg"][-1]  # boot, disarm
    # the stand-in servo lags the command (30 ms time constant) and settles on it
    assert run["applied_la_deg"][live][0] < 1.0 and run["applied_la_deg"][live][-5] > 3.9
    assert (np.diff(run["seq"]) == 1).all()


class BrokenPlant:
    def step(self, u_cmd_deg):
        return {"probe0_p1_pa": 1.0}


def test_a_plant_without_sensor_columns_is_reported():
    emu = DeviceEmulator(BrokenPlant())
    emu.start()
    time.sleep(0.05)
    with pytest.raises(ConfigError, match="plant.step.*sensor columns missing"):
        emu.stop()


def test_serve_pty_prints_the_path_and_serves(tmp_path):
    out = io.StringIO()
    link_path = tmp_path / "ttyTUNNEL"
    result = {}

    def serve():
        result["stats"] = serve_pty(
            StandInPlant(), rate_hz=200.0, link_path=link_path, duration_s=0.6, stream=out
        )

    thread = threading.Thread(target=serve)
    thread.start()
    deadline = time.monotonic() + 5
    while not out.getvalue() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert out.getvalue() == f"PTY {link_path}\n"
    with SerialLink(link_path) as link:
        frame = link.read_sensor(0.5)
        assert link.device.sensor_period_us == 5000 and isinstance(frame, P.Sensor)
    thread.join()
    # it served (the frame read above) and removed its link; how many frames 0.6 s gives
    # depends on the machine: speed belongs in benchmarks/
    assert result["stats"].frames >= 1 and not link_path.exists()


def test_module_entry_point_serves_until_terminated():
    proc = subprocess.Popen(
        [sys.executable, "-m", "tusk.io", "--rate", "300", "--watchdog-ms", "40"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        path = proc.stdout.readline().split()[1]
        with SerialLink(path) as link:
            link.read_sensor(1.0)
            assert (link.device.watchdog_ms, link.device.sensor_period_us) == (40, 3333)
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert json.loads(out)["frames"] > 0

"""Fault injection over a real pty with the firmware's C code as the peer: corrupted bytes in
both directions, a host stall, an unplug and replug, a missing or busy port."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from tusk.errors import LinkError
from tusk.io import OnboardLoop, SerialLink, cpeer
from tusk.io import protocol as P
from tusk.runs import read_run

from .test_io_pty import WATCHDOG_MS, build_firmware_or_skip, collect, genuine, sensors

FAULTS = ["flip", "drop", "partial", "garbage"]


@pytest.fixture(scope="session")
def firmware(tmp_path_factory):
    return build_firmware_or_skip(tmp_path_factory)


def corrupt(wire: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """The host-side twin of the peer's --fault modes; "garbage" replaces the frame by 1..40
    random bytes (zeros included) between two good frames."""
    if kind == "garbage":
        return rng.integers(0, 256, size=int(rng.integers(1, 41)), dtype=np.uint8).tobytes()
    wire = bytearray(wire)
    at = int(rng.integers(0, len(wire)))
    if kind == "flip":
        wire[at] ^= 1 << int(rng.integers(0, 8))
    elif kind == "drop":
        del wire[at]
    else:  # partial
        del wire[int(rng.integers(1, len(wire) - 1)) :]  # the delimiter goes too
    return bytes(wire)


@pytest.mark.parametrize("fault", FAULTS)
def test_corrupted_device_frames_are_never_accepted_and_the_loop_goes_on(
    firmware, tmp_path, fault
):
    bad = []

    def compute(frame):
        if not genuine(frame):
            bad.append(frame)
        return (1.0, 1.0, 1.0, 1.0), {}

    log = tmp_path / "faults.csv"
    with cpeer.CPeer(firmware["peer"], fault=fault, fault_every=3, seed=7) as peer:
        with SerialLink(peer.path) as link:
            stats = OnboardLoop(link, compute, log_path=log, rearm=True).run(max_ticks=60)
    assert bad == []
    # every third frame is damaged, and a partial frame or trailing garbage takes the next
    # one with it: at least a third of the frames get through, and the loop goes on
    assert stats.ticks == 60
    assert stats.corrupted_frames >= 10 and stats.lost_frames >= 10
    run = read_run(log)
    assert len(run) == stats.ticks
    assert 0 < run["corrupted"].sum() <= stats.corrupted_frames  # on the ticks they preceded


@pytest.mark.parametrize("fault", FAULTS)
def test_corrupted_commands_are_never_applied(firmware, fault):
    rng = np.random.default_rng(3)
    poison = (-7.0, -7.0, -7.0, -7.0)
    with cpeer.CPeer(firmware["peer"], watchdog_ms=500) as peer, SerialLink(peer.path) as link:
        ref = link.read_sensor(0.5).seq
        frames = []
        for i in range(1, 41):
            link.send(P.Command(i, (0.1 * i, 0.0, 0.0, 0.0), P.CommandFlag.ARM, ref))
            bad = P.Command(1000 + i, poison, P.CommandFlag.ARM, ref)
            link.send_raw(corrupt(P.encode(bad), fault, rng))
            frames += link.read_frames(0.005)
            ref = max([ref] + [f.seq for f in sensors(frames)])
        # a lone delimiter ends whatever partial packet is pending; then one clean command
        link.send_raw(b"\x00")
        link.send(P.Command(100, (3.0, 2.0, 1.0, 0.0), P.CommandFlag.ARM, ref))
        frames += collect(link, 0.1)
    got = sensors(frames)
    sent = {i: (np.float32(0.1 * i), 0.0, 0.0, 0.0) for i in range(1, 41)}
    # every state the device reports comes from a good command (or trim before the first)
    assert all(
        f.last_cmd_seq in sent
        and f.servo_deg == sent[f.last_cmd_seq]
        or f.last_cmd_seq in (0, 100)
        for f in got
    )
    assert all(f.servo_deg != poison for f in got)
    assert got[-1].last_cmd_seq == 100 and got[-1].servo_deg == (3.0, 2.0, 1.0, 0.0)
    assert got[-1].rx_bad >= 10
    rejected = {f.code for f in frames if isinstance(f, P.Error)}
    assert rejected and rejected <= {
        P.ErrorCode.CRC,
        P.ErrorCode.COBS,
        P.ErrorCode.LENGTH,
        P.ErrorCode.TYPE,
        P.ErrorCode.VERSION,
    }


def test_host_stall_recovers_to_the_newest_frame_and_is_logged(firmware, tmp_path):
    ticks = []

    def compute(frame):
        ticks.append(frame.seq)
        if len(ticks) == 60:
            time.sleep(0.2)  # the host stalls for 200 ms
        return (2.0, 2.0, 2.0, 2.0), {}

    log = tmp_path / "stall.csv"
    with cpeer.CPeer(firmware["peer"], watchdog_ms=WATCHDOG_MS) as peer:
        with SerialLink(peer.path) as link:
            stats = OnboardLoop(link, compute, log_path=log, rearm=True).run(max_ticks=160)
    run = read_run(log)
    seq = run["seq"]
    jump = int(np.argmax(np.diff(seq)))
    # the stall let at least 100 ms of frames (at 400 Hz) pass even on a loaded machine; the
    # next tick skipped all of them and took the newest, so the backlog was not worked through
    assert jump == 59 and seq[60] - seq[59] >= 40
    assert run["skipped"][60] == seq[60] - seq[59] - 1 and run["lost"][60] == 0
    assert seq[61] - seq[60] <= 2
    assert np.median(np.diff(seq[70:])) == 1  # and the loop is back to one tick per frame
    kinds = [e["kind"] for e in stats.events]
    stall = [e for e in stats.events if e["kind"] == "stall"]
    assert len(stall) >= 1 and "skipping" in stall[0]["detail"]
    assert run["t_s"][60] - run["t_s"][59] >= 0.19
    # 200 ms without commands tripped the 50 ms watchdog; the loop logged it and re-armed
    assert "failsafe" in kinds and run["failsafe"][60] == 1
    assert run["armed"][-1] == 1 and run["failsafe"][-1] == 0
    assert stats.missed_deadlines >= 1 and stats.skipped_frames >= 39


def test_device_unplugged_and_replugged_reconnects(firmware, tmp_path):
    path = tmp_path / "ttyTUSK0"  # a stable name, as /dev/serial/by-id/... is for a Teensy
    first = cpeer.CPeer(firmware["peer"], link=path)
    first.start()
    second = cpeer.CPeer(firmware["peer"], link=path)

    def unplug_and_replug():
        time.sleep(0.35)
        first.stop()  # the device and its path disappear
        time.sleep(0.3)
        second.start()

    log = tmp_path / "replug.csv"
    try:
        with SerialLink(path, reconnect_period_s=0.05) as link:
            thread = threading.Thread(target=unplug_and_replug)
            thread.start()
            stats = OnboardLoop(
                link, lambda f: ((1.0, 0.0, 0.0, 0.0), {}), log_path=log, rearm=True
            ).run(duration_s=1.3)
            thread.join()
    finally:
        first.stop()
        second.stop()
    kinds = [e["kind"] for e in stats.events]
    assert stats.disconnects == 1 and stats.reconnects == 1
    assert kinds.index("disconnect") < kinds.index("reconnect")
    assert stats.timeouts >= 1
    run = read_run(log)
    after = run["reconnects"] == 1
    assert after.sum() >= 50 and (~after).sum() >= 50
    assert run["seq"][after][0] < 40  # the new device counts from boot again
    assert run["armed"][-1] == 1  # re-armed after the new device booted in failsafe
    assert (np.diff(run["t_s"]) > 0).all()


def test_without_reconnect_an_unplug_raises(firmware):
    with cpeer.CPeer(firmware["peer"]) as peer, SerialLink(peer.path, reconnect=False) as link:
        link.read_sensor(0.5)
        peer.stop()
        with pytest.raises(LinkError, match="went away"):
            for _ in range(50):
                link.read_frames(0.02)


def test_missing_and_busy_ports_raise_link_error(firmware, tmp_path):
    with pytest.raises(LinkError, match="cannot open serial port .*no such|cannot open serial"):
        SerialLink(tmp_path / "absent", open_timeout_s=0.1)
    with cpeer.CPeer(firmware["peer"]) as peer, SerialLink(peer.path):
        with pytest.raises(LinkError, match="(?i)lock"):
            SerialLink(peer.path, open_timeout_s=0.1)  # exclusive: one host at a time


def test_device_stall_times_out_and_the_loop_resumes(firmware):
    with cpeer.CPeer(firmware["peer"], stall_at_s=0.3, stall_s=0.35) as peer:
        with SerialLink(peer.path) as link:
            loop = OnboardLoop(link, lambda f: ((1.0,) * 4, {}), rearm=True, frame_timeout_s=0.1)
            stats = loop.run(duration_s=1.0)
    kinds = [e["kind"] for e in stats.events]
    assert stats.timeouts >= 2 and "timeout" in kinds
    # after the stall the device's own watchdog had expired: failsafe, then re-armed
    assert "failsafe" in kinds and kinds.count("arm") == 2
    assert stats.ticks >= 150  # about 0.65 s of frames outside the stall

"""The host link over real pseudo-terminals, against both devices: the firmware's C code built by
gcc (firmware/host/peer.c) and the Python device emulator. Both report the same deterministic
sensor formula, so any value that went wrong on the way is caught:

    probe_pa[k] = 10 (k + 1) + 0.25 (seq mod 1000),   tap_pa[k] = -5 (k + 1) + servo_deg[k mod 4]
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from tusk.io import OnboardLoop, SerialLink, cpeer
from tusk.io import protocol as P
from tusk.io.device import DeviceEmulator
from tusk.io.device.safety import SafetyConfig
from tusk.runs import APPLIED, PROBE_PORTS, TAPS, read_run

RATE_HZ = 400.0
PERIOD_US = 2500
WATCHDOG_MS = 50


def build_firmware_or_skip(tmp_path_factory) -> dict:
    """firmware/host/ built by gcc, shared by the session (rebuilt only when a source is newer);
    skips the test where no C compiler exists."""
    if cpeer.find_compiler() is None:
        pytest.skip("no C compiler (gcc or cc): the firmware conformance tests compile firmware/")
    return cpeer.build(tmp_path_factory.getbasetemp() / "firmware")


@pytest.fixture(scope="session")
def firmware(tmp_path_factory):
    return build_firmware_or_skip(tmp_path_factory)


class FormulaPlant:
    """The C peer's simulated sensors, as a plant for the Python emulator (servos instant)."""

    def __init__(self) -> None:
        self.seq = 0

    def step(self, u_cmd_deg):
        k = np.arange(10)
        row = dict(
            zip(PROBE_PORTS, (10.0 * (k + 1) + 0.25 * (self.seq % 1000)).tolist(), strict=True)
        )
        servo = np.float32(u_cmd_deg)
        taps = np.float32(-5.0 * (np.arange(7) + 1)) + servo[np.arange(7) % 4]
        row.update(zip(TAPS, taps.astype(float).tolist(), strict=True))
        row.update(zip(APPLIED, servo.astype(float).tolist(), strict=True))
        self.seq += 1
        return row


def genuine(frame: P.Sensor) -> bool:
    """The frame carries exactly what the formula says for its seq and servos."""
    k = np.arange(10)
    probe = np.float32(10.0 * (k + 1) + 0.25 * (frame.seq % 1000))
    servo = np.float32(frame.servo_deg)
    taps = np.float32(-5.0 * (np.arange(7) + 1)) + servo[np.arange(7) % 4]
    return np.array_equal(np.float32(frame.probe_pa), probe) and np.array_equal(
        np.float32(frame.tap_pa), taps
    )


class Device:
    """Start/stop either device with the same options."""

    def __init__(self, kind: str, firmware, tmp_path) -> None:
        self.kind, self.firmware, self.tmp_path = kind, firmware, tmp_path
        self._running = None

    def start(self, *, limit: float = 25.0, clock_start_us: int = 0, link=None) -> str:
        if self.kind == "c":
            peer = cpeer.CPeer(
                self.firmware["peer"],
                link=link,
                rate=RATE_HZ,
                watchdog_ms=WATCHDOG_MS,
                limit=limit,
                clock_start_us=clock_start_us,
            )
            path = peer.start()
        else:
            safety = SafetyConfig((-limit,) * 4, (limit,) * 4, (0.0,) * 4, WATCHDOG_MS * 1000)
            peer = DeviceEmulator(
                FormulaPlant(), rate_hz=RATE_HZ, safety=safety, clock_start_us=clock_start_us
            )
            if link is not None:
                peer.link(link)
            path = peer.start()
        self._running = peer
        return path

    def stop(self) -> None:
        if self._running is not None:
            self._running.stop()
            self._running = None


@pytest.fixture(params=["c", "python"])
def device(request, tmp_path):
    firmware = request.getfixturevalue("firmware") if request.param == "c" else None
    dev = Device(request.param, firmware, tmp_path)
    yield dev
    dev.stop()


def collect(link, seconds: float) -> list[P.Frame]:
    frames, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        frames += link.read_frames(0.02)
    return frames


def collect_until(link, enough, timeout_s: float = 10.0) -> list[P.Frame]:
    """Frames until ``enough(frames)`` holds; a count of frames, not a window of the host's
    clock, so a loaded machine only makes it slower. Fails at ``timeout_s``."""
    frames, end = [], time.monotonic() + timeout_s
    while not enough(frames):
        assert time.monotonic() < end, f"only {len(frames)} frames in {timeout_s} s"
        frames += link.read_frames(0.02)
    return frames


def sensors(frames) -> list[P.Sensor]:
    return [f for f in frames if isinstance(f, P.Sensor)]


def errors_in(frames) -> list[tuple[int, int]]:
    return [(f.code, f.value) for f in frames if isinstance(f, P.Error)]


def test_hello_and_sensor_stream_conform(device):
    with SerialLink(device.start()) as link:
        got = sensors(collect_until(link, lambda frames: len(sensors(frames)) > 40))
        hello = link.device
    assert hello is not None and hello.protocol_version == P.PROTOCOL_VERSION
    assert hello.firmware_id == ("tusk-peer-c" if device.kind == "c" else "tusk-emulator")
    assert (hello.sensor_period_us, hello.watchdog_ms) == (PERIOD_US, WATCHDOG_MS)
    assert hello.lower_deg == (-25.0,) * 4 and hello.upper_deg == (25.0,) * 4
    assert len(got) > 40
    assert all(genuine(f) for f in got)
    seqs = np.array([f.seq for f in got])
    assert (np.diff(seqs) == 1).all()  # nothing lost on a clean line
    assert all(f.failsafe and not f.armed for f in got)  # boots in failsafe, never armed


def test_commands_are_applied_clamped_and_stale_ones_rejected(device):
    with SerialLink(device.start(limit=20.0)) as link:
        ref = link.read_sensor(0.5).seq
        link.send(P.Command(5, (1.5, -2.25, 40.0, -30.0), P.CommandFlag.ARM, ref))
        time.sleep(0.03)
        link.send(
            P.Command(5, (9.0, 9.0, 9.0, 9.0), 0, ref + 1),
            P.Command(4, (8.0, 8.0, 8.0, 8.0), 0, ref + 1),
        )
        frames = collect_until(  # until the watchdog trips, 50 ms after the last command
            link,
            lambda fr: (
                sensors(fr) and sensors(fr)[-1].cmd_rejected >= 2 and not sensors(fr)[-1].live
            ),
        )
    live = [f for f in sensors(frames) if f.live]
    assert live and all(f.status & P.Status.CLAMPED for f in live)
    assert all(f.servo_deg == (1.5, -2.25, 20.0, -20.0) and genuine(f) for f in live)
    last = sensors(frames)[-1]
    assert last.last_cmd_seq == 5 and last.cmd_rejected == 2
    errors = errors_in(frames)
    assert errors == [(P.ErrorCode.STALE_SEQ, 5), (P.ErrorCode.STALE_SEQ, 4)]


def split(frames) -> tuple[list[P.Sensor], list[P.Sensor]]:
    """The sensor frames sampled after the TIME_SYNC 777 reply's t2, split at the watchdog
    time: (before, after); both empty until the reply has arrived."""
    before, after = [], []
    if not any(isinstance(f, P.TimeSync) and f.sync_id == 777 for f in frames):
        return before, after
    for f in sensors(frames):
        since = since_us(f, frames)
        if since >= 0:
            (before if since < WATCHDOG_MS * 1000 else after).append(f)
    return before, after


def since_us(frame: P.Sensor, frames) -> int:
    """Device microseconds from the TIME_SYNC 777 reply's t2 to the frame's sample (signed,
    wrap-safe)."""
    (reply,) = [f for f in frames if isinstance(f, P.TimeSync) and f.sync_id == 777]
    return (frame.t_us - reply.t2_mcu_us + 2**31) % 2**32 - 2**31


def test_host_stops_sending_device_goes_to_trim_within_the_watchdog(device):
    """Every frame sampled less than the watchdog time after the last accepted command is live;
    every later one is in failsafe at trim. The command went out together with a TIME_SYNC, so
    the reply's t2 is the device clock at which the command was accepted."""
    with SerialLink(device.start()) as link:
        link.read_sensor(0.5)
        for seq in range(1, 41):
            ref = link.read_sensor(0.1).seq
            link.send(P.Command(seq, (5.0, 5.0, 5.0, 5.0), P.CommandFlag.ARM, ref))
        link.send(
            P.Command(41, (6.0, -6.0, 6.0, -6.0), P.CommandFlag.ARM, ref), P.TimeSync(777, 123)
        )
        frames = collect_until(link, lambda frames: len(split(frames)[1]) >= 10)
    before, after = split(frames)
    # live frames reach the second half of the watchdog time (a device that tripped early would
    # show a failsafe one there); a count of them would measure how much CPU the device got
    assert max(since_us(f, frames) for f in before) >= WATCHDOG_MS * 1000 / 2
    assert len(after) >= 10
    assert all(f.live and f.servo_deg == (6.0, -6.0, 6.0, -6.0) for f in before)
    assert all(
        f.status & (P.Status.FAILSAFE | P.Status.WATCHDOG | P.Status.ARMED) == 7
        and f.servo_deg == (0.0,) * 4
        and f.last_cmd_seq == 41
        for f in after
    )


def test_device_never_blocks_when_the_host_stops_reading(device):
    with SerialLink(device.start()) as link:
        first = link.read_sensor(0.5)
        for pause_s in (1.0, 2.0, 4.0):  # a pty holds about 20 kB: full after about half a
            time.sleep(pause_s)  # second of samples, longer where the device gets little CPU
            got = sensors(collect(link, 0.3))
            if any(f.status & P.Status.TX_DROPPED for f in got):
                break
            first = got[-1]
    # a device that blocked on writes would never drop a frame and would send every seq; this
    # one dropped what did not fit, flagged it, and kept sampling: the seqs of the frames it
    # dropped are missing from what arrived, and no more of them than it counted as dropped.
    # (How many it dropped depends on how much CPU the peer got while the host slept, so only
    # their sign and that bound are checked, never a count per second of the host's clock.)
    seqs = np.array([first.seq] + [f.seq for f in got], dtype=np.int64)
    dropped = got[-1].tx_dropped - first.tx_dropped
    missing = int(seqs[-1] - seqs[0]) - (len(seqs) - 1)
    assert any(f.status & P.Status.TX_DROPPED for f in got)
    assert dropped > 0
    assert (np.diff(seqs) > 0).all()
    assert 0 < missing <= dropped
    assert all(genuine(f) for f in got)


def test_device_clock_wrap_is_unwrapped(device):
    start = 2**32 - 150_000  # wraps 0.15 s after boot
    with SerialLink(device.start(clock_start_us=start)) as link:
        got, rx = [], []
        end = time.monotonic() + 0.4
        while time.monotonic() < end:
            got.append(link.read_sensor(0.1))
            rx.append(link.rx_us)
        unwrapped = np.array([link.device_time_us(f) for f in got])
        mapped = np.array([link.clock.device_to_host_us(t) for t in unwrapped])
    raw = np.array([f.t_us for f in got])
    assert (np.diff(raw) < 0).sum() == 1  # the raw counter wrapped once
    assert (np.diff(unwrapped) > 0).all()
    assert unwrapped[-1] > 2**32
    # a wrong unwrap would put samples 4295 s away; the sync keeps them at the receive time
    assert np.abs(mapped - np.array(rx)).max() < 1e6


def test_onboard_loop_runs_and_its_log_reads_back(device, tmp_path):
    def compute(frame):
        return (2.0, -2.0, 1.0, 30.0), {"probe_sum_pa": float(sum(frame.probe_pa))}

    with SerialLink(device.start()) as link:
        stats = OnboardLoop(link, compute, log_path=tmp_path / "onboard.csv").run(max_ticks=120)
    run = read_run(tmp_path / "onboard.csv", required=["u_la_deg", "applied_ru_deg"])
    assert stats.ticks == len(run) == 120
    live = run["armed"] == 1
    assert live[-10:].all()
    assert np.array_equal(run["applied_ru_deg"][live][-10:], np.full(10, 25.0))  # clamped
    assert (run["u_ru_deg"] == 30.0).all()
    assert np.allclose(run["probe_sum_pa"], run.matrix(PROBE_PORTS).sum(axis=1), atol=1e-3)
    assert run.meta["loop_stats"]["ticks"] == stats.ticks
    assert stats.corrupted_frames == 0 and stats.stale_frames == 0


def test_unexpected_and_oversize_packets_are_rejected(device):
    with SerialLink(device.start()) as link:
        link.read_sensor(0.5)
        link.send(P.Sensor(1, 2, (0.0,) * 10, (0.0,) * 7, (0.0,) * 4, 0, 0))  # wrong direction
        link.send_raw(bytes(range(1, 256)) + b"\x00")  # longer than any frame
        link.send_raw(b"\x13\x37\x00")  # a bad COBS block
        frames = collect_until(
            link, lambda fr: errors_in(fr)[2:] and sensors(fr) and sensors(fr)[-1].rx_bad >= 3
        )
    errors = errors_in(frames)
    assert errors[0] == (P.ErrorCode.UNEXPECTED, P.FrameType.SENSOR)
    assert errors[1][0] == P.ErrorCode.OVERSIZE and errors[1][1] >= 200
    assert errors[2] == (P.ErrorCode.COBS, 2)
    assert sensors(frames)[-1].rx_bad == 3
    assert link.stats.device_errors == 3 and link.stats.errors_by_code["oversize"] == 1


def test_commands_answering_old_samples_are_rejected(device):
    """A command is only as fresh as the sample it was computed from: one answering a frame
    sampled a watchdog time ago (or never sent) does not move the servos or feed the watchdog."""
    with SerialLink(device.start()) as link:
        old = link.read_sensor(0.5).seq
        time.sleep(0.08)  # > the 50 ms watchdog
        newest = link.read_sensor(0.1).seq
        link.send(
            P.Command(1, (9.0,) * 4, P.CommandFlag.ARM, old),
            P.Command(2, (9.0,) * 4, P.CommandFlag.ARM, newest + 1000),
        )
        link.send(P.Command(3, (4.0,) * 4, P.CommandFlag.ARM, newest))
        frames = collect_until(link, lambda fr: sensors(fr) and sensors(fr)[-1].last_cmd_seq == 3)
    errors = errors_in(frames)
    assert errors == [(P.ErrorCode.STALE_DATA, old), (P.ErrorCode.STALE_DATA, newest + 1000)]
    assert sensors(frames)[-1].servo_deg == (4.0,) * 4 and sensors(frames)[-1].last_cmd_seq == 3

"""The host end of the link: read the newest sensor frame, send commands, keep time.

:class:`Link` holds everything that does not depend on the transport: decoding, newest-frame
selection with counters (corrupted, skipped, stale, lost), the device's HELLO, time sync and
events. :class:`tusk.io.host.serial_.SerialLink` is the real transport on pyserial;
:class:`tusk.io.host.mock.MockLink` an in-memory one for unit tests.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field

from ...errors import LinkTimeout
from .. import protocol as P
from .timesync import ClockSync, Unwrapper

HOST_ID = "tusk-host"


def host_us() -> int:
    """The host clock (CLOCK_MONOTONIC) in [us]."""
    return time.monotonic_ns() // 1000


@dataclass
class LinkStats:
    """Counters of a link since it was created.

    Attributes
    ----------
    frames : valid frames of any type decoded.
    sensor_frames : valid sensor frames decoded.
    returned : sensor frames handed to the caller.
    skipped : sensor frames superseded by a newer one in the same read (never returned).
    stale : sensor frames whose seq was not newer than the last one (dropped).
    lost : gaps in the sensor seq: frames that never arrived intact.
    corrupted : packets rejected by the decoder (COBS, CRC, length, version, type, oversize).
    device_errors : error frames received from the device.
    tx_frames, tx_dropped : frames written, and dropped because the device was not reading.
    disconnects, reconnects : the device went away / came back.
    """

    frames: int = 0
    sensor_frames: int = 0
    returned: int = 0
    skipped: int = 0
    stale: int = 0
    lost: int = 0
    corrupted: int = 0
    device_errors: int = 0
    tx_frames: int = 0
    tx_dropped: int = 0
    disconnects: int = 0
    reconnects: int = 0
    errors_by_code: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LinkEvent:
    """Something worth a line in the log: ``kind`` in connect, disconnect, reconnect,
    device_hello, device_error, ...; ``host_us`` on the host clock."""

    host_us: int
    kind: str
    detail: str = ""


class Link(ABC):
    """Transport-independent host end of the protocol.

    Parameters
    ----------
    timesync_period_s : a TIME_SYNC request goes out this often while reading.

    Attributes
    ----------
    stats : :class:`LinkStats`.
    clock : :class:`~tusk.io.host.timesync.ClockSync` of the device clock.
    device : the device's last :class:`~tusk.io.protocol.Hello`, or None.
    generation : counts (re)connections; the loop compares it to notice a reconnect.
    rx_us : host time at which the bytes of the last returned frame arrived.
    """

    def __init__(self, *, timesync_period_s: float = 0.25) -> None:
        self.stats = LinkStats()
        self.clock = ClockSync()
        self.device: P.Hello | None = None
        self.generation = 0
        self.rx_us = 0
        self._decoder = P.FrameDecoder()
        self._unwrap = Unwrapper()
        self._events: list[LinkEvent] = []
        self._last_seq: int | None = None
        self._sync_id = 0
        self._sync_pending: dict[int, int] = {}
        self._sync_period_us = int(timesync_period_s * 1e6)
        self._last_sync_us = -(2**62)

    # transport --------------------------------------------------------------------------------
    @abstractmethod
    def _wait_bytes(self, timeout_s: float) -> bytes:
        """Wait up to ``timeout_s`` for bytes; return what arrived (b"" on timeout)."""

    @abstractmethod
    def _write(self, data: bytes) -> bool:
        """Write a whole frame without blocking; False if it was dropped."""

    def now_us(self) -> int:
        """The host clock of this link in [us] (virtual for a mock)."""
        return host_us()

    def close(self) -> None:  # noqa: B027 (a transport without resources needs nothing)
        """Release the transport."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # session ----------------------------------------------------------------------------------
    def _event(self, kind: str, detail: str = "") -> None:
        self._events.append(LinkEvent(self.now_us(), kind, detail))

    def drain_events(self) -> list[LinkEvent]:
        """Events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def _start_session(self, timeout_s: float = 1.0) -> bool:
        """After (re)connecting: forget stream state, greet the device, wait for its HELLO
        (up to ``timeout_s``), sync clocks. Returns whether the device answered."""
        self.generation += 1
        self._decoder.reset()
        self._forget_device_clock()
        self.device = None
        hello = P.Hello(P.PROTOCOL_VERSION, 0, 0, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, HOST_ID)
        deadline = self.now_us() + int(timeout_s * 1e6)
        while self.device is None and self.now_us() < deadline and self.connected:
            self.send(hello)  # again every 0.1 s: on a noisy line a HELLO can be lost
            retry = min(deadline, self.now_us() + 100_000)
            while self.device is None and self.now_us() < retry and self.connected:
                self.read_frames(max(0.0, (retry - self.now_us()) * 1e-6))
        self.request_time_sync()
        return self.device is not None

    def _forget_device_clock(self) -> None:
        self._last_seq = None
        self._unwrap.reset()
        self.clock.reset()
        self._sync_pending.clear()

    def send(self, *frames: P.Frame) -> bool:
        """Encode and write ``frames`` in one write, without blocking; False (and counted) if
        dropped. Frames sent together reach the device in one read, so it handles them at the
        same instant (a command and a TIME_SYNC then share its clock reading)."""
        ok = self._write(b"".join(P.encode(f) for f in frames))
        if ok:
            self.stats.tx_frames += len(frames)
        else:
            self.stats.tx_dropped += len(frames)
        return ok

    def send_raw(self, data: bytes) -> bool:
        """Write bytes as they are (fault injection, tests); False if dropped."""
        return self._write(bytes(data))

    def request_time_sync(self) -> None:
        """Send a TIME_SYNC request; the reply is folded into :attr:`clock` when it arrives."""
        self._sync_id = (self._sync_id + 1) % 2**32
        t1 = self.now_us()
        self._last_sync_us = t1
        if len(self._sync_pending) > 32:
            self._sync_pending.clear()  # replies lost: do not grow without bound
        self._sync_pending[self._sync_id] = t1
        self.send(P.TimeSync(self._sync_id, t1))

    def device_time_us(self, frame: P.Sensor) -> int:
        """The frame's device time, unwrapped (monotonic across the 2^32 us wrap)."""
        return self._unwrap.unwrap(frame.t_us)

    # receiving --------------------------------------------------------------------------------
    def _handle_other(self, frame: P.Frame, rx_us: int) -> None:
        if isinstance(frame, P.TimeSync):
            t1 = self._sync_pending.pop(frame.sync_id, None)
            if t1 is not None and t1 == frame.t1_host_us:
                self.clock.add(
                    t1,
                    self._unwrap.unwrap(frame.t2_mcu_us),
                    self._unwrap.unwrap(frame.t3_mcu_us),
                    rx_us,
                )
        elif isinstance(frame, P.Hello):
            # the device booted or answered our HELLO: its seq and clock may restart (requests
            # still pending are answered by the device as it is now, so they stay)
            self.device = frame
            self._last_seq = None
            self._unwrap.reset()
            self.clock.reset()
            self._event(
                "device_hello",
                f"{frame.firmware_id} protocol {frame.protocol_version}, "
                f"period {frame.sensor_period_us} us, watchdog {frame.watchdog_ms} ms",
            )
        elif isinstance(frame, P.Error):
            self.stats.device_errors += 1
            try:
                name = P.ErrorCode(frame.code).name.lower()
            except ValueError:
                name = f"code {frame.code}"
            self.stats.errors_by_code[name] = self.stats.errors_by_code.get(name, 0) + 1
            self._event("device_error", f"{name} ({frame.value})")

    def _receive(self, timeout_s: float) -> list[tuple[P.Frame, bool]]:
        """One wait for bytes; every valid frame in arrival order, with whether it is a fresh
        sensor frame. Bookkeeping runs in order, so a device HELLO between two sensor frames
        resets the seq check exactly there."""
        if self.connected and self.now_us() - self._last_sync_us >= self._sync_period_us:
            self.request_time_sync()
        data = self._wait_bytes(timeout_s)
        if not data:
            return []
        self.rx_us = rx_us = self.now_us()
        before = self._decoder.corrupted
        frames = self._decoder.feed(data)
        self.stats.corrupted += self._decoder.corrupted - before
        self.stats.frames += len(frames)
        out = []
        for frame in frames:
            if isinstance(frame, P.Sensor):
                out.append((frame, self._accept_sensor(frame)))
            else:
                self._handle_other(frame, rx_us)
                out.append((frame, False))
        return out

    def read_frames(self, timeout_s: float) -> list[P.Frame]:
        """Every valid frame that arrives within one wait of up to ``timeout_s``, oldest first
        (stale sensor frames included; they are counted).

        HELLO, TIME_SYNC and ERROR frames are also handled here (device info, clock, counters);
        corrupt packets are counted and never returned.
        """
        return [frame for frame, _ in self._receive(timeout_s)]

    def _accept_sensor(self, frame: P.Sensor) -> bool:
        """Seq bookkeeping: False for a stale or duplicate frame; counts gaps as lost."""
        self.stats.sensor_frames += 1
        if self._last_seq is not None:
            step = (frame.seq - self._last_seq) % 2**32
            if step == 0 or step >= 2**31:
                self.stats.stale += 1
                return False
            self.stats.lost += step - 1
        self._last_seq = frame.seq
        return True

    def read_sensor(self, timeout_s: float) -> P.Sensor:
        """The newest complete sensor frame, waiting up to ``timeout_s`` for one.

        Older frames that arrived in the same read are counted as skipped.

        Raises
        ------
        LinkTimeout
            When no sensor frame arrived in time.
        LinkError
            When the device is gone and the link does not reconnect.
        """
        deadline = self.now_us() + int(timeout_s * 1e6)
        while True:
            wait_s = max(0.0, (deadline - self.now_us()) * 1e-6)
            fresh = [f for f, ok in self._receive(wait_s) if ok]
            if fresh:
                newest = fresh[-1]
                self.stats.skipped += len(fresh) - 1
                self.stats.returned += 1
                if not self.clock.synced:
                    self.clock.observe_one_way(self._unwrap.unwrap(newest.t_us), self.rx_us)
                return newest
            if self.now_us() >= deadline:
                raise LinkTimeout(
                    f"no sensor frame within {timeout_s * 1e3:.0f} ms ({self.describe()})"
                )

    @property
    def connected(self) -> bool:
        return True

    def describe(self) -> str:
        return type(self).__name__

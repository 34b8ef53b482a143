"""The device side of the protocol, the Python twin of firmware/src/tusk_device.c.

:class:`DeviceCore` receives bytes, answers HELLO and TIME_SYNC, runs the safety logic
(:mod:`tusk.io.device.safety`) and emits sensor frames on an absolute schedule, dropping (and
counting) frames instead of blocking when the host stops reading. It does no I/O: a port supplies
``sample``, ``write`` and the clock (:class:`~tusk.io.device.DeviceEmulator` over a pty,
:class:`~tusk.io.host.mock.MockLink` in memory).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from .. import protocol as P
from .safety import Safety, SafetyConfig

REF_RING = 32  # sample times kept to age commands (tusk_device.h TUSK_REF_RING)


@dataclass
class Sample:
    """What a port returns for one sensor frame: pressures in [Pa], applied servos in [deg]."""

    probe_pa: tuple[float, ...]
    tap_pa: tuple[float, ...]
    servo_deg: tuple[float, ...]
    fault: bool = False


class DeviceCore:
    """Device side of the protocol on a caller-supplied u32 microsecond clock (no I/O).

    Parameters
    ----------
    sample : ``sample(output_deg) -> Sample``, called once per sensor frame.
    write : ``write(wire_bytes) -> bool``: write a whole frame or nothing, never block; False
        means dropped.
    safety : limits, trim and watchdog.
    period_us : sensor period in [us].
    firmware_id : up to 16 ASCII characters, reported in HELLO.
    now_us : the clock at boot; the boot HELLO is sent and the first sensor frame is due.
    micros : the clock, read just before a TIME_SYNC reply leaves (t3); default: t2.
    """

    def __init__(
        self,
        sample: Callable[[np.ndarray], Sample],
        write: Callable[[bytes], bool],
        *,
        safety: SafetyConfig | None = None,
        period_us: int = 2500,
        firmware_id: str = "tusk-emulator",
        now_us: int = 0,
        micros: Callable[[], int] | None = None,
    ) -> None:
        if int(period_us) <= 0:
            raise ConfigError("period_us", f"must be positive, got {period_us}")
        self._sample = sample
        self._write = write
        self._micros = micros
        self.safety = Safety(safety)
        self.period_us = int(period_us)
        self.firmware_id = firmware_id
        self._rx = bytearray()
        self._rx_discarded = 0
        self.seq = 0  # of the next sensor frame
        self._sent_t_us = [0] * REF_RING
        self.next_due_us = now_us % 2**32
        self.overruns = 0
        self.tx_dropped = 0
        self.rx_bad = 0
        self._dropped_since_sensor = False
        self._send_hello()

    def _send(self, frame: P.Frame) -> None:
        if not self._write(P.encode(frame)):
            self.tx_dropped += 1
            self._dropped_since_sensor = True

    def _send_hello(self) -> None:
        cfg = self.safety.config
        self._send(
            P.Hello(
                P.PROTOCOL_VERSION,
                min(cfg.watchdog_us // 1000, 0xFFFF),
                self.period_us,
                tuple(cfg.lower_deg),
                tuple(cfg.upper_deg),
                tuple(cfg.trim_deg),
                self.firmware_id,
            )
        )

    def _handle(self, frame: P.Frame, now_us: int) -> None:
        if isinstance(frame, P.Command):
            code = self.safety.command(
                frame.seq,
                frame.u_deg,
                frame.flags,
                now_us,
                self._ref_age_us(frame.ref_seq, now_us),
            )
            if code is not None:
                value = frame.ref_seq if code is P.ErrorCode.STALE_DATA else frame.seq
                self._send(P.Error(code, value))
        elif isinstance(frame, P.Hello):
            self.safety.reset_session()
            self._send_hello()
        elif isinstance(frame, P.TimeSync):
            t3 = self._micros() % 2**32 if self._micros else now_us % 2**32
            self._send(P.TimeSync(frame.sync_id, frame.t1_host_us, now_us % 2**32, t3))
        else:
            self.rx_bad += 1
            self._send(P.Error(P.ErrorCode.UNEXPECTED, int(frame.TYPE)))

    def _ref_age_us(self, ref_seq: int, now_us: int) -> int:
        """Age of the sample a command answers; 2^32 - 1 for one not sent or too old."""
        back = (self.seq - 1 - ref_seq) % 2**32  # 0: the newest frame; huge for future seqs
        if self.seq == 0 or back >= REF_RING:
            return 2**32 - 1
        return (now_us - self._sent_t_us[ref_seq % REF_RING]) % 2**32

    def _end_packet(self, now_us: int) -> None:
        if self._rx_discarded:
            self.rx_bad += 1
            self._send(P.Error(P.ErrorCode.OVERSIZE, self._rx_discarded))
        elif self._rx:
            try:
                frame = P.decode_packet(bytes(self._rx))
            except P.FrameError as exc:
                self.rx_bad += 1
                self._send(P.Error(exc.code, exc.detail))
            else:
                self._handle(frame, now_us)
        self._rx.clear()
        self._rx_discarded = 0

    def rx(self, data: bytes, now_us: int) -> None:
        """Feed received bytes (any split); frames are handled at ``now_us``."""
        for chunk_end, chunk in _split_keep(data):
            if self._rx_discarded:
                self._rx_discarded += len(chunk)
            else:
                self._rx += chunk
                if len(self._rx) > P.MAX_WIRE:
                    self._rx_discarded = len(self._rx)
                    self._rx.clear()
            if chunk_end:
                self._end_packet(now_us)

    def poll(self, now_us: int) -> None:
        """Watchdog, then a sensor frame if one is due at ``now_us``."""
        now_us %= 2**32
        self.safety.poll(now_us)
        if (now_us - self.next_due_us) % 2**32 >= 2**31:
            return  # not yet due
        self._send_sensor(now_us)
        # absolute schedule; after a stall of more than a period, restart it from now
        self.next_due_us = (self.next_due_us + self.period_us) % 2**32
        if (now_us - self.next_due_us) % 2**32 < 2**31:
            self.overruns += 1
            self.next_due_us = (now_us + self.period_us) % 2**32

    def _send_sensor(self, now_us: int) -> None:
        s = self.safety
        sample = self._sample(s.output_deg)
        status = s.status
        if sample.fault:
            status |= P.Status.SENSOR_FAULT
        if self._dropped_since_sensor:
            status |= P.Status.TX_DROPPED
        frame = P.Sensor(
            self.seq,
            now_us,
            sample.probe_pa,
            sample.tap_pa,
            sample.servo_deg,
            s.last_seq if s.have_seq else 0,
            int(status),
            self.tx_dropped % 2**16,
            self.rx_bad % 2**16,
            s.cmd_rejected % 2**16,
        )
        self._sent_t_us[self.seq % REF_RING] = now_us
        self.seq = (self.seq + 1) % 2**32
        self._dropped_since_sensor = False
        self._send(frame)

    def due_in_us(self, now_us: int) -> int:
        """Microseconds until the next sensor frame or watchdog deadline (0 if due)."""
        due = (self.next_due_us - now_us) % 2**32
        due = due - 2**32 if due >= 2**31 else due
        watchdog = self.safety.due_in_us(now_us)
        if watchdog is not None:
            due = min(due, watchdog)
        return max(0, due)


def _split_keep(data: bytes):
    """(ends_packet, chunk) pieces of ``data`` split at 0x00 delimiters."""
    *complete, rest = bytes(data).split(b"\x00")
    for chunk in complete:
        yield True, chunk
    if rest:
        yield False, rest

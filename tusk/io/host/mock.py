"""An in-memory link to a :class:`~tusk.io.device.DeviceCore` on a virtual clock.

For unit tests of code above the link (the onboard loop's bookkeeping, logging, statistics):
deterministic and instant. It exercises the real codec and device logic but no operating-system
I/O; the link itself is tested over real pseudo-terminals (tests/test_io_pty.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..device.core import DeviceCore
from ..device.emulator import PlantPort, StandInPlant
from ..device.safety import SafetyConfig
from .link import Link


class MockLink(Link):
    """Host end wired straight to an in-process device core; time advances only on reads.

    Parameters
    ----------
    plant : sensor source (default :class:`~tusk.io.device.StandInPlant`).
    rate_hz : sensor rate in [Hz].
    safety : the device's limits, trim and watchdog.
    latency_us : virtual one-way delay added to every read, in [us].
    tamper : optional ``tamper(wire_bytes) -> bytes`` applied to what the device sends.
    """

    def __init__(
        self,
        plant=None,
        *,
        rate_hz: float = 400.0,
        safety: SafetyConfig | None = None,
        latency_us: int = 50,
        tamper: Callable[[bytes], bytes] | None = None,
        timesync_period_s: float = 0.25,
    ) -> None:
        super().__init__(timesync_period_s=timesync_period_s)
        self.virtual_us = 1_000_000
        self._latency_us = int(latency_us)
        self._outbox = bytearray()
        self._tamper = tamper
        self.written: list[bytes] = []
        self.core = DeviceCore(
            PlantPort(plant or StandInPlant(sample_rate_hz=rate_hz)),
            self._device_write,
            safety=safety,
            period_us=round(1e6 / rate_hz),
            now_us=self.virtual_us,
            micros=lambda: self.virtual_us,
        )
        self._start_session()

    def now_us(self) -> int:
        return self.virtual_us

    def advance(self, dt_s: float) -> None:
        """Let virtual time pass without reading (a host stall)."""
        end = self.virtual_us + int(dt_s * 1e6)
        while self.virtual_us < end:
            step = max(1, min(self.core.due_in_us(self.virtual_us), end - self.virtual_us))
            self.virtual_us += step
            self.core.poll(self.virtual_us)

    def _device_write(self, data: bytes) -> bool:
        self._outbox += self._tamper(data) if self._tamper else data
        return True

    def _write(self, data: bytes) -> bool:
        self.written.append(data)
        self.core.rx(data, self.virtual_us)
        return True

    def _wait_bytes(self, timeout_s: float) -> bytes:
        end = self.virtual_us + int(timeout_s * 1e6)
        self.core.poll(self.virtual_us)
        while not self._outbox and self.virtual_us < end:
            step = max(1, self.core.due_in_us(self.virtual_us))
            self.virtual_us = min(end, self.virtual_us + step)
            self.core.poll(self.virtual_us)
        if not self._outbox:
            return b""
        self.virtual_us += self._latency_us
        data, self._outbox = bytes(self._outbox), bytearray()
        return data

    @property
    def servo_output_deg(self) -> np.ndarray:
        """What the device currently tells its servos."""
        return self.core.safety.output_deg.astype(float)

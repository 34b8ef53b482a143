"""Servo safety logic of the device, the Python twin of firmware/src/tusk_safety.c.

The device emulator (:mod:`tusk.io.device`) runs this so that the virtual tunnel behind a pty
behaves as the Teensy does. Both implementations run the scenarios in
firmware/vectors/safety.json and must agree on every state, in float32 like the firmware.

States: at boot, after a host HELLO or a DISARM command the device is not armed and in FAILSAFE
at trim; a command with the ARM flag makes it live (ARMED, commands applied after clamping to the
limits); when no command has been accepted for ``watchdog_us`` while live it trips (ARMED,
FAILSAFE, WATCHDOG, trim) until an explicit re-arm. Stale or duplicate sequence numbers and
non-finite deflections are rejected without touching the state, and so are commands computed
from a sample taken a watchdog time or more ago (queued up while the device stalled).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...allocation.servo import SERVO_LIMIT_DEG as DEFAULT_LIMIT_DEG
from ...errors import ConfigError
from ..protocol import N_SERVO, CommandFlag, ErrorCode, Status

DEFAULT_WATCHDOG_MS = 50.0

# plain ints: IntFlag's ~ keeps only the defined bits, the firmware keeps all 16
_ARMED, _FAILSAFE = int(Status.ARMED), int(Status.FAILSAFE)
_WATCHDOG, _CLAMPED = int(Status.WATCHDOG), int(Status.CLAMPED)
_ARM, _DISARM = int(CommandFlag.ARM), int(CommandFlag.DISARM)


def _f32(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).reshape(N_SERVO)


@dataclass(frozen=True)
class SafetyConfig:
    """Limits, trim and watchdog of the device.

    Attributes
    ----------
    lower_deg, upper_deg, trim_deg : per servo la, ra, el, ru in [deg].
    watchdog_us : command timeout in [us].
    """

    lower_deg: tuple[float, ...] = (-DEFAULT_LIMIT_DEG,) * N_SERVO
    upper_deg: tuple[float, ...] = (DEFAULT_LIMIT_DEG,) * N_SERVO
    trim_deg: tuple[float, ...] = (0.0,) * N_SERVO
    watchdog_us: int = int(DEFAULT_WATCHDOG_MS * 1000)

    def validate(self) -> None:
        """Raise :class:`~tusk.errors.ConfigError` unless lower <= trim <= upper and the
        watchdog is positive."""
        if int(self.watchdog_us) <= 0:
            raise ConfigError("watchdog_us", f"must be positive, got {self.watchdog_us}")
        for name in ("lower_deg", "upper_deg", "trim_deg"):
            if len(getattr(self, name)) != N_SERVO:
                raise ConfigError(name, f"needs {N_SERVO} values (la, ra, el, ru)")
        limits = zip(self.lower_deg, self.trim_deg, self.upper_deg, strict=True)
        for i, (lo, tr, hi) in enumerate(limits):
            if not lo <= tr <= hi:
                raise ConfigError(
                    f"trim_deg[{i}]", f"needs lower <= trim <= upper, got {lo}, {tr}, {hi}"
                )


class Safety:
    """The device's arming, failsafe, watchdog, sequence and clamping logic.

    Attributes
    ----------
    output_deg : what the servos are told, float32 (4,).
    status : ARMED | FAILSAFE | WATCHDOG | CLAMPED bits of :class:`~tusk.io.protocol.Status`.
    have_seq, last_seq : the last accepted command sequence number of this session.
    cmd_rejected : commands rejected so far (wraps at 2^16 on the wire).
    """

    def __init__(self, config: SafetyConfig | None = None) -> None:
        self.config = config or SafetyConfig()
        self.config.validate()
        self._lower = _f32(self.config.lower_deg)
        self._upper = _f32(self.config.upper_deg)
        self._trim = _f32(self.config.trim_deg)
        self._watchdog_us = int(self.config.watchdog_us)
        self.output_deg = self._trim.copy()
        self.status = _FAILSAFE
        self.have_seq = False
        self.last_seq = 0
        self.last_cmd_us = 0
        self.cmd_rejected = 0

    def _go_to_trim(self) -> None:
        self.output_deg = self._trim.copy()
        self.status = (self.status | _FAILSAFE) & ~_CLAMPED

    def reset_session(self) -> None:
        """A new host session (HELLO): forget the sequence, disarm, go to trim."""
        self.have_seq = False
        self.last_seq = 0
        self.status &= ~(_ARMED | _WATCHDOG)
        self._go_to_trim()

    def command(
        self, seq: int, u_deg: Sequence[float], flags: int, now_us: int, ref_age_us: int
    ) -> ErrorCode | None:
        """Offer a command received at ``now_us``, computed from a sample taken
        ``ref_age_us`` ago; return None when accepted, else the :class:`ErrorCode` it was
        rejected with: BAD_VALUE, STALE_SEQ or STALE_DATA, checked in that order."""
        u = _f32(u_deg)
        both = flags & _ARM and flags & _DISARM
        if both or not all(math.isfinite(x) for x in u.tolist()):
            self.cmd_rejected += 1
            return ErrorCode.BAD_VALUE
        # serial-number arithmetic on u32: newer means ahead by 1 .. 2^31 - 1
        if self.have_seq and not 0 < (seq - self.last_seq) % 2**32 < 2**31:
            self.cmd_rejected += 1
            return ErrorCode.STALE_SEQ
        if ref_age_us >= self._watchdog_us and not flags & _DISARM:  # disarming is always safe
            self.cmd_rejected += 1
            return ErrorCode.STALE_DATA
        self.have_seq = True
        self.last_seq = seq % 2**32
        self.last_cmd_us = now_us % 2**32
        if flags & _DISARM:
            self.status &= ~(_ARMED | _WATCHDOG)
            self._go_to_trim()
            return None
        if flags & _ARM:
            self.status = (self.status | _ARMED) & ~(_FAILSAFE | _WATCHDOG)
        if self.status & _FAILSAFE:
            return None  # accepted, not applied: failsafe holds until an explicit re-arm
        clamped = np.minimum(np.maximum(u, self._lower), self._upper)
        if (clamped != u).any():
            self.status |= _CLAMPED
        else:
            self.status &= ~_CLAMPED
        self.output_deg = clamped
        return None

    def poll(self, now_us: int) -> None:
        """Run the watchdog at ``now_us`` (u32 microseconds; only differences are used)."""
        live = self.status & (_ARMED | _FAILSAFE) == _ARMED
        if live and (now_us - self.last_cmd_us) % 2**32 >= self._watchdog_us:
            self.status |= _WATCHDOG
            self._go_to_trim()

    def due_in_us(self, now_us: int) -> int | None:
        """Microseconds until the watchdog would trip, or None when it is not running."""
        if self.status & (_ARMED | _FAILSAFE) != _ARMED:
            return None
        return max(0, self._watchdog_us - (now_us - self.last_cmd_us) % 2**32)

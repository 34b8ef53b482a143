"""The onboard side of tusk: wire protocol, serial link, onboard loop, device emulator.

- :mod:`~tusk.io.protocol`: frame types and the codec (COBS, CRC-16/CCITT-FALSE, packed
  little-endian fields), specified in docs/protocol.md; the C twin is under firmware/.
- :mod:`~tusk.io.link`: :class:`Link` with newest-frame reads and time sync;
  :mod:`~tusk.io.serial_`: :class:`SerialLink` (pyserial) with reconnects;
  :class:`~tusk.io.mock.MockLink` for unit tests.
- :mod:`~tusk.io.safety`: the device's arming, failsafe, watchdog, sequence and clamp logic.
- :mod:`~tusk.io.devicecore`: :class:`DeviceCore`, the firmware's device logic in Python;
  :mod:`~tusk.io.device`: :class:`DeviceEmulator`, it behind a pseudo-terminal with a
  pluggable plant.
- :mod:`~tusk.io.loop`: :class:`OnboardLoop`, one command per sensor frame, logged as a run.

pyserial is imported only when a :class:`SerialLink` is created.
"""

from .device import DeviceEmulator, StandInPlant, serve_pty
from .devicecore import DeviceCore
from .link import Link, LinkEvent, LinkStats
from .loop import LoopStats, OnboardLoop, set_realtime
from .mock import MockLink
from .protocol import (
    PROTOCOL_VERSION,
    Command,
    CommandFlag,
    Error,
    ErrorCode,
    FrameDecoder,
    FrameError,
    Hello,
    Sensor,
    Status,
    TimeSync,
    decode_packet,
    encode,
)
from .safety import Safety, SafetyConfig
from .serial_ import SerialLink
from .timesync import ClockSync, Unwrapper

__all__ = [
    "PROTOCOL_VERSION",
    "ClockSync",
    "Command",
    "CommandFlag",
    "DeviceCore",
    "DeviceEmulator",
    "Error",
    "ErrorCode",
    "FrameDecoder",
    "FrameError",
    "Hello",
    "Link",
    "LinkEvent",
    "LinkStats",
    "LoopStats",
    "MockLink",
    "OnboardLoop",
    "Safety",
    "SafetyConfig",
    "Sensor",
    "SerialLink",
    "StandInPlant",
    "Status",
    "TimeSync",
    "Unwrapper",
    "decode_packet",
    "encode",
    "serve_pty",
    "set_realtime",
]

"""The onboard side of tusk, one folder per job around the shared wire protocol.

- :mod:`~tusk.io.protocol` (and :mod:`~tusk.io.cobs`): the wire protocol both ends speak, frame
  types and the codec (COBS, CRC-16/CCITT-FALSE, packed little-endian fields), specified in
  docs/protocol.md; the C twin is under firmware/.
- :mod:`tusk.io.host`: the host loop and its link (what runs on the Jetson): :class:`Link`,
  :class:`SerialLink`, :class:`MockLink`, :class:`OnboardLoop`, the per-frame compute.
- :mod:`tusk.io.device`: the device emulator (the firmware's logic in Python behind a pty):
  :class:`DeviceCore`, :class:`Safety`, :class:`DeviceEmulator`, the tunnel as its plant.
- :mod:`tusk.io.firmware`: build helpers for the firmware's C code
  (:mod:`~tusk.io.firmware.cpeer`).
- :mod:`tusk.io.logs`: post-processing of onboard logs (joined with the tunnel's log, the
  in-process reference of a serial run).

pyserial is imported only when a :class:`SerialLink` is created.
"""

from . import host
from .device import DeviceCore, DeviceEmulator, Safety, SafetyConfig, StandInPlant, serve_pty
from .firmware import cpeer
from .host import *  # noqa: F403 - the host's names, as host.__all__ lists them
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

__all__ = [
    "PROTOCOL_VERSION",
    "Command",
    "CommandFlag",
    "DeviceCore",
    "DeviceEmulator",
    "Error",
    "ErrorCode",
    "FrameDecoder",
    "FrameError",
    "Hello",
    "Safety",
    "SafetyConfig",
    "Sensor",
    "StandInPlant",
    "Status",
    "TimeSync",
    "cpeer",
    "decode_packet",
    "encode",
    "serve_pty",
]
__all__ += host.__all__  # one list of the host's names: its own

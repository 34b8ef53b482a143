"""tusk wire protocol, version 1: frame types, layouts, encoding and decoding.

On the wire a frame is ``COBS(body) 0x00`` with ``body = version (u8) | type (u8) | payload |
CRC (u16)``; the CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; ``binascii.crc_hqx(x,
0xFFFF)``, check value 0x29B1 for b"123456789", docs/references.md "Serial link") over version,
type and payload. Every field is little-endian and packed. The specification is
docs/protocol.md; the C twin is firmware/src/tusk_protocol.c, and both decode the shared vectors
in firmware/vectors/frames.json.
"""

from __future__ import annotations

import binascii
import dataclasses
import enum
import struct
from dataclasses import dataclass
from typing import ClassVar, Union

from ..errors import ProtocolError
from . import cobs

PROTOCOL_VERSION = 1
MAX_BODY = 128  # bytes; the largest frame (sensor) has a 108-byte body
MAX_WIRE = MAX_BODY + MAX_BODY // 254 + 2  # COBS overhead and the delimiter
N_PROBE, N_TAP, N_SERVO = 10, 7, 4
FIRMWARE_ID_LEN = 16


class FrameType(enum.IntEnum):
    HELLO = 1
    SENSOR = 2
    COMMAND = 3
    TIME_SYNC = 4
    ERROR = 5


class Status(enum.IntFlag):
    """Status flags of a sensor frame."""

    ARMED = 0x0001  # the host armed this session and has not disarmed
    FAILSAFE = 0x0002  # servos held at trim; only an ARM command clears it
    WATCHDOG = 0x0004  # failsafe entered by the command watchdog
    CLAMPED = 0x0008  # the last applied command was clamped to the limits
    SENSOR_FAULT = 0x0010  # a sensor read failed in this sample
    TX_DROPPED = 0x0020  # the device dropped frames since the previous sensor frame


class CommandFlag(enum.IntFlag):
    ARM = 0x01  # arm, or re-arm after a failsafe, and apply this command
    DISARM = 0x02  # go to trim and disarm


class ErrorCode(enum.IntEnum):
    """Why a packet or a command was rejected (error frames; :attr:`FrameError.code`)."""

    CRC = 1
    COBS = 2
    LENGTH = 3
    VERSION = 4
    TYPE = 5
    STALE_SEQ = 6
    BAD_VALUE = 7
    OVERSIZE = 8
    UNEXPECTED = 9
    STALE_DATA = 10


class FrameError(ProtocolError):
    """A packet failed to decode.

    Attributes
    ----------
    code : the :class:`ErrorCode` (CRC, COBS, LENGTH, VERSION or TYPE).
    detail : the value an error frame would carry (received CRC, length, version or type).
    """

    def __init__(self, code: ErrorCode, detail: int, message: str) -> None:
        self.code = ErrorCode(code)
        self.detail = int(detail)
        super().__init__(f"{self.code.name.lower()}: {message}")


@dataclass(slots=True)
class Hello:
    """Session start: sent by the device at boot and in answer to the host's hello, which
    resets the device's command sequence and disarms it. The host sends zeros for the limits."""

    protocol_version: int
    watchdog_ms: int
    sensor_period_us: int
    lower_deg: tuple[float, ...]
    upper_deg: tuple[float, ...]
    trim_deg: tuple[float, ...]
    firmware_id: str
    TYPE: ClassVar[FrameType] = FrameType.HELLO


@dataclass(slots=True)
class Sensor:
    """One sample from the device.

    Attributes
    ----------
    seq : frame counter since boot (u32).
    t_us : device clock at the sample in [us], wrapping every 2^32 us (71.6 min).
    probe_pa : probe0 ports 1-5 then probe1 ports 1-5 in [Pa] (run columns probe0_p1_pa ...).
    tap_pa : wing taps ps0..ps6 in [Pa].
    servo_deg : applied servo positions la, ra, el, ru in [deg].
    last_cmd_seq : sequence number of the last command accepted in this session (0: none).
    status : :class:`Status` flags.
    tx_dropped, rx_bad, cmd_rejected : device counters (u16, wrapping): frames it dropped
        because the host was not reading, packets it rejected as corrupt, commands it rejected
        as stale, duplicate or invalid.
    """

    seq: int
    t_us: int
    probe_pa: tuple[float, ...]
    tap_pa: tuple[float, ...]
    servo_deg: tuple[float, ...]
    last_cmd_seq: int
    status: int
    tx_dropped: int = 0
    rx_bad: int = 0
    cmd_rejected: int = 0
    TYPE: ClassVar[FrameType] = FrameType.SENSOR

    @property
    def armed(self) -> bool:
        return bool(self.status & Status.ARMED)

    @property
    def failsafe(self) -> bool:
        return bool(self.status & Status.FAILSAFE)

    @property
    def live(self) -> bool:
        """Armed and not in failsafe: the device applies commands."""
        return self.status & (Status.ARMED | Status.FAILSAFE) == Status.ARMED


@dataclass(slots=True)
class Command:
    """Servo command: deflections la, ra, el, ru in [deg] (tusk conventions) and
    :class:`CommandFlag` flags. ``seq`` must increase (serial-number arithmetic, u32);
    ``ref_seq`` is the seq of the sensor frame the command was computed from: the device
    rejects a command whose frame was sampled a watchdog time or more ago (STALE_DATA). On the
    wire ``ref_seq`` follows ``seq``."""

    seq: int
    u_deg: tuple[float, ...]
    flags: int = 0
    ref_seq: int = 0
    TYPE: ClassVar[FrameType] = FrameType.COMMAND


@dataclass(slots=True)
class TimeSync:
    """Four-timestamp round trip: the host sends t1 (its clock in [us]); the device echoes it
    with t2 (its clock when the request arrived) and t3 (when the reply left)."""

    sync_id: int
    t1_host_us: int
    t2_mcu_us: int = 0
    t3_mcu_us: int = 0
    TYPE: ClassVar[FrameType] = FrameType.TIME_SYNC


@dataclass(slots=True)
class Error:
    """The device rejected something: ``code`` is an :class:`ErrorCode`, ``value`` its detail
    (the rejected command's seq, the bad CRC, length, version or type)."""

    code: int
    value: int
    TYPE: ClassVar[FrameType] = FrameType.ERROR


Frame = Union[Hello, Sensor, Command, TimeSync, Error]  # noqa: UP007 (a runtime alias)

_HEADER = struct.Struct("<BB")
_CRC = struct.Struct("<H")
_LAYOUT = {
    FrameType.HELLO: struct.Struct("<HHI4f4f4f16s"),
    FrameType.SENSOR: struct.Struct("<II10f7f4fIHHHH"),
    FrameType.COMMAND: struct.Struct("<II4fB"),
    FrameType.TIME_SYNC: struct.Struct("<IQII"),
    FrameType.ERROR: struct.Struct("<HI"),
}
BODY_SIZE = {t: s.size + 4 for t, s in _LAYOUT.items()}
_LAYOUT_OF = {
    Hello: _LAYOUT[FrameType.HELLO],
    Sensor: _LAYOUT[FrameType.SENSOR],
    Command: _LAYOUT[FrameType.COMMAND],
    TimeSync: _LAYOUT[FrameType.TIME_SYNC],
    Error: _LAYOUT[FrameType.ERROR],
}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


def _fields(frame: Frame) -> tuple:
    if isinstance(frame, Sensor):
        return (
            frame.seq,
            frame.t_us,
            *frame.probe_pa,
            *frame.tap_pa,
            *frame.servo_deg,
            frame.last_cmd_seq,
            frame.status,
            frame.tx_dropped,
            frame.rx_bad,
            frame.cmd_rejected,
        )
    if isinstance(frame, Command):
        return (frame.seq, frame.ref_seq, *frame.u_deg, frame.flags)
    if isinstance(frame, TimeSync):
        return (frame.sync_id, frame.t1_host_us, frame.t2_mcu_us, frame.t3_mcu_us)
    if isinstance(frame, Hello):
        ident = frame.firmware_id.encode("ascii")
        if len(ident) > FIRMWARE_ID_LEN:
            raise ProtocolError(f"firmware_id {frame.firmware_id!r} is longer than 16 bytes")
        return (
            frame.protocol_version,
            frame.watchdog_ms,
            frame.sensor_period_us,
            *frame.lower_deg,
            *frame.upper_deg,
            *frame.trim_deg,
            ident,
        )
    return (frame.code, frame.value)


def encode_body(frame: Frame) -> bytes:
    """Version, type, payload and CRC of ``frame``, before COBS."""
    if type(frame) not in _LAYOUT_OF:
        raise ProtocolError(f"cannot encode {type(frame).__name__}: not a protocol frame")
    try:
        payload = _LAYOUT_OF[type(frame)].pack(*_fields(frame))
        body = _HEADER.pack(PROTOCOL_VERSION, frame.TYPE) + payload
    except (struct.error, OverflowError, UnicodeEncodeError) as exc:
        raise ProtocolError(f"cannot encode {frame!r}: {exc}") from exc
    return body + _CRC.pack(crc16(body))


def encode(frame: Frame) -> bytes:
    """Wire bytes of ``frame``: COBS-encoded body plus the 0x00 delimiter."""
    return cobs.encode(encode_body(frame)) + b"\x00"


def _unpack(ftype: FrameType, body: bytes) -> Frame:
    v = _LAYOUT[ftype].unpack_from(body, 2)
    if ftype is FrameType.SENSOR:
        return Sensor(v[0], v[1], v[2:12], v[12:19], v[19:23], v[23], v[24], v[25], v[26], v[27])
    if ftype is FrameType.COMMAND:
        return Command(v[0], v[2:6], v[6], v[1])
    if ftype is FrameType.TIME_SYNC:
        return TimeSync(*v)
    if ftype is FrameType.HELLO:
        ident = v[15].rstrip(b"\x00").decode("ascii", "replace")
        return Hello(v[0], v[1], v[2], v[3:7], v[7:11], v[11:15], ident)
    return Error(*v)


_TYPES = {t.value: t for t in FrameType}


def decode_packet(packet: bytes) -> Frame:
    """Decode one packet (the bytes between two delimiters).

    Raises
    ------
    FrameError
        (a :class:`~tusk.errors.ProtocolError`) on bad COBS, a short or wrong-length body, a
        CRC mismatch, another protocol version or an unknown frame type.
    """
    try:
        body = cobs.decode(packet)
    except cobs.CobsError as exc:
        raise FrameError(ErrorCode.COBS, len(packet), str(exc)) from None
    n = len(body)
    if n < 4:
        raise FrameError(ErrorCode.LENGTH, n, f"body of {n} bytes is shorter than 4")
    (crc,) = _CRC.unpack_from(body, n - 2)
    if crc16(body[:-2]) != crc:
        raise FrameError(ErrorCode.CRC, crc, f"CRC {crc:#06x} does not match the {n}-byte body")
    if body[0] != PROTOCOL_VERSION:
        raise FrameError(
            ErrorCode.VERSION,
            body[0],
            f"protocol version {body[0]}, this host speaks {PROTOCOL_VERSION}",
        )
    ftype = _TYPES.get(body[1])
    if ftype is None:
        raise FrameError(ErrorCode.TYPE, body[1], f"unknown frame type {body[1]}")
    if n != BODY_SIZE[ftype]:
        raise FrameError(
            ErrorCode.LENGTH,
            n,
            f"{ftype.name.lower()} body of {n} bytes, expected {BODY_SIZE[ftype]}",
        )
    return _unpack(ftype, body)


class FrameDecoder:
    """Split a byte stream at 0x00 delimiters and decode the packets.

    Corrupt packets are counted and skipped, never returned; a run longer than any valid frame
    is discarded up to the next delimiter. Empty packets (two delimiters in a row) are ignored.

    Attributes
    ----------
    corrupted : packets rejected so far.
    errors : rejections by :class:`ErrorCode`.
    """

    def __init__(self) -> None:
        self._buf = b""
        self._discarding = False
        self.corrupted = 0
        self.errors: dict[ErrorCode, int] = {}

    def reset(self) -> None:
        """Forget a partial packet (after a reconnect)."""
        self._buf = b""
        self._discarding = False

    def _reject(self, code: ErrorCode) -> None:
        self.corrupted += 1
        self.errors[code] = self.errors.get(code, 0) + 1

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the frames they complete, oldest first."""
        data = bytes(data)
        if self._discarding:
            cut = data.find(0)
            if cut < 0:
                return []
            self._discarding = False
            self._reject(ErrorCode.OVERSIZE)
            data = data[cut + 1 :]
        elif self._buf:
            data = self._buf + data
        *packets, rest = data.split(b"\x00")
        if len(rest) > MAX_WIRE:  # longer than any frame: drop it up to the next delimiter
            self._buf, self._discarding = b"", True
        else:
            self._buf = rest
        frames = []
        for packet in packets:
            if not packet:
                continue
            if len(packet) > MAX_WIRE:
                self._reject(ErrorCode.OVERSIZE)
                continue
            try:
                frames.append(decode_packet(packet))
            except FrameError as exc:
                self._reject(exc.code)
        return frames


FRAME_CLASSES: dict[str, type] = {
    "hello": Hello,
    "sensor": Sensor,
    "command": Command,
    "time_sync": TimeSync,
    "error": Error,
}
_NAMES = {cls: name for name, cls in FRAME_CLASSES.items()}


def frame_to_dict(frame: Frame) -> dict:
    """``{"type": name, field: value, ...}`` with tuples as lists (JSON-ready)."""
    out: dict = {"type": _NAMES[type(frame)]}
    for f in dataclasses.fields(frame):
        value = getattr(frame, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def frame_from_dict(fields: dict) -> Frame:
    """Inverse of :func:`frame_to_dict`."""
    try:
        cls = FRAME_CLASSES[fields["type"]]
        values = {
            k: tuple(v) if isinstance(v, list) else v for k, v in fields.items() if k != "type"
        }
        return cls(**values)
    except (KeyError, TypeError) as exc:
        raise ProtocolError(f"not a frame description: {fields!r} ({exc})") from exc

"""Write firmware/vectors/frames.json: the shared protocol test vectors.

The frame fields below are chosen by hand (every float exact in float32, counters and clocks at
their wrap points, every flag); the wire bytes are recorded once with tusk's Python encoder so
that the C decoder can be held to them, and the invalid packets are built from those bytes with
one defect each. The tests decode every vector with both implementations and compare decoded
fields, never encoded bytes. Run this only when the protocol version changes:

    .venv/bin/python firmware/vectors/make_frames.py
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

from tusk.io import cobs
from tusk.io.protocol import (
    PROTOCOL_VERSION,
    Command,
    Error,
    Hello,
    Sensor,
    TimeSync,
    crc16,
    encode,
    encode_body,
    frame_to_dict,
)

OUT = Path(__file__).with_name("frames.json")

FRAMES = {
    "hello_device": Hello(
        1,
        50,
        2500,
        (-25.0, -25.0, -20.0, -30.0),
        (25.0, 25.0, 20.0, 30.0),
        (0.0, 0.0, 2.0, 0.0),
        "tusk-teensy-1.0",
    ),
    "hello_host": Hello(1, 0, 0, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, "tusk-host"),
    "hello_id_16_chars": Hello(
        1, 65535, 4294967295, (-1.5,) * 4, (1.5,) * 4, (0.25,) * 4, "ABCDEFGHIJKLMNOP"
    ),
    "sensor_typical": Sensor(
        1234,
        567890,
        (61.25, 12.5, -3.75, 8.0, -8.0, 60.5, 11.0, -4.25, 7.5, -7.5),
        (-20.5, -15.25, -2.0, 10.75, -18.0, -12.5, 9.0),
        (3.5, -3.5, 1.25, -0.5),
        1233,
        0x0001,
        0,
        0,
        0,
    ),
    "sensor_boot": Sensor(0, 0, (0.0,) * 10, (0.0,) * 7, (0.0, 0.0, 2.0, 0.0), 0, 0x0002),
    "sensor_wrap_all_flags": Sensor(
        4294967295,
        4294967295,
        tuple(float(-k) * 1024.0 for k in range(10)),
        tuple(1e-3 * 2.0**-10 * k for k in range(7)),
        (25.0, -25.0, 20.0, -30.0),
        4294967295,
        0x003F,
        65535,
        65535,
        65535,
    ),
    "sensor_tiny_and_huge": Sensor(
        7,
        2**31,
        (2.0**-126, -(2.0**-149), 3.0e38, -3.0e38, 1.0, -1.0, 0.5, -0.5, -0.0, 100000.0),
        (0.125,) * 7,
        (0.0,) * 4,
        6,
        0x0009,
        1,
        2,
        3,
    ),
    "command_arm": Command(1, (10.0, -10.0, 3.0, 30.0), 0x01, 0),
    "command_plain": Command(2, (1.5, -2.25, -20.0, 0.0), 0x00, 1233),
    "command_disarm": Command(4294967295, (0.0,) * 4, 0x02, 4294967295),
    "command_odd_values": Command(
        0x01010101, (1.0000001, -1.0000001, 2.5, -2.5), 0x01, 0x02020202
    ),
    "time_sync_request": TimeSync(1, 1_700_000_000_123_456),
    "time_sync_reply": TimeSync(4294967295, 2**64 - 1, 4294967000, 296),
    "error_stale": Error(6, 41),
    "error_crc": Error(1, 0xBEEF),
}


def _body(version: int, ftype: int, payload: bytes) -> bytes:
    body = struct.pack("<BB", version, ftype) + payload
    return body + struct.pack("<H", crc16(body))


def invalid_packets() -> dict[str, tuple[str, str]]:
    """name -> (packet hex without delimiter, expected error)."""
    good = encode_body(FRAMES["command_plain"])
    payload = good[2:-2]
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x01
    flipped = bytearray(good)
    flipped[5] ^= 0x10
    sensor = encode(FRAMES["sensor_typical"])[:-1]
    return {
        "crc_byte_flipped": (cobs.encode(bytes(bad_crc)).hex(), "crc"),
        "payload_bit_flipped": (cobs.encode(bytes(flipped)).hex(), "crc"),
        "version_2": (cobs.encode(_body(PROTOCOL_VERSION + 1, 3, payload)).hex(), "version"),
        "version_0": (cobs.encode(_body(0, 3, payload)).hex(), "version"),
        "unknown_type": (cobs.encode(_body(PROTOCOL_VERSION, 0x7F, payload)).hex(), "type"),
        "type_zero": (cobs.encode(_body(PROTOCOL_VERSION, 0, payload)).hex(), "type"),
        "command_too_short": (
            cobs.encode(_body(PROTOCOL_VERSION, 3, payload[:-1])).hex(),
            "length",
        ),
        "command_too_long": (
            cobs.encode(_body(PROTOCOL_VERSION, 3, payload + b"\x01")).hex(),
            "length",
        ),
        "body_3_bytes": (cobs.encode(b"\x01\x03\x05").hex(), "length"),
        "cobs_block_past_end": ("05010203", "cobs"),
        "sensor_truncated": (sensor[: len(sensor) // 2].hex(), "cobs"),
        "sensor_byte_dropped": ((sensor[:40] + sensor[41:]).hex(), "cobs"),  # last block overruns
    }


# COBS vectors from the Cheshire-Baker examples (as listed on Wikipedia), written out by hand;
# "alternatives" are other valid encodings of the same bytes.
def cobs_vectors() -> list[dict]:
    run254 = bytes(range(1, 255)).hex()
    run255 = bytes(range(1, 256)).hex()
    from2, from3 = bytes(range(2, 256)).hex(), bytes(range(3, 256)).hex()
    return [
        {"raw": "", "encoded": "01"},
        {"raw": "00", "encoded": "0101"},
        {"raw": "0000", "encoded": "010101"},
        {"raw": "00110000", "encoded": "0102110101"},
        {"raw": "11220033", "encoded": "0311220233"},
        {"raw": "11223344", "encoded": "0511223344"},
        {"raw": "11000000", "encoded": "0211010101"},
        {"raw": run254, "encoded": "ff" + run254, "alternatives": ["ff" + run254 + "01"]},
        {
            "raw": "00" + run254,
            "encoded": "01ff" + run254,
            "alternatives": ["01ff" + run254 + "01"],
        },
        {"raw": run255, "encoded": "ff" + run254 + "02ff"},
        {"raw": from2 + "00", "encoded": "ff" + from2 + "0101"},
        {"raw": from3 + "0001", "encoded": "fe" + from3 + "0201"},
    ]


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _jsonable(frame) -> dict:
    """The fields as the wire carries them (floats rounded to float32)."""
    fields = frame_to_dict(frame)
    for name, value in fields.items():
        if isinstance(value, list) and isinstance(value[0], float):
            fields[name] = [_float32(v) for v in value]
    return fields


def main() -> None:
    doc = {
        "protocol_version": PROTOCOL_VERSION,
        "note": "generated by make_frames.py; compare decoded fields, not encoded bytes",
        "crc": [
            {"hex": b"123456789".hex(), "crc": "29b1"},
            {"hex": "", "crc": "ffff"},
            {"hex": "00", "crc": "e1f0"},
        ],
        "cobs": cobs_vectors(),
        "frames": [
            {"name": name, "fields": _jsonable(f), "wire": encode(f).hex()}
            for name, f in FRAMES.items()
        ],
        "invalid": [
            {"name": name, "packet": packet, "error": error}
            for name, (packet, error) in invalid_packets().items()
        ],
    }
    # one vector per line: readable diffs
    lines = []
    for key, value in doc.items():
        if isinstance(value, list):
            items = ",\n  ".join(json.dumps(v) for v in value)
            lines.append(f' "{key}": [\n  {items}\n ]')
        else:
            lines.append(f" {json.dumps(key)}: {json.dumps(value)}")
    OUT.write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()

"""The Python codec: shared vectors, round trips, rejection of every defect, stream decoding, and
a property-based fuzz (no crash, no corrupted frame ever accepted)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tusk.errors import ProtocolError
from tusk.io import cobs
from tusk.io import protocol as P

VECTOR_DIR = Path(__file__).resolve().parents[1] / "firmware" / "vectors"
VECTORS = json.loads((VECTOR_DIR / "frames.json").read_text())


def test_crc_check_value_and_vectors():
    assert P.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value
    for v in VECTORS["crc"]:
        assert P.crc16(bytes.fromhex(v["hex"])) == int(v["crc"], 16)


@pytest.mark.parametrize("vector", VECTORS["cobs"], ids=lambda v: v["raw"][:12] or "empty")
def test_cobs_vectors_decode_every_valid_encoding(vector):
    raw = bytes.fromhex(vector["raw"])
    for encoded in [vector["encoded"], *vector.get("alternatives", [])]:
        assert cobs.decode(bytes.fromhex(encoded)) == raw
    ours = cobs.encode(raw)
    assert 0 not in ours
    assert cobs.decode(ours) == raw


def test_cobs_encoders_may_differ_only_on_a_254_byte_tail():
    run = bytes(range(1, 255))
    assert cobs.encode(run) == b"\xff" + run + b"\x01"  # ours keeps the trailing code
    assert cobs.decode(b"\xff" + run) == cobs.decode(b"\xff" + run + b"\x01") == run


@pytest.mark.parametrize("bad", ["00", "0501", "03110022", "ff01"])
def test_cobs_rejects_malformed(bad):
    with pytest.raises(cobs.CobsError):
        cobs.decode(bytes.fromhex(bad))


@pytest.mark.parametrize("vector", VECTORS["frames"], ids=lambda v: v["name"])
def test_frame_vectors_decode_to_their_fields(vector):
    wire = bytes.fromhex(vector["wire"])
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    frame = P.decode_packet(wire[:-1])
    assert P.frame_to_dict(frame) == vector["fields"]
    again = P.decode_packet(P.encode(P.frame_from_dict(vector["fields"]))[:-1])
    assert P.frame_to_dict(again) == vector["fields"]


@pytest.mark.parametrize("vector", VECTORS["invalid"], ids=lambda v: v["name"])
def test_invalid_vectors_are_rejected_with_their_reason(vector):
    with pytest.raises(P.FrameError) as info:
        P.decode_packet(bytes.fromhex(vector["packet"]))
    assert info.value.code.name.lower() == vector["error"]
    assert isinstance(info.value, ProtocolError) and isinstance(info.value, ValueError)


def test_frame_sizes_match_the_spec():
    # docs/protocol.md: body = 2 header + payload + 2 CRC
    assert P.BODY_SIZE == {
        P.FrameType.HELLO: 76,
        P.FrameType.SENSOR: 108,
        P.FrameType.COMMAND: 29,
        P.FrameType.TIME_SYNC: 24,
        P.FrameType.ERROR: 10,
    }
    assert max(P.BODY_SIZE.values()) <= P.MAX_BODY


def test_fields_are_little_endian_at_documented_offsets():
    body = P.encode_body(P.Command(0x01020304, (1.0, -2.0, 0.5, 0.0), 0x01, 0x0A0B0C0D))
    assert body[:2] == bytes([1, 3])  # version 1, type command
    assert body[2:6] == bytes([4, 3, 2, 1])
    assert body[6:10] == bytes([0x0D, 0x0C, 0x0B, 0x0A])  # ref_seq
    assert struct.unpack("<f", body[10:14])[0] == 1.0
    assert body[26] == 0x01
    assert int.from_bytes(body[27:29], "little") == P.crc16(body[:27])


def test_encode_rejects_unrepresentable_fields():
    with pytest.raises(ProtocolError, match="cannot encode"):
        P.encode(P.Command(-1, (0.0,) * 4))
    with pytest.raises(ProtocolError, match="cannot encode"):
        P.encode(P.Command(1, (1e39, 0.0, 0.0, 0.0)))
    with pytest.raises(ProtocolError, match="longer than 16"):
        P.encode(P.Hello(1, 0, 0, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, "x" * 17))
    with pytest.raises(ProtocolError, match="not a protocol frame"):
        P.encode("hello")


def _sensor(seq: int) -> P.Sensor:
    return P.Sensor(
        seq,
        1000 * seq,
        tuple(float(k + seq) for k in range(10)),
        (0.5,) * 7,
        (1.0, 2.0, 3.0, 4.0),
        seq - 1,
        1,
    )


def test_stream_decoder_handles_any_split_and_ignores_empty_packets():
    wire = b"\x00\x00" + b"".join(P.encode(_sensor(s)) for s in range(1, 6))
    for chunk in (1, 3, 7, 50, len(wire)):
        decoder = P.FrameDecoder()
        frames = []
        for i in range(0, len(wire), chunk):
            frames += decoder.feed(wire[i : i + chunk])
        assert [f.seq for f in frames] == [1, 2, 3, 4, 5]
        assert decoder.corrupted == 0


def test_stream_decoder_skips_garbage_and_oversize_runs():
    decoder = P.FrameDecoder()
    junk = bytes(range(1, 256)) * 3  # 765 bytes without a delimiter
    frames = decoder.feed(P.encode(_sensor(1)) + junk[:100])
    frames += decoder.feed(junk[100:] + b"\x00" + b"\x13\x37\x00" + P.encode(_sensor(2)))
    assert [f.seq for f in frames] == [1, 2]
    assert decoder.errors == {P.ErrorCode.OVERSIZE: 1, P.ErrorCode.COBS: 1}


# --- fuzz --------------------------------------------------------------------------------------
FUZZ = settings(
    derandomize=True, max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
GOOD = [
    P.encode(_sensor(7)),
    P.encode(P.Command(9, (1.0, -1.0, 0.25, 3.5), 1)),
    P.encode(P.TimeSync(3, 123456789, 42, 43)),
]


@FUZZ
@given(data=st.binary(max_size=400))
def test_fuzz_arbitrary_bytes_never_crash(data):
    decoder = P.FrameDecoder()
    for frame in decoder.feed(data):
        # anything accepted from noise must at least be a well-formed frame
        assert P.decode_packet(P.encode(frame)[:-1]) == frame


@st.composite
def corruptions(draw):
    """A valid frame, corrupted by bit flips, dropped, inserted or truncated bytes."""
    wire = bytearray(draw(st.sampled_from(GOOD)))
    kind = draw(st.sampled_from(["flip", "drop", "insert", "truncate"]))
    n = draw(st.integers(1, 3))
    for _ in range(n):
        at = draw(st.integers(0, len(wire) - 1))
        if kind == "flip":
            wire[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "drop" and len(wire) > 2:
            del wire[at]
        elif kind == "insert":
            wire.insert(at, draw(st.integers(0, 255)))
        elif kind == "truncate":
            del wire[max(1, at) :]
    return bytes(wire)


@FUZZ
@given(wire=corruptions(), tail=st.sampled_from([b"", b"\x00"]))
def test_fuzz_no_corrupted_frame_is_accepted(wire, tail):
    frames = P.FrameDecoder().feed(wire + tail)
    # a mutation can only leave the original intact (e.g. a flip inside the delimiter's
    # successor), never produce a different valid frame
    originals = [P.decode_packet(g[:-1]) for g in GOOD]
    for frame in frames:
        assert frame in originals
        assert P.encode(frame) in wire + tail


@FUZZ
@given(
    seq=st.integers(0, 2**32 - 1),
    t=st.integers(0, 2**32 - 1),
    values=st.lists(st.floats(width=32, allow_nan=False), min_size=21, max_size=21),
    status=st.integers(0, 0xFFFF),
)
def test_fuzz_sensor_round_trip(seq, t, values, status):
    frame = P.Sensor(
        seq, t, tuple(values[:10]), tuple(values[10:17]), tuple(values[17:]), seq, status, 1, 2, 3
    )
    back = P.FrameDecoder().feed(P.encode(frame))
    assert len(back) == 1
    got = back[0]
    assert (got.seq, got.t_us, got.status) == (seq, t, status)
    assert np.array_equal(np.float32(got.probe_pa), np.float32(values[:10]))
    signs = [
        (math.copysign(1, a), math.copysign(1, b))
        for a, b in zip(got.servo_deg, values[17:], strict=True)
    ]
    assert all(a == b for a, b in signs)

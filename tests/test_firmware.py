"""The firmware's C protocol and safety code, compiled by gcc, held to the shared vectors and to
the Python implementation: decoded payloads compared, never encoded bytes."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from tusk.io import cobs
from tusk.io import protocol as P
from tusk.io.device.safety import SafetyConfig
from tusk.io.protocol import frame_from_dict, frame_to_dict

from .test_io_protocol import VECTORS
from .test_io_pty import build_firmware_or_skip
from .test_io_safety import SCENARIOS, assert_states_equal, run_python


@pytest.fixture(scope="session")
def firmware(tmp_path_factory):
    return build_firmware_or_skip(tmp_path_factory)


def check(firmware, mode: str, lines: list[str]) -> list[str]:
    proc = subprocess.run(
        [str(firmware["check"]), mode],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    out = proc.stdout.splitlines()
    assert len(out) == len(lines), proc.stderr
    return out


def test_c_crc_matches_vectors(firmware):
    got = check(firmware, "crc", [v["hex"] or " " for v in VECTORS["crc"]])
    assert got == [v["crc"] for v in VECTORS["crc"]]


def test_c_cobs_decodes_every_valid_encoding_and_python_decodes_c(firmware):
    for vector in VECTORS["cobs"]:
        encodings = [vector["encoded"], *vector.get("alternatives", [])]
        decoded = check(firmware, "cobs-decode", encodings)
        assert decoded == [vector["raw"]] * len(encodings)
        (c_encoded,) = check(firmware, "cobs-encode", [vector["raw"] or " "])
        assert cobs.decode(bytes.fromhex(c_encoded)).hex() == vector["raw"]
        # and the C decoder reads Python's encoding
        ours = cobs.encode(bytes.fromhex(vector["raw"])).hex()
        assert check(firmware, "cobs-decode", [ours]) == [vector["raw"]]


def _same_fields(c_json: dict, fields: dict) -> None:
    assert c_json.keys() == fields.keys()
    for key, value in fields.items():
        if isinstance(value, list):
            assert np.array_equal(np.float32(c_json[key]), np.float32(value)), key
        else:
            assert c_json[key] == value, key


def test_c_decodes_the_frame_vectors(firmware):
    got = check(firmware, "decode", [v["wire"][:-2] for v in VECTORS["frames"]])
    for line, vector in zip(got, VECTORS["frames"], strict=True):
        _same_fields(json.loads(line), vector["fields"])


def _encode_line(fields: dict) -> str:
    f = frame_from_dict(fields)

    def floats(v):
        return " ".join(repr(float(x)) for x in v)

    if isinstance(f, P.Hello):
        return (
            f"hello {f.protocol_version} {f.watchdog_ms} {f.sensor_period_us} "
            f"{floats(f.lower_deg)} {floats(f.upper_deg)} {floats(f.trim_deg)} "
            f"{f.firmware_id}"
        )
    if isinstance(f, P.Sensor):
        return (
            f"sensor {f.seq} {f.t_us} {floats(f.probe_pa)} {floats(f.tap_pa)} "
            f"{floats(f.servo_deg)} {f.last_cmd_seq} {f.status} {f.tx_dropped} {f.rx_bad} "
            f"{f.cmd_rejected}"
        )
    if isinstance(f, P.Command):
        return f"command {f.seq} {f.ref_seq} {floats(f.u_deg)} {f.flags}"
    if isinstance(f, P.TimeSync):
        return f"time_sync {f.sync_id} {f.t1_host_us} {f.t2_mcu_us} {f.t3_mcu_us}"
    return f"error {f.code} {f.value}"


def test_python_decodes_what_c_encodes(firmware):
    got = check(firmware, "encode", [_encode_line(v["fields"]) for v in VECTORS["frames"]])
    for wire_hex, vector in zip(got, VECTORS["frames"], strict=True):
        wire = bytes.fromhex(wire_hex)
        assert wire.endswith(b"\x00") and wire.count(0) == 1
        assert frame_to_dict(P.decode_packet(wire[:-1])) == vector["fields"]


def test_c_decodes_what_python_encodes(firmware):
    frames = [frame_from_dict(v["fields"]) for v in VECTORS["frames"]]
    got = check(firmware, "decode", [P.encode(f)[:-1].hex() for f in frames])
    for line, vector in zip(got, VECTORS["frames"], strict=True):
        _same_fields(json.loads(line), vector["fields"])


def test_c_rejects_the_invalid_vectors_with_the_same_reason(firmware):
    got = check(firmware, "decode", [v["packet"] for v in VECTORS["invalid"]])
    for line, vector in zip(got, VECTORS["invalid"], strict=True):
        code = int(P.ErrorCode[vector["error"].upper()])
        assert json.loads(line) == {"error": code}, vector["name"]


def _safety_lines(steps) -> list[str]:
    c = SCENARIOS["config"]
    config = [c["watchdog_us"], *c["lower_deg"], *c["upper_deg"], *c["trim_deg"]]
    init = " ".join(str(v) for v in config)
    lines = [f"init {init}"]
    for event, _ in steps:
        lines.append(" ".join(str(v) for v in event))
    return lines


def _parse_state(line: str) -> list:
    parts = line.split()
    return [*(int(p) for p in parts[:5]), *(float(p) for p in parts[5:])]


@pytest.mark.parametrize("scenario", SCENARIOS["scenarios"], ids=lambda s: s["name"])
def test_c_safety_follows_the_scenarios_like_python(firmware, scenario):
    lines = check(firmware, "safety", _safety_lines(scenario["steps"]))
    out = [_parse_state(line) for line in lines]
    assert_states_equal(out[:1], [SCENARIOS["boot_state"]])
    expected = [e for _, e in scenario["steps"]]
    assert_states_equal(out[1:], expected)
    assert_states_equal(run_python(scenario["steps"]), out[1:])


def test_c_safety_init_rejects_trim_outside_limits(firmware):
    (line,) = check(firmware, "safety", ["init 50000 -25 -25 -25 -25 25 25 25 25 0 0 40 0"])
    assert _parse_state(line)[0] == -1
    with pytest.raises(ValueError):
        SafetyConfig(trim_deg=(0.0, 0.0, 40.0, 0.0)).validate()


def _run_sketch(firmware, input_bytes: bytes, ms: int, tx_room: int = 4096, input_at_ms=0):
    if "sketch_check" not in firmware:
        pytest.skip("no C++ compiler (g++ or c++): the Teensy sketch check compiles it")
    args = [str(firmware["sketch_check"]), str(ms), str(tx_room), str(input_at_ms)]
    proc = subprocess.run(args, input=input_bytes, capture_output=True, timeout=30, check=True)
    pulses = [int(v) for v in proc.stderr.split()]
    return P.FrameDecoder().feed(proc.stdout), pulses


def test_teensy_sketch_speaks_the_protocol_on_host_stand_ins(firmware):
    hello = P.Hello(1, 0, 0, (0.0,) * 4, (0.0,) * 4, (0.0,) * 4, "tusk-host")
    # arrives at 10 ms, answering frame 3 (sampled at 7.5 ms)
    command = P.Command(1, (5.0, -5.0, 30.0, 0.0), P.CommandFlag.ARM, ref_seq=3)
    frames, pulses = _run_sketch(
        firmware, P.encode(hello) + P.encode(command), ms=100, input_at_ms=10
    )
    hellos = [f for f in frames if isinstance(f, P.Hello)]
    got = [f for f in frames if isinstance(f, P.Sensor)]
    assert [h.firmware_id for h in hellos] == ["tusk-teensy-1.0"] * 2  # boot, and the answer
    assert hellos[0].sensor_period_us == 2500 and hellos[0].watchdog_ms == 50
    assert len(got) == 40 and [f.seq for f in got] == list(range(40))
    # the stand-in ADC reads 10 counts per channel above the boot zero: Pa scale per channel
    probe = np.array(got[0].probe_pa + got[0].tap_pa)
    assert probe[0] == 0.0
    assert np.allclose(probe[1:] / np.arange(1, 17), 10 * 3.3 / 4096 / 0.667 * 1000, rtol=1e-5)
    live = [f for f in got if f.live]
    assert live[0].servo_deg == (5.0, -5.0, 25.0, 0.0) and live[0].status & P.Status.CLAMPED
    # no further command: the watchdog took the servos back to trim (1500 us pulses)
    assert got[-1].status & P.Status.WATCHDOG and got[-1].servo_deg == (0.0,) * 4
    assert 19 <= len(live) <= 21  # 50 ms of 2.5 ms frames
    assert pulses == [1500, 1500, 1500, 1500]


def test_teensy_sketch_drops_frames_when_usb_has_no_room(firmware):
    hello = len(P.encode(P.Hello(1, 50, 2500, (-25.0,) * 4, (25.0,) * 4, (0.0,) * 4, "x")))
    room = 100  # fits a HELLO, not a sensor frame
    assert hello <= room < len(P.encode(P.Sensor(1, 1, (1.0,) * 10, (1.0,) * 7, (1.0,) * 4, 1, 1)))
    frames, _ = _run_sketch(firmware, b"", ms=50, tx_room=room)
    assert [type(f) for f in frames] == [P.Hello]  # the sensor frames were dropped, not waited on

"""Benchmark of tusk.io: the codec per frame, and the onboard loop against a device over a pty.

    .venv/bin/python benchmarks/bench_io.py                      # codec + 10 s loop at 400 Hz
    .venv/bin/python benchmarks/bench_io.py --duration 60 --compute affine --json out.json
    .venv/bin/python benchmarks/bench_io.py --sweep 400,800,1600,2400 --duration 5
    .venv/bin/python benchmarks/bench_io.py --device c           # the firmware's C peer

The device runs in its own process (``python -m tusk.io``, the Python emulator with the
stand-in plant, or the C peer), so it does not share the interpreter with the loop. ``--compute``
picks the stand-in for the pipeline: ``noop``, ``affine`` (a control-affine model evaluation
and a closed-form allocation on 4 surfaces, in numpy: about what the real pipeline costs
without torch), ``sleep:MS``, or ``module:function`` taking a sensor frame and returning
``(u_cmd_deg, extras)``. Aims (issue 7): rate within 1 % of the target, compute p99 under 2 ms,
under 0.1 % missed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import shutil
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

from tusk.io import OnboardLoop, SerialLink, cpeer
from tusk.io import protocol as P
from tusk.io.device import PtyProcess


def bench_codec(number: int = 20000) -> dict:
    """Microseconds per frame, best of 5 repeats: decode (COBS + CRC + struct) of a typical
    sensor frame (noisy pressures: few zero bytes) and of one with integer-valued floats (many
    zero bytes, so many COBS blocks), stream decoding, and encoding."""
    rng = np.random.default_rng(0)
    typical = P.Sensor(
        123456,
        987654321,
        tuple(rng.normal(50, 5, 10)),
        tuple(rng.normal(-20, 5, 7)),
        tuple(rng.normal(0, 3, 4)),
        123455,
        1,
    )
    zeros = P.Sensor(
        123456,
        987654321,
        tuple(50.0 + k for k in range(10)),
        tuple(-20.0 + k for k in range(7)),
        (1.0, -1.0, 0.5, 0.0),
        123455,
        1,
    )
    command = P.Command(7, (1.0, 2.0, 3.0, 4.0), 0)
    decoder = P.FrameDecoder()
    wire, wire_zeros = P.encode(typical), P.encode(zeros)

    def per_call_us(fn) -> float:
        return 1e6 * min(timeit.repeat(fn, number=number, repeat=5)) / number

    return {
        "sensor_wire_bytes": len(wire),
        "decode_sensor_us": per_call_us(lambda: P.decode_packet(wire[:-1])),
        "decode_sensor_many_zeros_us": per_call_us(lambda: P.decode_packet(wire_zeros[:-1])),
        "stream_decode_sensor_us": per_call_us(lambda: decoder.feed(wire)),
        "encode_command_us": per_call_us(lambda: P.encode(command)),
        "encode_sensor_us": per_call_us(lambda: P.encode(typical)),
    }


def affine_compute(seed: int = 0):
    """A stand-in pipeline: o from the pressures, y = A(o) + B(o) u, and the regularized
    least-squares allocation u = (B'WB + l I)^-1 B'W (y_des - A) on 4 surfaces."""
    rng = np.random.default_rng(seed)
    wa, wb = rng.normal(size=(6, 17)) * 1e-3, rng.normal(size=(24, 17)) * 1e-4
    b0 = rng.normal(size=(6, 4)) * 0.1
    weight, lam = np.diag([1.0, 1.0, 1.0, 10.0, 10.0, 10.0]), 1e-2
    y_des = np.array([0.0, 0.0, -5.0, 0.1, 0.0, 0.0])

    def compute(frame):
        o = np.asarray(frame.probe_pa + frame.tap_pa)
        a = wa @ o
        b = b0 + (wb @ o).reshape(6, 4)
        bw = b.T @ weight
        u = np.linalg.solve(bw @ b + lam * np.eye(4), bw @ (y_des - a))
        return np.clip(u, -25.0, 25.0), {}

    return compute


def make_compute(spec: str):
    if spec == "noop":
        return lambda frame: ((0.0, 0.0, 0.0, 0.0), {})
    if spec == "affine":
        return affine_compute()
    if spec.startswith("sleep:"):
        seconds = float(spec.split(":", 1)[1]) * 1e-3
        return lambda frame: (time.sleep(seconds), ((0.0,) * 4, {}))[1]
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def device_process(kind: str, rate_hz: float, build_dir: Path, realtime: bool) -> PtyProcess:
    """The device in a subprocess, not started: the Python emulator or the firmware's C peer."""
    if kind != "c":
        return PtyProcess.emulator("--rate", str(rate_hz), *(["--realtime"] if realtime else []))
    peer = cpeer.CPeer(cpeer.build(build_dir)["peer"], rate=rate_hz)
    if realtime and shutil.which("chrt"):
        peer.argv[:0] = ["chrt", "-f", "50"]
    return peer


def bench_loop(
    *,
    rate_hz: float,
    duration_s: float,
    compute: str,
    device: str,
    log_dir: Path | None,
    realtime: bool,
) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        dev = device_process(device, rate_hz, Path(tmp) / "fw", realtime)
        dev.start()
        try:
            with SerialLink(dev.path) as link:
                link.read_sensor(1.0)
                log = None if log_dir is None else log_dir / f"bench_{device}_{rate_hz:g}hz.csv"
                loop = OnboardLoop(
                    link, make_compute(compute), rate_hz=rate_hz, log_path=log, realtime=realtime
                )
                stats = loop.run(duration_s=duration_s)
        finally:
            device_report = dev.stop()
    s = stats.as_dict()
    s.pop("events")
    s["events"] = len(stats.events)
    s["device"] = device
    s["device_report"] = device_report
    s["compute"] = compute
    s["realtime"] = loop.realtime
    s["logged"] = log is not None
    s["meets_aims"] = stats.meets_aims(rate_hz)
    return s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rate", type=float, default=400.0, help="target sensor rate [Hz]")
    parser.add_argument("--duration", type=float, default=10.0, help="loop run length [s]")
    parser.add_argument("--compute", default="affine", help="noop | affine | sleep:MS | mod:fn")
    parser.add_argument("--device", choices=["python", "c"], default="python")
    parser.add_argument(
        "--sweep", help="comma-separated rates [Hz]: report the highest that meets the aims"
    )
    parser.add_argument("--no-log", action="store_true", help="do not write the run log")
    parser.add_argument(
        "--realtime", action="store_true", help="try SCHED_FIFO for the loop and the device"
    )
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)

    result = {
        "machine": {
            "python": platform.python_version(),
            "cpus": _cpu_count(),
            "load_avg_1min": _load(),
        },
        "codec": bench_codec(),
    }
    print("codec [us/frame]: " + ", ".join(f"{k} {v:.2f}" for k, v in result["codec"].items()))
    rates = [float(r) for r in args.sweep.split(",")] if args.sweep else [args.rate]
    runs = []
    with tempfile.TemporaryDirectory() as logs:
        for rate in rates:
            r = bench_loop(
                rate_hz=rate,
                duration_s=args.duration,
                compute=args.compute,
                device=args.device,
                log_dir=None if args.no_log else Path(logs),
                realtime=args.realtime,
            )
            runs.append(r)
            print(
                f"{rate:7.0f} Hz target: {r['rate_hz']:8.2f} Hz (device sent "
                f"{r['device_rate_hz']:.2f}), compute p50/p99/max "
                f"{r['compute_ms']['p50']:.3f}/{r['compute_ms']['p99']:.3f}/"
                f"{r['compute_ms']['max']:.3f} ms, frame->command p99 "
                f"{r['latency_ms']['p99']:.3f} ms, missed {r['missed_deadlines']} late + "
                f"{r['skipped_frames']} skipped + {r['lost_frames']} lost "
                f"({100 * r['missed_fraction']:.3f} %), meets aims: {r['meets_aims']}"
            )
    result["loop"] = runs
    ok = [r["target_rate_hz"] for r in runs if r["meets_aims"]]
    result["highest_rate_meeting_aims_hz"] = max(ok) if ok else None
    result["machine"]["load_avg_1min_after"] = _load()
    if args.sweep:
        print(f"highest rate meeting the aims: {result['highest_rate_meeting_aims_hz']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _cpu_count() -> int:
    import os

    return os.cpu_count() or 0


def _load() -> float:
    import os

    return os.getloadavg()[0]


if __name__ == "__main__":
    raise SystemExit(main())

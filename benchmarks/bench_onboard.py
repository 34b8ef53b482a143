"""Benchmark of the whole onboard system: `tusk onboard`'s loop against `tusk tunnel serve --pty`.

    .venv/bin/python benchmarks/bench_onboard.py --model affine_sym.safetensors
    .venv/bin/python benchmarks/bench_onboard.py --model M --duration 60 --realtime --json out.json
    .venv/bin/python benchmarks/bench_onboard.py --model M --sweep 400,600,800,1000 --duration 10

The device is the virtual tunnel served behind a pty in its own process (the `paper` tunnel:
servo and tubing dynamics, vane shedding); the loop runs here with the real pipeline: the
model's probe calibration, the wrench model, the controller set-up's allocator (--controller
FILE, default the built-in one; WrenchController through OnboardCompute, as `tusk onboard`
builds it), and its run log. Make a model with

    tusk tunnel simulate --campaign paper --out data/paper
    tusk train data/paper --model affine-sym --out affine_sym.safetensors

Reported per rate: achieved loop rate and the rate the device sent, compute latency (frame in
-> command computed) p50/p99/max, frame-to-command p99, missed deadlines, skipped and lost
frames and their share, the device's schedule overruns, and the load average before and after
(the machine is shared: the figures are only meaningful beside it). Aims (issue 7): rate within
1 % of the target, compute p99 under 2 ms, under 0.1 % missed.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

# One BLAS thread, before numpy loads, here and in the served tunnel (which inherits it): the
# loop's matrices are tiny, and BLAS worker threads do not inherit SCHED_FIFO.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from tusk.controller import ControllerSetup  # noqa: E402
from tusk.io import OnboardLoop, SerialLink  # noqa: E402
from tusk.io.device import PtyProcess  # noqa: E402
from tusk.io.host.pipeline import OnboardCompute, for_device  # noqa: E402
from tusk.learning import load_model  # noqa: E402
from tusk.runs import read_run, write_json  # noqa: E402
from tusk.tracking.setups import setup_speed_mps  # noqa: E402

RHO_KGM3 = 1.2041  # the tunnel's nominal air (20 degC, 101325 Pa)


def bench_rate(
    model_file: Path,
    *,
    rate_hz: float,
    duration_s: float,
    setup: Path | None,
    seed: int,
    realtime: bool,
    controller: ControllerSetup,
    keep: Path | None = None,
) -> dict:
    load_before = os.getloadavg()
    where = ["--setup", str(setup)] if setup else ["--alpha", "4", "--gust", "35"]
    device = PtyProcess.tunnel(
        "--rate",
        f"{rate_hz:g}",
        "--seed",
        str(seed),
        *where,
        *(["--realtime"] if realtime else []),
    )
    device.start()
    try:
        with SerialLink(device.path) as link, tempfile.TemporaryDirectory() as tmp:
            dev = link.device
            model = load_model(model_file)
            flown = for_device(
                controller, lower_deg=dev.lower_deg, upper_deg=dev.upper_deg, trim_deg=dev.trim_deg
            )
            run = read_run(setup) if setup else None
            target = flown.target_for(run) if run is not None else None
            speed = setup_speed_mps(run) if run is not None else None
            compute = OnboardCompute(
                flown.controller(model, target, speed_mps=speed, rate_hz=rate_hz),
                rate_hz=rate_hz,
                rho_kgm3=RHO_KGM3,
                trim_deg=dev.trim_deg,
            )
            compute.warm_up(link)
            log = (keep or Path(tmp)) / f"onboard_{rate_hz:g}hz.csv"
            loop = OnboardLoop(
                link,
                compute,
                rate_hz=rate_hz,
                log_path=log,
                meta={"role": "tracking"},
                realtime=realtime,
            )
            stats = loop.run(duration_s=duration_s)
            statuses = compute.controller.status_counts
    finally:
        served = device.stop()
    s = stats.as_dict()
    s["events"] = len(stats.events)
    s.update(
        device_report=served,
        realtime=loop.realtime,
        controller=flown.to_dict(),
        allocation_status=statuses,
        load_avg_before=list(load_before),
        load_avg_after=list(os.getloadavg()),
    )
    s["meets_aims"] = stats.meets_aims(rate_hz)
    return s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", type=Path, required=True, help="trained model file")
    parser.add_argument("--rate", type=float, default=400.0, help="target sensor rate [Hz]")
    parser.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    parser.add_argument(
        "--sweep", help="comma-separated rates [Hz]: report the highest that meets the aims"
    )
    parser.add_argument(
        "--setup",
        type=Path,
        help="tracking set-up (default: alpha 4 deg, vane "
        "at 35 deg shedding, target held at trim)",
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--controller", type=Path, help="controller set-up (TOML; default the built-in one)"
    )
    parser.add_argument("--backend", help="override the set-up's allocation backend")
    parser.add_argument(
        "--realtime", action="store_true", help="SCHED_FIFO for the loop and the served tunnel"
    )
    parser.add_argument(
        "--keep-logs",
        type=Path,
        metavar="DIR",
        help="keep the loop's run logs here (default: a temporary folder)",
    )
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)

    rates = [float(r) for r in args.sweep.split(",")] if args.sweep else [args.rate]
    controller = (
        ControllerSetup.from_toml(args.controller) if args.controller else ControllerSetup()
    )
    if args.backend:
        controller = controller.replace(backend=args.backend)
    result = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "model": str(args.model),
        "duration_s": args.duration,
        "loop": [],
    }
    for rate in rates:
        r = bench_rate(
            args.model,
            rate_hz=rate,
            duration_s=args.duration,
            setup=args.setup,
            seed=args.seed,
            realtime=args.realtime,
            controller=controller,
            keep=args.keep_logs,
        )
        result["loop"].append(r)
        c = r["compute_ms"]
        print(
            f"{rate:6.0f} Hz: {r['rate_hz']:8.2f} Hz (device sent {r['device_rate_hz']:.2f}), "
            f"compute p50/p99/max {c['p50']:.3f}/{c['p99']:.3f}/{c['max']:.3f} ms, "
            f"frame->command p99 {r['latency_ms']['p99']:.3f} ms, missed "
            f"{r['missed_deadlines']} late + {r['skipped_frames']} skipped + "
            f"{r['lost_frames']} lost of {r['ticks'] + r['skipped_frames'] + r['lost_frames']}"
            f" ({100 * r['missed_fraction']:.3f} %), realtime {r['realtime']}, load "
            f"{r['load_avg_before'][0]:.2f} -> {r['load_avg_after'][0]:.2f}; meets aims: "
            f"{r['meets_aims']}\n        device: {r['device_report']}",
            flush=True,
        )
        time.sleep(1.0)
    best = max((r["target_rate_hz"] for r in result["loop"] if r["meets_aims"]), default=None)
    result["highest_rate_meeting_aims_hz"] = best
    print(f"highest rate meeting the aims: {best}")
    if args.json:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

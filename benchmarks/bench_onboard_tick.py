"""The onboard tick, stage by stage: what ``tusk onboard``'s compute costs per sensor frame.

    python benchmarks/bench_onboard_tick.py --model affine_sym.safetensors --setup SETUP.csv
    python benchmarks/bench_onboard_tick.py --model M --setup S --controller c.toml --json out.json

Builds the compute exactly as ``tusk onboard`` does (the controller set-up on the device's
limits, ``OnboardCompute`` around ``WrenchController``), feeds it sensor frames recorded from the
virtual tunnel flying the set-up in closed loop (so the allocator sees the bounds it sees over
the pty), and times, on the same frames:

- ``compute``: the whole ``OnboardCompute(frame)`` call, which is what the loop's "compute
  p50/p99" measures;
- its stages, each called alone in the same order and state: ``observation`` (the frame ->
  o: the two probe reductions of the calibration and the taps), ``reweight`` (the measured
  airspeed and the coefficients rule's W), ``target`` (y_des at the run time), ``model``
  (``affine_terms(o)``), ``allocate`` (``Allocator.step_terms``: the QP built and solved, the
  solution checked), and ``rest`` (what the compute adds around them: run bookkeeping, the log
  extras), the median of the whole minus the medians of the parts.

Wall time and thread CPU time are both reported: the machine is shared, and on a loaded machine
the wall time of a tick includes the time other processes ran. The load average is printed with
the figures. Aims (issue 12): compute p50 at most 0.12 ms, p99 at most 0.5 ms at 400 Hz.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # tiny matrices: no BLAS threads

import numpy as np  # noqa: E402

from tusk.controller import ControllerSetup  # noqa: E402
from tusk.io import protocol as P  # noqa: E402
from tusk.io.device.tunnel_plant import TunnelPlant, tunnel_from_options  # noqa: E402
from tusk.io.host.pipeline import OnboardCompute, for_device  # noqa: E402
from tusk.learning import load_model  # noqa: E402
from tusk.runs import PROBE_PORTS, TAPS, read_run  # noqa: E402
from tusk.tracking.setups import setup_speed_mps  # noqa: E402

RHO_KGM3 = 1.2041
LIMITS = ((-25.0,) * 4, (25.0,) * 4)
STAGES = ("observation", "reweight", "target", "model", "allocate")


def record_frames(model, setup_run, controller: ControllerSetup, rate_hz: float, n: int):
    """n sensor frames of the tunnel flying the set-up in closed loop (float32, as on the wire),
    with the command each tick gave, and the compute that flew them."""
    tunnel, schedule, _ = tunnel_from_options(seed=1, rate_hz=rate_hz, setup=setup_run)
    plant = TunnelPlant(tunnel, schedule)
    compute = make_compute(model, setup_run, controller, rate_hz)
    frames, u = [], np.zeros(4)
    for seq in range(1, n + 1):
        row = plant.step(u)
        frame = P.Sensor(
            seq=seq,
            t_us=int(seq * 1e6 / rate_hz),
            probe_pa=tuple(np.float32([row[c] for c in PROBE_PORTS]).tolist()),
            tap_pa=tuple(np.float32([row[c] for c in TAPS]).tolist()),
            servo_deg=tuple(u.tolist()),
            last_cmd_seq=max(seq - 1, 0),
            status=int(P.Status.ARMED),
        )
        u, _ = compute(frame)
        u = np.asarray(u, dtype=float)
        frames.append(frame)
    return frames


def make_compute(model, setup_run, controller: ControllerSetup, rate_hz: float):
    flown = for_device(controller, lower_deg=LIMITS[0], upper_deg=LIMITS[1], trim_deg=(0.0,) * 4)
    target = flown.target_for(setup_run)
    wc = flown.controller(model, target, speed_mps=setup_speed_mps(setup_run), rate_hz=rate_hz)
    return OnboardCompute(wc, rate_hz=rate_hz, rho_kgm3=RHO_KGM3)


def _clock():
    return time.perf_counter_ns(), time.thread_time_ns()


def time_ticks(compute: OnboardCompute, frames) -> dict:
    """Per-frame wall and CPU time [us] of the whole compute and of each stage."""
    ctrl = compute.controller
    model, alloc, target = ctrl.model, ctrl.allocator, ctrl.target
    wall = {k: [] for k in ("compute", *STAGES)}
    cpu = {k: [] for k in ("compute", *STAGES)}

    def mark(name, t0):
        w, c = _clock()
        wall[name].append((w - t0[0]) / 1e3)
        cpu[name].append((c - t0[1]) / 1e3)
        return w, c

    gc.disable()
    try:
        for frame in frames:
            u_prev = alloc.u_prev  # the state the compute starts this tick from
            t0 = _clock()
            compute(frame)
            mark("compute", t0)
            # the same tick again, stage by stage, from the same state
            alloc.u_prev = u_prev
            if ctrl.reweight is not None:
                ctrl.reweight.speed_mps = -1.0  # force the re-weighting the compute did
            t = _clock()
            o = model.observation_frame(frame.probe_pa, frame.tap_pa, compute.rho_kgm3)
            t = mark("observation", t)
            if ctrl.reweight is not None:
                ctrl.reweight(alloc, model.airspeed_mps(o))
            t = mark("reweight", t)
            y = target.at(compute.run_t_s(frame.seq))
            t = mark("target", t)
            A, B = model.affine_terms(o)
            t = mark("model", t)
            alloc.step_terms(A, B, y, 1.0 / compute.rate_hz)  # leaves the state compute left
            mark("allocate", t)
    finally:
        gc.enable()
    out = {}
    for kind, d in (("wall_us", wall), ("cpu_us", cpu)):
        out[kind] = {
            k: {
                "p50": float(np.median(v)),
                "p99": float(np.percentile(v, 99)),
                "mean": float(np.mean(v)),
            }
            for k, v in d.items()
        }
        parts = sum(out[kind][k]["p50"] for k in STAGES)
        out[kind]["rest"] = {"p50": out[kind]["compute"]["p50"] - parts}
    return out


def profile(compute, frames, top: int = 25) -> str:
    import cProfile
    import io
    import pstats

    pr = cProfile.Profile()
    pr.enable()
    for f in frames:
        compute(f)
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    return s.getvalue()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--setup", type=Path, required=True, help="tracking set-up (run file)")
    p.add_argument("--controller", type=Path, help="controller set-up (default the built-in)")
    p.add_argument("--rate", type=float, default=400.0, help="sensor rate [Hz]")
    p.add_argument("--frames", type=int, default=4000)
    p.add_argument("--profile", action="store_true", help="also print a cProfile of compute")
    p.add_argument("--json", type=Path)
    p.add_argument("--save-frames", type=Path, help="also save the frames (npz: probe, taps)")
    args = p.parse_args(argv)
    controller = (
        ControllerSetup.from_toml(args.controller) if args.controller else ControllerSetup()
    )
    model = load_model(args.model)
    setup_run = read_run(args.setup)
    load_before = os.getloadavg()
    frames = record_frames(model, setup_run, controller, args.rate, args.frames)
    if args.save_frames:  # for timing another checkout's compute on the same frames
        np.savez(
            args.save_frames,
            probe=np.array([f.probe_pa for f in frames]),
            taps=np.array([f.tap_pa for f in frames]),
        )
    compute = make_compute(model, setup_run, controller, args.rate)
    for f in frames[:200]:  # warm caches (the calibration's first calls), as warm_up does
        compute(f)
    compute = make_compute(model, setup_run, controller, args.rate)
    timing = time_ticks(compute, frames)
    result = {
        "model": str(args.model),
        "setup": str(args.setup),
        "controller": controller.to_dict(),
        "frames": len(frames),
        "rate_hz": args.rate,
        "allocation_status": compute.controller.status_counts,
        **timing,
        "load_average_before_after": [list(load_before), list(os.getloadavg())],
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
    }
    for kind in ("wall_us", "cpu_us"):
        t = timing[kind]
        parts = ", ".join(f"{k} {t[k]['p50']:.1f}" for k in (*STAGES, "rest"))
        print(
            f"{kind[:-3]:>4}: compute p50 {t['compute']['p50']:.1f} us, p99 "
            f"{t['compute']['p99']:.1f} us; stages p50 [us]: {parts}"
        )
    la = result["load_average_before_after"]
    print(f"load average {la[0][0]:.2f} -> {la[1][0]:.2f} on {os.cpu_count()} CPUs")
    if args.profile:
        print(profile(make_compute(model, setup_run, controller, args.rate), frames))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the virtual tunnel: block throughput, closed-loop step cost, whole campaign.

    .venv/bin/python benchmarks/bench_tunnel.py                 # all figures, printed
    .venv/bin/python benchmarks/bench_tunnel.py --json out.json --workers 2
    .venv/bin/python benchmarks/bench_tunnel.py --skip-campaign # just throughput and step cost

Figures (CPU time of this process, best of ``--repeats``, so other load on the machine
inflates them less than wall time would):

- block throughput in output samples per second at 100 Hz (4 physics steps per sample), with
  the ``paper`` effects, the vane sweeping and shedding, every surface moving;
- ``VirtualTunnel.step`` microseconds per call at 100 Hz and 400 Hz (median and p99 of one
  pass), for ``paper`` and for ``ideal`` with the vane removed;
- the whole ``paper`` campaign (and its ``quick`` version): generation wall time with
  ``--workers`` processes and the time to write it as a campaign folder.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np

from tusk.runs import write_campaign
from tusk.tunnel import TunnelConfig, VirtualTunnel, simulate_campaign
from tusk.tunnel.schedules import random_inputs


def block_throughput(config, *, seconds: float, repeats: int) -> float:
    """Output samples per CPU second for one block of ``seconds`` at 100 Hz."""
    fs = 100.0
    inputs = random_inputs(int(seconds * fs), fs)
    tunnel = VirtualTunnel(config, seed=1, sample_rate_hz=fs)
    best = np.inf
    for _ in range(repeats):
        tunnel.reset()
        start = time.process_time()
        tunnel.advance(*inputs)
        best = min(best, time.process_time() - start)
    return len(inputs[0]) / best


def step_cost(config, *, fs: float, steps: int, repeats: int) -> dict:
    """Microseconds per ``step`` call: median and p99 of the best pass."""
    u, alpha, beta, yaw, stage = random_inputs(steps, fs)
    tunnel = VirtualTunnel(config, seed=1, sample_rate_hz=fs)
    best = None
    for _ in range(repeats):
        tunnel.reset()
        times = np.empty(steps)
        for i in range(steps):
            start = time.process_time_ns()
            tunnel.step(
                u[i],
                rig_alpha_deg=alpha[i],
                rig_beta_deg=beta[i],
                gust_yaw_deg=yaw[i],
                gust_x_m=stage[i],
            )
            times[i] = time.process_time_ns() - start
        if best is None or np.median(times) < np.median(best):
            best = times
    return {
        "median_us": float(np.median(best) / 1e3),
        "p99_us": float(np.percentile(best, 99) / 1e3),
        "mean_us": float(best.mean() / 1e3),
    }


def campaign_time(*, quick: bool, workers: int) -> dict:
    start, cpu = time.perf_counter(), time.process_time()
    campaign = simulate_campaign("paper", quick=quick, quiet=True, workers=workers)
    generated, cpu = time.perf_counter() - start, time.process_time() - cpu
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        write_campaign(campaign, tmp)
        written = time.perf_counter() - start
    samples = sum(len(r) for r in campaign.runs)
    simulated = sum(len(r) for r in campaign.runs if r.role != "tracking")
    return {
        "quick": quick,
        "workers": workers,
        "runs": len(campaign.runs),
        "samples": samples,
        "simulated_samples": simulated,
        "generate_s": generated,
        "generate_cpu_s": cpu if workers == 1 else None,  # other processes are not counted
        "write_s": written,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", help="write the figures as JSON to this path")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1, help="processes for the campaign")
    parser.add_argument("--skip-campaign", action="store_true")
    args = parser.parse_args()
    paper = TunnelConfig.preset("paper")
    bare = TunnelConfig.preset("ideal").updated({"gust.enabled": False})
    out: dict = {
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load_avg": os.getloadavg(),
        }
    }
    out["block_samples_per_s"] = {
        "paper": block_throughput(paper, seconds=30.0, repeats=args.repeats),
        "ideal_no_vane": block_throughput(bare, seconds=30.0, repeats=args.repeats),
    }
    out["step"] = {
        f"{name}_{int(fs)}hz": step_cost(cfg, fs=fs, steps=1000, repeats=args.repeats)
        for name, cfg in (("paper", paper), ("ideal_no_vane", bare))
        for fs in (100.0, 400.0)
    }
    if not args.skip_campaign:
        out["campaign"] = [
            campaign_time(quick=True, workers=args.workers),
            campaign_time(quick=False, workers=args.workers),
        ]
    for name, rate in out["block_samples_per_s"].items():
        print(f"block throughput ({name}): {rate:,.0f} samples/s at 100 Hz")
    for name, s in out["step"].items():
        print(f"step ({name}): median {s['median_us']:.0f} us, p99 {s['p99_us']:.0f} us")
    for c in out.get("campaign", []):
        kind = "quick" if c["quick"] else "full"
        print(
            f"paper campaign ({kind}, {c['workers']} worker(s)): {c['runs']} runs, "
            f"{c['samples']:,} samples, generated in {c['generate_s']:.1f} s"
            + (f" ({c['generate_cpu_s']:.1f} s CPU)" if c["generate_cpu_s"] is not None else "")
            + f", written in {c['write_s']:.1f} s"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

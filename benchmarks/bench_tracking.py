"""Cost of one closed-loop tracking tick, by part: the tunnel, the controller, the whole loop.

    python benchmarks/bench_tracking.py [--model FILE] [--ticks 1000] [--json PATH]

On the paper tunnel at 10 m/s (Stage I set-up, vane shedding): the median time of
``VirtualTunnel.step``, of ``WrenchController.step`` (frame -> observation -> A, B -> allocation)
with the given model (else the oracle), and a whole ``track_run`` per tick. Figures are
process CPU time, best of 3 blocks, so other jobs on the machine inflate them less than wall
time; the load average is recorded beside them.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from tusk.controller import ControllerSetup, WrenchController, WrenchTarget
from tusk.runs import PROBE_PORTS, TAPS, write_json
from tusk.tracking import ORACLE, TunnelOracle, track_run, tunnel_setups
from tusk.tracking.setups import schedule
from tusk.tunnel import VirtualTunnel


def _cpu_per_call(fn, n: int, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for i in range(n):
            fn(i)
        best = min(best, (time.process_time() - t0) / n)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", help="model file (default: the oracle)")
    parser.add_argument("--ticks", type=int, default=1000)
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args()

    setup = tunnel_setups([10.0], stages=("I",))[0]
    slow = schedule(setup)
    n = min(args.ticks, len(slow))
    tunnel = VirtualTunnel(setup.meta["effects"], seed=1, speed_mps=10.0, sample_rate_hz=100.0)
    tunnel.reset()
    u = np.zeros(4)

    def tunnel_step(i):
        a, b, y, x = slow[i % len(slow)]
        return tunnel.step(u, rig_alpha_deg=a, rig_beta_deg=b, gust_yaw_deg=y, gust_x_m=x)

    sample = tunnel_step(0)
    if args.model:
        from tusk.learning import load_model

        model = load_model(args.model)
    else:
        model = TunnelOracle(tunnel)
    controller = ControllerSetup()  # the tracking experiment's controller
    allocator = controller.allocator(model, speed_mps=10.0)
    ctrl = WrenchController(model, allocator, WrenchTarget.from_run(setup))
    p, taps = [sample[c] for c in PROBE_PORTS], [sample[c] for c in TAPS]

    def control_step(i):
        return ctrl.step(0.01 * i, p, taps, sample["air_density_kgm3"], 0.01)

    short = setup.slice(slice(0, n + 1))
    t0 = time.process_time()
    track_run(model if args.model else ORACLE, short, seed=1, controller=controller)
    loop = (time.process_time() - t0) / n
    out = {
        "tunnel_step_us": 1e6 * _cpu_per_call(tunnel_step, n),
        "controller_step_us": 1e6 * _cpu_per_call(control_step, n),
        "track_run_per_tick_us": 1e6 * loop,
        "model": args.model or ORACLE,
        "ticks": n,
        "load_average": list(os.getloadavg()),
    }
    for k, v in out.items():
        print(f"{k:>24}: {v:.1f}" if isinstance(v, float) else f"{k:>24}: {v}")
    if args.json:
        write_json(args.json, out)


if __name__ == "__main__":
    main()

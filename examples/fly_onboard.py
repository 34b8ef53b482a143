# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch,serial,plots]"]
# ///
"""Fly the onboard loop against the device emulator: the virtual tunnel behind a pseudo-terminal,
the host loop on the other end, as on the Jetson with the Teensy (docs/onboard.md).

The emulator serves the tunnel as a serial device (the firmware's protocol, watchdog and clamps)
in a background thread; the loop reads each sensor frame, runs the probe calibration, the model
and the allocator, writes the command back and logs every tick. The controller is the one
`tusk onboard` builds: the controller set-up (`--controller FILE`, default the built-in one)
cut to the device's limits and trim, toward the set-up's target by its target rule, with the
per-solve budget. Then `tusk plot`'s figure of the log: commands against the limits the log's
controller set-up names, ticks at a bound marked, reversals per second.

python examples/fly_onboard.py [--model FILE --data DIR] [--controller FILE] [--quick]
    [--out DIR]
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from common import campaign_and_model, controller_setup, parse, parser

from tusk.allocation import Allocator
from tusk.io import DeviceEmulator, OnboardLoop, SafetyConfig, SerialLink
from tusk.io.device.tunnel_plant import TunnelPlant, tunnel_from_options
from tusk.io.host.pipeline import SOLVE_BUDGET_FRACTION, OnboardCompute, for_device
from tusk.runs import DENSITY, read_run
from tusk.tracking.setups import setup_speed_mps

RHO_KGM3 = 1.2041  # the lab air tusk onboard assumes by default (20 degC, 101325 Pa)


def main(argv=None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="folder for the log and its figure (default: temp)")
    args = parse(p, argv)
    setup_file = controller_setup(args)
    campaign, model = campaign_and_model(args)
    setup = next(r for r in campaign.by_role("tracking") if r.name == "track_v10_stage1")
    rate_hz, duration_s = (50.0, 3.0) if args.quick else (100.0, 10.0)  # slack on a busy PC
    tunnel, schedule, _ = tunnel_from_options(seed=1, rate_hz=rate_hz, setup=setup)
    limit = tunnel.config.servo.limit_deg  # the device clamps where `tusk tunnel serve` does
    safety = SafetyConfig((-limit,) * 4, (limit,) * 4, (0.0,) * 4, 200_000)  # watchdog 200 ms
    device = DeviceEmulator(
        TunnelPlant(tunnel, schedule, trim_deg=safety.trim_deg), rate_hz=rate_hz, safety=safety
    )
    out = args.out or Path(tempfile.mkdtemp(prefix="tusk-onboard-"))
    port = device.start()
    try:
        with SerialLink(port) as link:
            dev = link.device
            flown = for_device(
                setup_file, lower_deg=dev.lower_deg, upper_deg=dev.upper_deg, trim_deg=dev.trim_deg
            )
            controller = flown.controller(
                model, flown.target_for(setup), speed_mps=setup_speed_mps(setup), rate_hz=rate_hz
            )
            if isinstance(controller.allocator, Allocator):  # the MPC keeps its own timing
                controller.allocator.time_budget_s = SOLVE_BUDGET_FRACTION / rate_hz
            print(f"controller {args.controller or 'default'}: {flown.describe()}")
            compute = OnboardCompute(
                controller, rate_hz=rate_hz, rho_kgm3=RHO_KGM3, trim_deg=dev.trim_deg
            )
            compute.warm_up(link)
            loop = OnboardLoop(
                link,
                compute,
                rate_hz=rate_hz,
                log_path=out / "onboard.csv",
                meta={  # what `tusk onboard` records of the controller, so plots read it
                    "role": "tracking",
                    "sample_rate_hz": rate_hz,
                    DENSITY: RHO_KGM3,
                    "model": model.name,
                    "setup": setup.name,
                    "controller_file": str(args.controller or ""),
                    "controller": flown.to_dict(),
                },
                rearm=True,
            )
            stats = loop.run(duration_s=duration_s)
    finally:
        device.stop()
    print(stats.summary())
    print("allocation:", dict(sorted(controller.status_counts.items())))
    log = read_run(out / "onboard.csv")
    figure = {}
    try:
        from tusk.interop.plots import plot_run

        figure = plot_run(log, out / "onboard.png", channels=["commands", "timing"])
        print(f"log {out / 'onboard.csv'} ({len(log)} ticks), figure {figure['path']}")
        print(f"limits drawn: {figure['limits']['source']}")
    except ImportError:
        print(f"log {out / 'onboard.csv'} ({len(log)} ticks); install matplotlib for the figure")
    return {"stats": stats, "log": log, "figure": figure, "controller": flown}


if __name__ == "__main__":
    main()

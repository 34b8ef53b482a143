# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch,serial,plots]"]
# ///
"""Fly the onboard loop against the device emulator: the virtual tunnel behind a pseudo-terminal,
the host loop on the other end, as on the Jetson with the Teensy (docs/onboard.md).

The emulator serves the tunnel as a serial device (the firmware's protocol, watchdog and clamps)
in a background thread; the loop reads each sensor frame, runs the probe calibration, the model
and the allocator, writes the command back and logs every tick. Then `tusk plot`'s figure of the
log: commands against their limits, ticks at a bound marked, reversals per second.

python examples/fly_onboard.py [--model FILE --data DIR] [--quick] [--out DIR]
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from common import campaign_and_model, parse, parser

from tusk.controller import WrenchController, WrenchTarget
from tusk.io import DeviceEmulator, OnboardLoop, SafetyConfig, SerialLink
from tusk.io.pipeline import OnboardCompute, device_allocator
from tusk.io.tunnel_plant import TunnelPlant, tunnel_from_options
from tusk.runs import read_run


def main(argv=None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="folder for the log and its figure (default: temp)")
    args = parse(p, argv)
    campaign, model = campaign_and_model(args)
    setup = next(r for r in campaign.by_role("tracking") if r.name == "track_v10_stage1")
    rate_hz, duration_s = (50.0, 3.0) if args.quick else (100.0, 10.0)  # slack on a busy PC
    tunnel, schedule, _ = tunnel_from_options(seed=1, rate_hz=rate_hz, setup=setup)
    safety = SafetyConfig((-25.0,) * 4, (25.0,) * 4, (0.0,) * 4, 200_000)  # watchdog 200 ms
    device = DeviceEmulator(TunnelPlant(tunnel, schedule), rate_hz=rate_hz, safety=safety)
    out = args.out or Path(tempfile.mkdtemp(prefix="tusk-onboard-"))
    port = device.start()
    try:
        with SerialLink(port) as link:
            dev = link.device
            allocator = device_allocator(
                model, lower_deg=dev.lower_deg, upper_deg=dev.upper_deg, trim_deg=dev.trim_deg
            )
            controller = WrenchController(model, allocator, WrenchTarget.from_run(setup))
            compute = OnboardCompute(controller, rate_hz=rate_hz, rho_kgm3=1.2041)
            compute.warm_up(link)
            loop = OnboardLoop(
                link,
                compute,
                rate_hz=rate_hz,
                log_path=out / "onboard.csv",
                meta={"role": "tracking", "sample_rate_hz": rate_hz, "rate_limit_dps": 150.0},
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
    except ImportError:
        print(f"log {out / 'onboard.csv'} ({len(log)} ticks); install matplotlib for the figure")
    return {"stats": stats, "log": log, "figure": figure}


if __name__ == "__main__":
    main()

"""``python -m tusk.io``: the device emulator with the stand-in plant behind a pty.

For benchmarks and manual tests without hardware; prints ``PTY <path>``, serves until Ctrl-C or
SIGTERM (or ``--duration``), then prints the device counters as JSON. The virtual tunnel is
served the same way by ``tusk tunnel serve --pty``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .device import StandInPlant, serve_pty
from .device.safety import SafetyConfig
from .protocol import N_SERVO


def main(argv: list[str] | None = None) -> int:
    """``python -m tusk.io``: the device emulator with the stand-in plant behind a pty."""
    parser = argparse.ArgumentParser(prog="python -m tusk.io", description=main.__doc__)
    parser.add_argument("--rate", type=float, default=400.0, help="sensor rate [Hz]")
    parser.add_argument("--watchdog-ms", type=float, default=50.0, help="command watchdog [ms]")
    parser.add_argument("--limit", type=float, default=25.0, help="servo limit +- [deg]")
    parser.add_argument("--link", type=Path, help="also create this symlink to the pty")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument("--clock-start-us", type=int, default=0, help="initial device clock [us]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log", type=Path, help="run file of the plant's input and output")
    parser.add_argument("--realtime", action="store_true", help="try SCHED_FIFO (Linux)")
    args = parser.parse_args(argv)
    if args.realtime:
        from .host.loop import set_realtime

        set_realtime()
    safety = SafetyConfig(
        lower_deg=(-args.limit,) * N_SERVO,
        upper_deg=(args.limit,) * N_SERVO,
        watchdog_us=round(args.watchdog_ms * 1000),
    )
    stats = serve_pty(
        StandInPlant(sample_rate_hz=args.rate, seed=args.seed),
        rate_hz=args.rate,
        safety=safety,
        link_path=args.link,
        duration_s=args.duration,
        clock_start_us=args.clock_start_us,
        log_path=args.log,
    )
    print(json.dumps(stats.__dict__), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

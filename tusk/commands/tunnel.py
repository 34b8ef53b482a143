"""``tusk tunnel ...``: the virtual wind tunnel.

``tusk tunnel simulate`` generates a campaign (runs in the run format) in the virtual tunnel;
``tusk tunnel serve`` runs the tunnel behind a pseudo-terminal as the onboard loop's device.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from . import add_common, emit_json, format_table
from .executor_options import add_executor_options, executor_from_args

GROUP_HELP = (
    "the virtual wind tunnel: `simulate` generates campaigns (probe calibration, "
    "training, validation, tracking runs) with switchable physical and undeclared "
    "effects; `serve` runs the tunnel as a serial device"
)

SIMULATE_DESCRIPTION = """\
Generate a campaign in the virtual wind tunnel and write it as a campaign folder (CSV runs with
JSON sidecars and campaign.json, the run format every tusk command reads).

The tunnel: a Slow Ultra Stick on a two-axis rig (alpha, beta) with a gust vane upstream on the
right, two five-hole probes on wing-tip booms, seven wing taps on the right wing, four servos
and a six-axis balance. Every effect (servo and tubing dynamics, stall, unsteady lift, the
vane's vortices and wake, noise, and the undeclared effects `tusk diagnose` looks for) is
switched and parameterized by --config, a JSON file such as

  {"preset": "clean", "actuator_dynamics": {"enabled": true, "lag_s": 0.05}}

(presets: paper, clean, ideal, slow-servo). The effective config and the seed go into every
sidecar.

Campaign `paper`: probe calibration grids (8, 10, 12 m/s, alpha and beta in -10..10 deg, with
and without gust), force-model training at 10 m/s, validation Stage I and II at 7, 9, 10 and
14 m/s, and force-tracking set-ups. --quick writes a small version of the same design.

examples:
  tusk tunnel simulate --campaign paper --out data/paper
  tusk tunnel simulate --campaign paper --out data/quick --quick --seed 3
  tusk tunnel simulate --campaign paper --out data/lag --config lag.json --json summary.json
  tusk tunnel simulate --campaign paper --out data/lab --length-scale 30
"""


def register(commands) -> None:
    commands.group("tunnel", GROUP_HELP)
    p = commands.add(
        "simulate",
        "generate a campaign in the virtual tunnel",
        group="tunnel",
        description=SIMULATE_DESCRIPTION,
    )
    p.add_argument("--campaign", default="paper", help="campaign to generate (default: paper)")
    p.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="campaign folder to write"
    )
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default: 0)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="effect config: JSON file or preset name (paper, clean, ideal, slow-servo)",
    )
    p.add_argument("--quick", action="store_true", help="the small version of the campaign")
    p.add_argument(
        "--format",
        choices=("csv", "parquet"),
        default="csv",
        dest="run_format",
        help="run file format (parquet: much faster to write and read at lab scale; needs "
        "the parquet extra)",
    )
    p.add_argument(
        "--length-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="every run K times longer, same design (lab-scale data: 30 is about 4 million "
        "samples; default 1)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes to use; the data do not depend on it (default: up to 2)",
    )
    add_executor_options(p)
    add_common(p, json_help="also write a summary (runs, sizes, timing) as JSON")
    p.set_defaults(func=simulate)
    _register_serve(commands)


def simulate(args: argparse.Namespace) -> int:
    from ..runs import write_campaign_runs
    from ..tunnel import TunnelConfig, generate_runs

    config = TunnelConfig.coerce(args.config)
    start = time.perf_counter()
    writing = [0.0]

    def timed(each):  # the time spent writing, apart from generating
        for run in each:
            t0 = time.perf_counter()
            yield run
            writing[0] += time.perf_counter() - t0

    with executor_from_args(args, args.workers) as executor:
        meta, each = generate_runs(
            args.campaign,
            seed=args.seed,
            config=config,
            quick=args.quick,
            length_scale=args.length_scale,
            quiet=args.quiet,
            executor=executor,
        )
        written = write_campaign_runs(
            args.campaign, timed(each), args.out, meta, run_format=args.run_format
        )
    total = time.perf_counter() - start
    generated = total - writing[0]
    rows = [
        [w["name"], w.get("role"), w.get("tunnel_speed_mps"), w.get("stage", ""), w["samples"]]
        for w in written
    ]
    print(format_table(["run", "role", "V [m/s]", "stage", "samples"], rows, floatfmt=".0f"))
    samples = sum(w["samples"] for w in written)
    print(
        f"\n{len(rows)} runs, {samples} samples, config '{config.name}' "
        f"(undeclared effects on: {', '.join(config.enabled_families()) or 'none'}), "
        f"seed {args.seed}"
    )
    print(f"generated in {generated:.1f} s, written to {args.out} in {total - generated:.1f} s")
    emit_json(
        args,
        {
            "campaign": args.campaign,
            "out": str(args.out),
            "seed": args.seed,
            "quick": args.quick,
            "length_scale": args.length_scale,
            "config": config.to_dict(),
            "samples": samples,
            "generate_s": generated,
            "total_s": total,
            "runs": [
                {
                    "name": r[0],
                    "role": r[1],
                    "tunnel_speed_mps": r[2],
                    "stage": r[3] or None,
                    "samples": r[4],
                }
                for r in rows
            ],
        },
    )
    return 0


SERVE_DESCRIPTION = """\
Serve the virtual tunnel as the onboard loop's device: behind a pseudo-terminal it speaks tusk's
protocol as the Teensy does (HELLO, sensor frames at --rate on a fixed schedule, commands
clamped to the limits, the command watchdog, arming, sequence checks: the firmware's logic in
its Python twin), the tunnel's servos move the surfaces and its probes and taps fill the frames.
It prints `PTY <path>` on stdout (the rest on stderr) and serves until Ctrl-C or SIGTERM, so

  tusk onboard --port <path> --model MODEL ...

runs the whole system without hardware. A run starts when the host arms the device: the tunnel
is reset then (same seed, servos at the armed command, rig and vane at the schedule's start) and
the rig and vane follow --setup (a tracking set-up's rig_* and gust_* columns, interpolated to
--rate; its speed unless --speed) or hold --alpha/--beta/--gust/--gust-x. Before that the tunnel
idles at the start with the servos at trim; a re-arm after a watchdog failsafe continues the
run, a new session starts a new one.

The balance is not on the wire. --log DIR writes DIR/tunnel_NNN.csv: every sample with the
device's seq, status and last accepted command, the command the servos got, the balance, the
tunnel's truth and run time (run_t_s); `tusk onboard --balance-log` joins it with the onboard
log by seq to give the closed-loop tracking error.

examples:
  tusk tunnel serve --pty --setup data/paper/track_v10_stage1.csv --seed 1 --log runs/tunnel
  tusk tunnel serve --pty --speed 14 --alpha 4 --gust 20 --rate 200
"""


def _register_serve(commands) -> None:
    p = commands.add(
        "serve",
        "serve the virtual tunnel as a serial device (pty)",
        group="tunnel",
        description=SERVE_DESCRIPTION,
    )
    p.add_argument(
        "--pty",
        action="store_true",
        required=True,
        help="behind a pseudo-terminal (the only transport)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=400.0,
        metavar="HZ",
        help="sensor rate (default 400, the Teensy's)",
    )
    p.add_argument(
        "--speed",
        type=float,
        metavar="V",
        help="tunnel speed [m/s] (default: the set-up's, else 10)",
    )
    p.add_argument(
        "--setup",
        type=Path,
        metavar="RUN",
        help="tracking set-up run: rig and vane schedule (rig_*, gust_* columns)",
    )
    p.add_argument("--alpha", type=float, help="rig angle of attack [deg] (default 0)")
    p.add_argument("--beta", type=float, help="rig sideslip [deg] (default 0)")
    p.add_argument("--gust", type=float, metavar="DEG", help="gust vane yaw [deg] (default 0)")
    p.add_argument(
        "--gust-x", type=float, metavar="M", help="gust vane stage position [m] (default 0)"
    )
    p.add_argument("--seed", type=int, default=0, help="tunnel seed (default 0)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="effect config: JSON file or preset name (paper, clean, ideal, slow-servo)",
    )
    p.add_argument("--watchdog-ms", type=float, default=50.0, help="command watchdog [ms]")
    p.add_argument("--log", type=Path, metavar="DIR", help="folder for the tunnel's log")
    p.add_argument(
        "--link",
        type=Path,
        metavar="PATH",
        help="also create this symlink to the pty (a stable device name)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--realtime", action="store_true", help="try SCHED_FIFO (Linux)")
    add_common(p, json_help="also write the device counters as JSON")
    p.set_defaults(func=serve)


def serve(args: argparse.Namespace) -> int:
    import sys

    from ..errors import ConfigError
    from ..io.device import serve_pty
    from ..io.device.safety import SafetyConfig
    from ..io.device.tunnel_plant import RigSchedule, TunnelPlant, tunnel_from_options
    from ..io.host.loop import set_realtime
    from ..io.logs.join import next_log_path
    from ..runs import read_run

    constants = {
        "rig_alpha_deg": args.alpha,
        "rig_beta_deg": args.beta,
        "gust_yaw_deg": args.gust,
        "gust_x_m": args.gust_x,
    }
    given = {k: v for k, v in constants.items() if v is not None}
    if args.setup is not None and given:
        raise ConfigError(
            "--setup", "give a set-up run or --alpha/--beta/--gust/--gust-x, not both"
        )
    setup = read_run(args.setup) if args.setup is not None else None
    tunnel, schedule, speed = tunnel_from_options(
        config=args.config, seed=args.seed, speed_mps=args.speed, rate_hz=args.rate, setup=setup
    )
    schedule = schedule or RigSchedule.constant(**given)
    limit = tunnel.config.servo.limit_deg
    safety = SafetyConfig((-limit,) * 4, (limit,) * 4, (0.0,) * 4, round(args.watchdog_ms * 1e3))
    plant = TunnelPlant(tunnel, schedule, trim_deg=safety.trim_deg)
    log_path = None if args.log is None else next_log_path(args.log, "tunnel")
    realtime = set_realtime() if args.realtime else False
    what = (
        f"set-up {args.setup} ({schedule.end_s:g} s)"
        if setup is not None
        else "rig and vane held at " + ", ".join(f"{k} {v:g}" for k, v in schedule.at(0.0).items())
    )
    print(
        f"virtual tunnel '{tunnel.config.name}', {speed:g} m/s, seed {args.seed}, "
        f"{args.rate:g} Hz, servo limits +-{limit:g} deg, watchdog {args.watchdog_ms:g} ms"
        f"{', SCHED_FIFO' if realtime else ''}; {what}"
        + (f"; log {log_path}" if log_path else ""),
        file=sys.stderr,
        flush=True,
    )
    stats = serve_pty(
        plant,
        rate_hz=args.rate,
        safety=safety,
        link_path=args.link,
        duration_s=args.duration,
        firmware_id="tusk-tunnel",
        log_path=log_path,
    )
    print(
        f"served {stats.frames} frames, {plant.run_index + 1} run(s); dropped "
        f"{stats.tx_dropped}, bad packets {stats.rx_bad}, rejected commands "
        f"{stats.cmd_rejected}, schedule overruns {stats.overruns}",
        flush=True,
    )
    emit_json(
        args,
        {
            **stats.__dict__,
            "runs": plant.run_index + 1,
            "speed_mps": speed,
            "seed": args.seed,
            "rate_hz": args.rate,
            "log": None if log_path is None else str(log_path),
        },
    )
    return 0

"""``tusk onboard``: the onboard loop over serial (sensor frames in, servo commands out)."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from . import add_common, emit_json, format_table
from .controller import add_controller_options, controller_from_args

DEFAULT_AIR = (20.0, 101325.0)  # [degC], [Pa]: a lab at standard pressure (the virtual tunnel's)

DESCRIPTION = """\
Run the onboard loop: read sensor frames from the device (a Teensy on USB serial, or
`tusk tunnel serve --pty`), compute calibration -> observation -> wrench model -> allocation
for each frame (the WrenchController that in-process tracking uses, built from the same
controller set-up: --controller FILE, default the one `tusk track` flies; its weights follow the
airspeed the probes measure each tick), send one servo command back per frame, and log every
tick as a tracking run. The allocator's limits are the set-up's cut to the device's, its trim
the device's.

The loop is clocked by the device's frames. It arms the device, sends trim while the device is
not live, and starts the run (target time 0) at its first live frame; run time counts device
samples. It ends on Ctrl-C (or SIGTERM), after --duration, or at the end of the --target run,
disarms the device and prints the loop statistics.

Air density: the frame carries none. It is --rho, or the gas law at --air-temp and
--static-pa; by default 20 degC and 101325 Pa (1.204 kg/m^3). The value is printed and logged
(column air_density_kgm3).

--log DIR writes DIR/onboard_NNN.csv (+ .json sidecar with the loop statistics), flushed every
0.1 s. --balance-log FILE|DIR (the log of `tusk tunnel serve --log`) joins the balance in
afterwards by device seq: DIR/onboard_NNN_tracked.csv, listed in DIR/campaign.json, with the
tracking error printed, so `tusk evaluate MODEL DIR --role tracking` reads it.

example (two terminals):
  tusk tunnel serve --pty --setup data/paper/track_v10_stage1.csv --log runs/tunnel
  tusk onboard --port /dev/pts/7 --model affine_sym.safetensors --controller controller.toml \\
      --target data/paper/track_v10_stage1.csv --log runs/onboard --balance-log runs/tunnel
"""


def register(commands) -> None:
    p = commands.add(
        "onboard", "the onboard loop over serial: frames in, commands out", description=DESCRIPTION
    )
    p.add_argument(
        "--port",
        required=True,
        metavar="DEV",
        help="serial device (/dev/ttyACM0, /dev/serial/by-id/..., a pty)",
    )
    p.add_argument(
        "--model",
        required=True,
        type=Path,
        metavar="FILE",
        help="wrench model file (tusk train); carries its probe calibration",
    )
    p.add_argument(
        "--calibration",
        type=Path,
        metavar="FILE",
        help="probe calibration overriding the model's own",
    )
    p.add_argument(
        "--target",
        type=Path,
        metavar="FILE",
        help="the tracking set-up flown (a run with target_* columns and the rig schedule, "
        "as `tusk tunnel serve --setup` takes): its target by the controller's target rule "
        "(attitude: its program on the trim at each instant's rig attitude; setup: its "
        "own columns); default: hold the wrench the model predicts at trim on the first "
        "live frame",
    )
    p.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="sensor rate [Hz] (default: the device's, from its HELLO)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--rho", type=float, metavar="KG_M3", help="air density")
    p.add_argument("--air-temp", type=float, metavar="C", help="air temperature [degC]")
    p.add_argument("--static-pa", type=float, metavar="PA", help="absolute static pressure")
    p.add_argument("--log", type=Path, metavar="DIR", help="folder for the run log")
    p.add_argument(
        "--balance-log",
        type=Path,
        metavar="FILE",
        help="the served tunnel's log (file, or its folder: newest tunnel_*.csv), "
        "joined in after the run (needs --log)",
    )
    p.add_argument(
        "--rearm",
        action="store_true",
        help="re-arm after a failsafe (default: stay at trim and log it)",
    )
    p.add_argument("--realtime", action="store_true", help="try SCHED_FIFO (Linux)")
    p.add_argument(
        "--solve-budget",
        type=float,
        metavar="FRACTION",
        help="per-solve time budget as a fraction of the control period: a later answer gives "
        "the fallback command (default: tusk.io.host.pipeline.SOLVE_BUDGET_FRACTION, half the "
        "period; 0: no budget, e.g. to compare a run with its in-process replay bit for bit)",
    )
    add_controller_options(p)
    add_common(p, json_help="also write the loop statistics (and tracking metrics) as JSON")
    p.set_defaults(func=onboard)


def air_density(args: argparse.Namespace) -> tuple[float, str]:
    """The density [kg/m^3] from the options, and how it was obtained (printed and logged)."""
    from ..atmosphere import air_density_kgm3
    from ..errors import ConfigError

    if args.rho is not None:
        if not 0.3 <= args.rho <= 2.0:
            raise ConfigError("--rho", f"{args.rho} kg/m^3 is not an air density (0.3 .. 2.0)")
        return float(args.rho), "--rho"
    temp_c = DEFAULT_AIR[0] if args.air_temp is None else args.air_temp
    static_pa = DEFAULT_AIR[1] if args.static_pa is None else args.static_pa
    given = args.air_temp is not None or args.static_pa is not None
    how = f"gas law at {temp_c:g} degC, {static_pa:g} Pa" + (
        "" if given else " (default; set --rho or --air-temp/--static-pa)"
    )
    return float(air_density_kgm3(static_pa, temp_c)), how


def _load_model(args: argparse.Namespace):
    from ..learning import load_model
    from ..learning.model import load_calibration_file

    model = load_model(args.model)
    extra = tuple(getattr(model, "extra_inputs", ()))
    if extra:  # the device's sensor frame holds the probe ports and taps only
        from ..learning.observation import missing_frame_channel

        raise missing_frame_channel(model.name, extra[0], str(args.model))
    skipped = getattr(model, "not_in_frames", [])
    if skipped:
        print(
            f"tusk: warning: {args.model}: fixes of recorded runs, not of frames, are not "
            f"applied onboard: {', '.join(skipped)} (the servo estimate is the controller's)",
            file=sys.stderr,
        )
    if args.calibration is not None:
        model.calibration = load_calibration_file(args.calibration)
    if model.calibration is None and getattr(model, "needs_calibration", True):
        from ..errors import CalibrationError

        raise CalibrationError(
            f"{args.model}: the model carries no probe calibration; "
            "give one with --calibration FILE"
        )
    return model


def _target(args: argparse.Namespace, controller):
    """The target, what the log keeps of its set-up (name, stage) and the set-up's speed."""
    from ..controller import WrenchTarget
    from ..runs import read_run

    if controller.target_rule == "file":
        run = read_run(controller.target_path())
        return WrenchTarget.from_run(run), {"target_file": str(controller.target_path())}, None
    if args.target is None:
        return None, {}, None
    from ..tracking.setups import setup_speed_mps

    run = read_run(args.target)
    keep = {"setup": run.name, **({"stage": run.meta["stage"]} if "stage" in run.meta else {})}
    return controller.target_for(run), keep, setup_speed_mps(run)


def onboard(args: argparse.Namespace) -> int:
    from ..allocation import Allocator
    from ..errors import ConfigError
    from ..io import OnboardLoop, SerialLink
    from ..io.host.pipeline import SOLVE_BUDGET_FRACTION, OnboardCompute, for_device
    from ..io.logs.join import next_log_path

    if args.balance_log is not None and args.log is None:
        raise ConfigError("--balance-log", "needs --log DIR (the joined run is written there)")
    rho, how = air_density(args)
    model = _load_model(args)
    setup = controller_from_args(args)
    target, target_meta, speed = _target(args, setup)
    print(f"air density {rho:.4f} kg/m^3 ({how})")
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with SerialLink(args.port) as link:
            dev = link.device
            rate = args.rate or 1e6 / dev.sensor_period_us
            flown = for_device(
                setup, lower_deg=dev.lower_deg, upper_deg=dev.upper_deg, trim_deg=dev.trim_deg
            )
            controller = flown.controller(model, target, speed_mps=speed, rate_hz=rate)
            budget = SOLVE_BUDGET_FRACTION if args.solve_budget is None else args.solve_budget
            if budget > 0 and isinstance(controller.allocator, Allocator):  # MPC: its own timing
                controller.allocator.time_budget_s = budget / rate
            compute = OnboardCompute(controller, rate_hz=rate, rho_kgm3=rho, trim_deg=dev.trim_deg)
            log_path = None if args.log is None else next_log_path(args.log, "onboard")
            meta = {**_meta(args, model, flown, dev, rate, rho, how), **target_meta}
            print(
                f"device '{dev.firmware_id}' on {args.port}: {rate:g} Hz, limits "
                f"{list(dev.lower_deg)}..{list(dev.upper_deg)} deg, trim {list(dev.trim_deg)}, "
                f"watchdog {dev.watchdog_ms} ms"
            )
            print(
                f"model '{model.name}' ({args.model}); controller {args.controller or 'default'}:"
                f" {flown.describe()}; target "
                + (f"{args.target} ({flown.target_rule})" if target is not None else "hold trim")
                + (f"; log {log_path}" if log_path else ""),
                flush=True,
            )
            compute.warm_up(link)
            loop = OnboardLoop(
                link,
                compute,
                rate_hz=rate,
                log_path=log_path,
                meta=meta,
                rearm=args.rearm,
                realtime=args.realtime,
            )
            stats = loop.run(duration_s=args.duration, should_stop=_target_done(compute, target))
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(stats.summary())
    if compute.nonfinite_ticks:
        print(f"non-finite model output on {compute.nonfinite_ticks} tick(s): held the command")
    counts = controller.status_counts
    print("allocation: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    payload = {
        "loop_stats": stats.as_dict(),
        "allocation_status": counts,
        "nonfinite_model_ticks": compute.nonfinite_ticks,
        "air_density_kgm3": rho,
        "log": None if log_path is None else str(log_path),
    }
    if args.balance_log is not None:
        payload["tracking"] = _join(log_path, args.balance_log)
    emit_json(args, payload)
    return 0


def _target_done(compute, target):
    """``should_stop`` for the loop: the run is past the target's last row (None: no end)."""
    if target is None:
        return None
    end_s = float(target.t_s[-1])
    return lambda: compute.last_seq is not None and compute.run_t_s(compute.last_seq) >= end_s


def _interrupt(signum, frame):  # SIGTERM ends the run like Ctrl-C
    raise KeyboardInterrupt


def _meta(args, model, flown, dev, rate, rho, how) -> dict:
    from ..runs import DENSITY

    return {
        "role": "tracking",
        "description": "tusk onboard loop log",
        "sample_rate_hz": rate,
        DENSITY: rho,
        "air_density_source": how,
        "model": model.name,
        "model_file": str(args.model),
        "calibration_file": str(args.calibration or ""),
        "target_file": str(args.target or ""),
        "controller_file": str(args.controller or ""),
        "controller": flown.to_dict(),
        "port": str(args.port),
        "firmware_id": dev.firmware_id,
    }


def _join(log_path: Path, balance_log: Path) -> dict:
    """Join the run with the tunnel's balance; write it and list it in campaign.json."""
    from ..io.logs.join import join_balance, newest_log, tracking_metrics, write_tracked
    from ..runs import WRENCH, read_run

    tunnel_log = newest_log(balance_log)
    time.sleep(0.25)  # the tunnel flushes its log every 0.1 s of samples
    joined = join_balance(read_run(log_path), read_run(tunnel_log))
    out = write_tracked(joined, log_path)
    metrics = tracking_metrics(joined)
    info = joined.meta["join"]
    print(
        f"joined with {tunnel_log}: {info['rows']} samples ({info['unmatched']} unmatched) "
        f"-> {out}"
    )
    print(
        format_table(
            ["", "6-D", *WRENCH],
            [["tracking RMSE", metrics["rmse"], *metrics["rmse_per_channel"]]],
        )
    )
    print(
        f"command RMSSD {metrics['rmssd']:.4g} deg (per input "
        + ", ".join(f"{v:.3g}" for v in metrics["rmssd_per_input"])
        + ")"
    )
    return {**metrics, "joined": str(out), "tunnel_log": str(tunnel_log), **info}

"""One controller file, two paths: `tusk onboard` over the pty against `tusk track` in process.

    python benchmarks/onboard_vs_track.py --model affine_sym.safetensors \
        --campaign demo/campaign --controller demo/controller.toml --speeds 10 14 --json out.json

For each speed, the campaign's Stage I set-up is resampled to the onboard rate (400 Hz: rig and
vane schedule interpolated linearly, the target held), so that both paths fly the same set-up
at the same rate with the same controller file and the same tunnel seed and effects:

1. ``tusk tunnel serve --pty --setup S --seed SEED --config EFFECTS --log DIR`` (its own
   process) and ``tusk onboard --controller FILE --target S --duration D --log ...
   --balance-log ...`` (another), as a user runs them;
2. ``tusk track MODEL --campaign C --controller FILE --seeds 1 --duration D --record ...``,
   whose round 0 uses the tunnel seed SEED.

Side by side: the bound-active share (ticks with a position or rate bound active), direction
flips per actuator per second, Fz and 6-D tracking RMSE; for the serial run also the loop rate,
compute p50/p99 and missed frames. The load average is recorded with each run (the machine is
shared).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tusk.controller import ControllerSetup
from tusk.io.device import PtyProcess
from tusk.runs import (
    CONTROLS,
    GUST,
    RIG_ATTITUDE,
    TARGETS,
    TIME,
    WRENCH,
    Campaign,
    Run,
    read_campaign,
    read_run,
    write_campaign,
)
from tusk.tracking import round_seed
from tusk.tracking.metrics import direction_flips_per_s
from tusk.tracking.setups import setup_speed_mps

FZ = WRENCH.index("Fz_n")
TUSK = [sys.executable, "-m", "tusk.cli"]


def resampled(setup: Run, rate_hz: float) -> Run:
    """The set-up at ``rate_hz``: schedule linear, target held (it steps), same metadata."""
    t = setup[TIME]
    t_new = np.arange(int(round(t[-1] * rate_hz))) / rate_hz + 1.0 / rate_hz
    t_new = t_new[t_new <= t[-1] + 1e-9]
    data = {TIME: t_new}
    for c in (*RIG_ATTITUDE, *GUST):
        if c in setup:
            data[c] = np.interp(t_new, t, setup[c])
    idx = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, len(t) - 1)
    for c in TARGETS:
        data[c] = setup[c][idx]
    meta = {**setup.meta, "sample_rate_hz": rate_hz}
    return Run(data, meta, path=setup.path)


def flips_and_bounds(run: Run, rate_hz: float, u_cols, saturated_col: str) -> dict:
    u = run.matrix(list(u_cols))
    return {
        "bound_active_share": float(np.mean(run[saturated_col] > 0.5)),
        "direction_flips_per_s": direction_flips_per_s(u, rate_hz),
    }


def errors(run: Run) -> dict:
    e = run.matrix(list(WRENCH)) - run.matrix(list(TARGETS))
    return {
        "rmse_6d": float(np.sqrt(np.mean(e**2))),
        "rmse_fz_n": float(np.sqrt(np.mean(e[:, FZ] ** 2))),
        "rmse_per_channel": np.sqrt(np.mean(e**2, axis=0)).tolist(),
    }


def serve(setup_file: Path, seed: int, config: Path, log: Path, rate: float, realtime: bool):
    """The tunnel on a pty, started; ``.path`` is the port."""
    server = PtyProcess.tunnel(
        *("--rate", f"{rate:g}", "--setup", str(setup_file), "--seed", str(seed)),
        *("--config", str(config), "--log", str(log)),
        *(["--realtime"] if realtime else []),
    )
    server.start()
    return server


def one_speed(args, campaign: Campaign, speed: float, work: Path) -> dict:
    setup = next(
        r
        for r in campaign.runs
        if r.role == "tracking" and str(r.meta.get("stage")) == "I" and setup_speed_mps(r) == speed
    )
    s400 = resampled(setup, args.rate)
    sub = work / f"v{speed:g}"
    write_campaign(Campaign(f"stage1-v{speed:g}", [s400]), sub / "campaign")
    setup_file = sub / "campaign" / f"{s400.name}.csv"
    seed = round_seed(s400, 0)  # what `tusk track --seeds 1` flies round 0 with
    effects = sub / "effects.json"
    effects.write_text(json.dumps(s400.meta["effects"]))
    out: dict = {"speed_mps": speed, "setup": s400.name, "seed": seed, "rate_hz": args.rate}

    # 1. the serial path
    load0 = os.getloadavg()
    server = serve(setup_file, seed, effects, sub / "tunnel", args.rate, args.realtime)
    port = server.path
    try:
        onboard = subprocess.run(
            [
                *TUSK,
                "onboard",
                "--port",
                port,
                "--model",
                str(args.model),
                "--controller",
                str(args.controller),
                "--target",
                str(setup_file),
                "--duration",
                f"{args.duration:g}",
                "--log",
                str(sub / "onboard"),
                "--balance-log",
                str(sub / "tunnel"),
                "--json",
                str(sub / "onboard.json"),
            ]
            + (["--realtime"] if args.realtime else []),
            capture_output=True,
            text=True,
            timeout=args.duration + 120,
        )
    finally:
        server.stop()
    if onboard.returncode != 0:
        raise RuntimeError(f"tusk onboard failed: {onboard.stderr}")
    load1 = os.getloadavg()
    info = json.loads((sub / "onboard.json").read_text())
    joined = read_run(Path(info["tracking"]["joined"]))
    stats = info["loop_stats"]
    missed = stats["missed_deadlines"] + stats["skipped_frames"] + stats["lost_frames"]
    out["onboard"] = {
        **errors(joined),
        **flips_and_bounds(joined, args.rate, [f"host_{c}" for c in CONTROLS], "alloc_saturated"),
        "allocation_status": info["allocation_status"],
        "rate_hz": stats["rate_hz"],
        "compute_ms": stats["compute_ms"],
        "missed_frames": missed,
        "missed_fraction": stats["missed_fraction"],
        "ticks": stats["ticks"],
        "n_samples": len(joined),
        "load_average_before_after": [list(load0), list(load1)],
        "stdout": onboard.stdout[-2000:],
    }

    # 2. tusk track, the same file, set-up and seed
    load0 = os.getloadavg()
    subprocess.run(
        [
            *TUSK,
            "track",
            str(args.model),
            "--campaign",
            str(sub / "campaign"),
            "--controller",
            str(args.controller),
            "--seeds",
            "1",
            "--workers",
            "1",
            "--duration",
            f"{args.duration:g}",
            "--record",
            str(sub / "track"),
            "--json",
            str(sub / "track.json"),
            "--quiet",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    tracked = read_campaign(sub / "track").runs[0]
    out["track"] = {
        **errors(tracked),
        **flips_and_bounds(tracked, args.rate, CONTROLS, "alloc_saturated"),
        "allocation_status": tracked.meta["tracking"]["status_counts"],
        "n_samples": len(tracked),
        "load_average_before_after": [list(load0), list(os.getloadavg())],
    }
    o, t = out["onboard"], out["track"]
    out["comparison"] = {
        "bound_active_points_above_track": 100
        * (o["bound_active_share"] - t["bound_active_share"]),
        "rmse_fz_rel_diff": o["rmse_fz_n"] / t["rmse_fz_n"] - 1.0,
        "rmse_6d_rel_diff": o["rmse_6d"] / t["rmse_6d"] - 1.0,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--campaign", type=Path, required=True, help="campaign with Stage I set-ups")
    p.add_argument("--controller", type=Path, required=True, help="the controller file")
    p.add_argument("--speeds", type=float, nargs="+", default=[10.0, 14.0])
    p.add_argument("--rate", type=float, default=400.0)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument(
        "--realtime", action="store_true", help="SCHED_FIFO for the served tunnel and the loop"
    )
    p.add_argument("--keep", type=Path, help="keep the logs here (default: a temporary folder)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    ControllerSetup.from_toml(args.controller)  # a bad file stops here, with its message
    campaign = read_campaign(args.campaign)
    results = {"controller": str(args.controller), "model": str(args.model), "speeds": []}
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        for v in args.speeds:
            t0 = time.perf_counter()
            r = one_speed(args, campaign, v, work)
            r["wall_s"] = time.perf_counter() - t0
            results["speeds"].append(r)
            o, t, c = r["onboard"], r["track"], r["comparison"]
            flips = lambda x: ", ".join(f"{f:.1f}" for f in x["direction_flips_per_s"])  # noqa: E731
            print(
                f"{v:g} m/s Stage I, {args.duration:g} s, seed {r['seed']}:\n"
                f"  onboard (pty): Fz RMSE {o['rmse_fz_n']:.3f} N, 6-D {o['rmse_6d']:.3f}, "
                f"bound active {100 * o['bound_active_share']:.1f} %, flips/s [{flips(o)}], "
                f"rate {o['rate_hz']:.1f} Hz, compute p50/p99 {o['compute_ms']['p50']:.3f}/"
                f"{o['compute_ms']['p99']:.3f} ms, missed {o['missed_frames']} "
                f"({100 * o['missed_fraction']:.3f} %), load "
                f"{o['load_average_before_after'][0][0]:.1f}->"
                f"{o['load_average_before_after'][1][0]:.1f}\n"
                f"  tusk track   : Fz RMSE {t['rmse_fz_n']:.3f} N, 6-D {t['rmse_6d']:.3f}, "
                f"bound active {100 * t['bound_active_share']:.1f} %, flips/s [{flips(t)}]\n"
                f"  onboard - track: bound active {c['bound_active_points_above_track']:+.1f} "
                f"points, Fz RMSE {100 * c['rmse_fz_rel_diff']:+.1f} %, 6-D "
                f"{100 * c['rmse_6d_rel_diff']:+.1f} %",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

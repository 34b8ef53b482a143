"""``tusk track``: closed-loop force tracking in the virtual tunnel."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..errors import ConfigError
from . import add_common, emit_json, format_table
from .controller import add_controller_options, controller_from_args
from .executor_options import add_executor_options, executor_from_args

EPILOG = """\
Every tick the tunnel's probes and taps go through the model's calibration to the observation,
the model gives A(o), B(o), the allocator the command for the target wrench, the tunnel's servos
apply it and the balance measures the result. Every model flies the same controller set-up
(--controller FILE, `tusk controller init`; the options below override its entries): by default
W, l0, l1 by the coefficients rule at the airspeed measured each tick (W: Fz, Tx, Ty, Tz as
coefficients, Fx and Fy unweighted; l1 = kappa x the surfaces' mean control power: half-way each
tick at kappa 1; docs/tracking.md); --weights fixed gives the allocation defaults W = I, l0
1e-4, l1 1e-3 (or --l0/--l1). Stage I
sweeps alpha, beta and the gust vane while the target is tracked; Stage II holds the rig at
set-points with the vane active. Targets: attitude (default: the set-up's Fz steps of 6 % of
q S and 0.1 Hz sinusoid on the trim at each instant's rig attitude, reachable by design),
setup (the set-ups' own target_* columns: the trim at the run's mean attitude), or a run file
with target_Fx_n .. target_Tz_nm. Saturation (a bound active) is reported as saturation, never
as failure.

examples:
  tusk track affine_sym.safetensors --campaign paper-campaign --seeds 3 --json track.json
  tusk track a.safetensors b.safetensors --speed 10 14 --stage II --oracle --record runs/
  tusk track affine_sym.safetensors --speed 10 --controller controller.toml --rate-limit 100
  tusk track affine_sym.safetensors --speed 10 --stage II --program steps --config slow-servo \
      --controller mpc.toml --duration 10 --oracle
"""


def register(commands) -> None:
    p = commands.add(
        "track", "force tracking in the virtual tunnel (closed loop)", description=EPILOG
    )
    p.add_argument(
        "models",
        nargs="+",
        metavar="MODEL",
        help="model file(s) written by `tusk train` (or `oracle`)",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--campaign", type=Path, help="campaign folder with tracking set-ups")
    where.add_argument(
        "--speed",
        type=float,
        nargs="+",
        metavar="V",
        help="generate the paper's set-ups at these speeds [m/s] (7 9 10 14)",
    )
    p.add_argument(
        "--stage",
        choices=("I", "II"),
        action="append",
        help="only this stage (repeat for both; default both)",
    )
    p.add_argument(
        "--seeds", type=int, default=3, help="rounds with different tunnel seeds (default 3)"
    )
    p.add_argument(
        "--target",
        metavar="attitude|setup|FILE",
        help="the target (default the controller's target rule, attitude): attitude (trim "
        "at each instant's rig attitude plus the set-up's program), setup (the set-ups' own "
        "target_* columns), or a run file whose target_* columns replace them",
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="also track with the tunnel's own quasi-steady A, B (the reference)",
    )
    p.add_argument(
        "--config",
        help="tunnel config: a JSON file or a preset name (paper, clean, ideal, slow-servo; "
        "default: the set-ups' own, else paper)",
    )
    p.add_argument("--quick", action="store_true", help="with --speed: the short set-ups")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="track only the first S seconds of each set-up (default all of it)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes (default up to 2)",
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="write every closed-loop run there as a campaign (role tracking)",
    )
    add_executor_options(p)
    p.add_argument(
        "--program",
        choices=("steps", "sines"),
        action="append",
        help="replace the set-ups' Fz program: steps every 0.5 s or 0.5-2 Hz sinusoids of 6 %% "
        "of q S (tusk.tracking.programs; repeat for both); with --config slow-servo, where "
        "the servos matter (docs/mpc.md)",
    )
    add_controller_options(p)
    add_common(p)
    p.set_defaults(func=_track)


def _setups(args, controller):
    from ..runs import read_campaign
    from ..tracking import campaign_setups, truncated, tunnel_setups, with_target

    stages = tuple(args.stage) if args.stage else None
    if args.campaign is not None:
        setups = campaign_setups(read_campaign(args.campaign), stages=stages)
    else:
        setups = tunnel_setups(
            args.speed, stages=stages or ("I", "II"), quick=args.quick, config=args.config
        )
    if args.program:
        from ..tracking.programs import with_program

        setups = [with_program(s, prog) for s in setups for prog in args.program]
    if controller.target_rule != "file":  # before truncating: the program is relative to the mean
        setups = with_target(setups, controller.target_rule)
    return [truncated(s, args.duration) for s in setups]


def _track(args: argparse.Namespace) -> int:
    from ..controller import WrenchTarget
    from ..runs import read_run
    from ..tracking import ORACLE, tracking_experiment, write_tracking_runs

    if args.seeds < 1:
        raise ConfigError("--seeds", f"must be at least 1, got {args.seeds}")
    for m in args.models:
        if m != ORACLE and not Path(m).is_file():
            raise ConfigError("MODEL", f"{m}: no such model file")
    sources = {(ORACLE if m == ORACLE else Path(m).stem): m for m in args.models}
    if args.oracle:
        sources[ORACLE] = ORACLE
    controller = controller_from_args(args, target=args.target)
    target = None
    if controller.target_rule == "file":
        target = WrenchTarget.from_run(read_run(controller.target_path()))
    setups = _setups(args, controller)
    with executor_from_args(args, args.workers) as executor:
        result = tracking_experiment(
            sources,
            setups,
            rounds=args.seeds,
            controller=controller,
            config=args.config,
            target=target,
            executor=executor,
            keep_runs=args.record is not None,
            quiet=args.quiet,
        )
    if args.record is not None:
        write_tracking_runs(result.pop("runs"), args.record)
        print(f"wrote {args.record}")
    print(_summary(result))
    emit_json(args, result)
    return 0


def _ms(stat: dict, i: int | None = None, scale: float = 1.0) -> str:
    m, s = (stat["mean"], stat["std"]) if i is None else (stat["mean"][i], stat["std"][i])
    return f"{scale * m:.3g} ± {scale * s:.2g}"


def _summary(result: dict) -> str:
    from ..controller.setup import weight_text

    rows = []
    for label, m in result["models"].items():
        for v, g in m["summary"]["per_speed"].items():
            for stage, gs in [("all", g), *g["per_stage"].items()]:
                rows.append(
                    [
                        label,
                        v,
                        stage,
                        _ms(gs["rmse"]),
                        _ms(gs["rmse_per_channel"], 2),
                        _ms(gs["rmssd_mean_deg"]),
                        _ms(gs["saturated_share"], scale=100),
                        _ms(gs["failed_share"], scale=100),
                    ]
                )
    header = [
        "model",
        "V [m/s]",
        "stage",
        "RMSE 6-D",
        "Fz RMSE [N]",
        "RMSSD [deg]",
        "saturated [%]",
        "failed [%]",
    ]
    s = result["controller"]
    rate = s["limits"].get("rate_dps")
    rate = "none" if rate is None else rate
    w = s["weights"]
    if w["rule"] == "coefficients":
        weights = f"weights by the coefficients rule (kappa {w['kappa']:g})"
    else:
        weights = f"W {w.get('W') or 'I'}, l0 {weight_text(w['l0'])}, l1 {w['l1']:g}"
    return (
        f"force tracking, {result['rounds']} round(s), backend {s['allocation']['backend']}, "
        f"{weights}, "
        f"rate {rate} deg/s (mean ± std over rounds)\n" + format_table(header, rows)
    )

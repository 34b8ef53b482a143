"""``tusk train`` and ``tusk evaluate``: learned wrench models."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import ConfigError
from . import add_common, emit_json, format_table

TRAIN_EPILOG = """\
models: affine-sym (the paper's, with the symmetry prior), affine, affine-nows (no wing taps),
unstructured, unstructured-nows. Without --calibration the probes are calibrated from the
campaign's calibration runs; the model file carries its calibration.

scaling: dynamic-pressure (default) learns y / V_r^2 from speed-free observations
(V/V_r, alpha, beta, taps / V_r^2; V_r = max(V0, V1)), so the model carries the V^2 growth
of the loads to speeds it was not trained at; none is the paper's dimensional y = A(o) + B(o) u.

--inputs +COLUMN adds a logged column (a motor rpm `tusk diagnose` found unused) to the
observation after the taps; the model file records it, and every run and frame the model is used
on must carry it.

examples:
  tusk train paper-campaign --model affine-sym --out affine_sym.safetensors --seed 0
  tusk train my-runs --model affine-sym --inputs +motor_rpm --out with_rpm.safetensors
"""

EVALUATE_EPILOG = """\
Prints, per validation speed and stage, the RMSE over the 6-D wrench (the paper's aggregate,
mixing N and N m), per channel, and normalized by each channel's spread; then the change of the
RMSE from 10 to 14 m/s. The JSON holds all of it under "per_speed".

example:
  tusk evaluate affine_sym.safetensors paper-campaign --json eval.json
"""


def register(commands) -> None:
    from ..learning.specs import MODEL_NAMES, SCALINGS

    p = commands.add(
        "train", "train a wrench model on a campaign's training runs", description=TRAIN_EPILOG
    )
    p.add_argument("campaign", type=Path, help="campaign folder (with campaign.json)")
    p.add_argument(
        "--model", default="affine-sym", choices=MODEL_NAMES, help="model (default affine-sym)"
    )
    p.add_argument("--out", type=Path, required=True, help="model file to write (.safetensors)")
    p.add_argument(
        "--seed", type=int, default=0, help="seed (initialization, batches, held-out runs)"
    )
    p.add_argument(
        "--calibration",
        type=Path,
        help="probe calibration file (default: calibrate from the campaign's calibration runs)",
    )
    p.add_argument(
        "--config",
        type=Path,
        help="JSON file of training options (TrainConfig fields, "
        'e.g. {"max_epochs": 100, "sym_lambda": 0.5})',
    )
    p.add_argument("--max-epochs", type=int, help="override the maximum number of epochs")
    p.add_argument(
        "--scaling",
        choices=SCALINGS,
        help="parameterization (default dynamic-pressure; none: the paper's dimensional one)",
    )
    p.add_argument(
        "--inputs",
        metavar="+COLUMN[,+COLUMN]",
        help="extra run columns the model reads after the taps, e.g. +motor_rpm (a channel "
        "`tusk diagnose` found unused); every run must have them",
    )
    p.add_argument("--device", choices=("cpu", "cuda"), help="default: cuda when available")
    add_common(p)
    p.set_defaults(func=_train)

    p = commands.add(
        "evaluate",
        "evaluate a wrench model on a campaign's validation runs",
        description=EVALUATE_EPILOG,
    )
    p.add_argument("model", type=Path, help="model file written by `tusk train`")
    p.add_argument("campaign", type=Path, help="campaign folder (with campaign.json)")
    p.add_argument("--calibration", type=Path, help="probe calibration (default: the model's own)")
    p.add_argument("--role", default="validation", help="runs to evaluate on (default validation)")
    add_common(p)
    p.set_defaults(func=_evaluate)


def _config(args: argparse.Namespace):
    from ..learning.specs import TrainConfig
    from ..textio import read_json

    values = {}
    if args.config is not None:
        if not args.config.is_file():
            raise ConfigError(str(args.config), "training options file not found")
        values = read_json(
            args.config,
            lambda path, problem, fix=None: ConfigError(str(path), problem),
        )
        if not isinstance(values, dict):
            raise ConfigError(str(args.config), "must hold a JSON object of TrainConfig fields")
    if args.max_epochs is not None:
        values["max_epochs"] = args.max_epochs
    if args.scaling is not None:
        values["scaling"] = args.scaling
    if args.inputs:
        values["extra_inputs"] = extra_inputs(args.inputs)
    return TrainConfig.from_dict(values)


def extra_inputs(text: str) -> tuple[str, ...]:
    """``+a,+b`` -> ("a", "b"): columns added to the default inputs (the + says so)."""
    out = []
    for item in (s.strip() for s in text.split(",")):
        if not item.startswith("+") or len(item) < 2:
            raise ConfigError(
                "--inputs",
                f"{item!r}: name each added column with a leading +, e.g. --inputs +motor_rpm",
            )
        out.append(item[1:])
    return tuple(out)


def _train(args: argparse.Namespace) -> int:
    from ..learning import fit
    from ..learning.model import load_calibration_file
    from ..runs import read_campaign

    campaign = read_campaign(args.campaign)
    calibration = load_calibration_file(args.calibration) if args.calibration else None
    model = fit(
        campaign,
        args.model,
        calibration=calibration,
        seed=args.seed,
        config=_config(args),
        device=args.device,
        quiet=args.quiet,
    )
    model.save(args.out)
    t = model.info["training"]
    print(
        f"trained {model.name} on {len(t['runs_train'])} runs ({t['rows_train']} rows, "
        f"held out {len(t['runs_holdout'])}): {t['epochs']} epochs in {t['time_s']:.1f} s on "
        f"{t['device']}, best held-out MSE {t['holdout_mse_normalized']:.4g} (normalized), "
        f"scaling {model.scaling}"
    )
    print(f"wrote {args.out}")
    emit_json(
        args,
        {"model": model.name, "file": str(args.out), "scaling": model.scaling, **model.info},
    )
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from ..learning import evaluate, load_model
    from ..learning.model import load_calibration_file
    from ..runs import WRENCH, read_campaign

    model = load_model(args.model)
    calibration = load_calibration_file(args.calibration) if args.calibration else None
    result = evaluate(model, read_campaign(args.campaign), calibration=calibration, role=args.role)
    result["model_file"] = str(args.model)
    rows = []
    for speed, group in result["per_speed"].items():
        for stage, g in [("all", group), *group["per_stage"].items()]:
            rows.append(
                [
                    speed,
                    stage,
                    g["n_samples"],
                    g["rmse"],
                    *g["rmse_per_channel"],
                    sum(g["nrmse_per_channel"]) / len(WRENCH),
                ]
            )
    header = ["V [m/s]", "stage", "samples", "RMSE", *[f"{c}" for c in WRENCH], "mean NRMSE"]
    print(f"{model.name} on {result['campaign']} ({args.role} runs); RMSE in N and N m")
    print(format_table(header, rows))
    d = result["degradation_pct"]
    if d is not None:
        print(f"RMSE change {d['from_mps']:g} -> {d['to_mps']:g} m/s: {d['rmse']:+.1f} %")
    emit_json(args, result)
    return 0

"""``tusk diagnose``: find the residual of a model in recorded runs, trace it to a missing effect,
add it, report the error before and after."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import RunFormatError
from . import add_common, emit_json

EPILOG = """\
MODEL is a model file written by `tusk train` (it carries its probe calibration), a file written
by tusk.residuals.LinearAffineModel.save, or the word `linear`: a least-squares control-affine
model on the raw pressures fitted here on DATA's training runs. DATA is a campaign folder or run
files. The diagnosis uses the runs the model was not trained on: by default the validation and
tracking runs that hold a wrench (--roles to choose), minus any run the model file names as
its training data.

Families: actuator-dynamics, sensor-dynamics, measurement-delay, control-nonlinearity,
unused-channel, periodic, drift. An effect is reported when its held-out share of the residual
variance is at least --min-share and its p-value (a null with the grid search or the peak
picking repeated on shifted features) is at most --alpha over the number of families tested.
The verdict is the effect that explains most, or `none`. See docs/diagnosis.md.

examples:
  tusk diagnose affine_sym.safetensors paper-campaign --json diag.json --report diag/
  tusk diagnose linear my-runs/ --augment augmented.safetensors
"""


def register(commands) -> None:
    p = commands.add(
        "diagnose",
        "find the effect a model lacks in recorded runs, add it, report errors before and after",
        description=EPILOG,
    )
    p.add_argument("model", help="model file, or `linear`")
    p.add_argument("data", nargs="+", type=Path, help="campaign folder or run files")
    p.add_argument(
        "--report",
        type=Path,
        metavar="DIR",
        help="write report.md and figures (residuals, spectra, correlations, before/after) to DIR",
    )
    p.add_argument(
        "--augment",
        type=Path,
        metavar="OUT",
        help="write the augmented model (base + effect terms) to OUT",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and null draws")
    p.add_argument(
        "--roles",
        default="validation,tracking",
        help="run roles to diagnose (default validation,tracking)",
    )
    p.add_argument(
        "--null", type=int, default=300, dest="n_null", help="null draws per family (default 300)"
    )
    p.add_argument("--alpha", type=float, default=0.05, help="family-wise level (default 0.05)")
    p.add_argument(
        "--min-share",
        type=float,
        default=0.10,
        help="smallest held-out share of residual variance reported (default 0.10)",
    )
    p.add_argument("--max-effects", type=int, default=3, help="effects to select at most")
    p.add_argument(
        "--exclude-columns",
        default="",
        help="comma list of logged columns the unused-channel family must skip",
    )
    p.add_argument(
        "--include-columns",
        default="",
        help="comma list of reference columns (rig_alpha_deg, rig_beta_deg, "
        "tunnel_speed_mps) to test as unused channels too",
    )
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="memory the diagnosis may use (e.g. 8G): a campaign that needs more is refused "
        "with what to do, before and while it runs, never an out-of-memory kill",
    )
    add_common(p)
    p.set_defaults(func=_diagnose)


def _select(campaign, roles: list[str], trained_on: tuple[str, ...]):
    from ..runs import WRENCH

    have = [r for r in campaign.runs if all(c in r for c in WRENCH) and r.name not in trained_on]
    chosen = [r for r in have if r.role in roles]
    if not chosen:
        chosen = [r for r in have if r.role not in ("calibration", "training")]
    if not chosen:
        raise RunFormatError(
            campaign.root,
            f"no run with a measured wrench outside the model's "
            f"training data and of role {', '.join(roles)}",
            fix="pass runs the model was not trained on (or --roles)",
        )
    return chosen


def _model(args, campaign):
    from ..residuals import LinearAffineModel, load_base_model

    if args.model == "linear":
        train = campaign.by_role("training")
        if not train:
            raise RunFormatError(
                campaign.root,
                "`linear` needs training runs to fit on",
                fix="give a campaign with runs of role 'training'",
            )
        return LinearAffineModel().fit(train), tuple(r.name for r in train), "linear"
    model = load_base_model(args.model)
    return model, tuple(getattr(model, "trained_on", ())), str(args.model)


def _diagnose(args: argparse.Namespace) -> int:
    """The diagnosis within ``--max-memory``: checked from the files' size before reading,
    and a hard cap while it runs (tusk.memory)."""
    from .. import memory

    limit = memory.parse_size(args.max_memory) if args.max_memory else None
    files = memory.campaign_files(args.data[0] if len(args.data) == 1 else args.data)
    memory.check_reading(files, limit)
    with memory.MemoryCap(limit, "tusk diagnose", memory.DIAGNOSE_FIX):
        return _diagnose_within(args, limit)


def _diagnose_within(args: argparse.Namespace, limit: float | None) -> int:
    from ..memory import diagnosis_cache_mb
    from ..residuals import Settings, augmented_model, before_after, diagnose
    from ..residuals.report import summary, to_json
    from ..runs import read_runs

    source = args.data[0] if len(args.data) == 1 else args.data
    campaign = read_runs(source, quiet=args.quiet)
    model, trained_on, model_name = _model(args, campaign)
    runs = _select(campaign, [r for r in args.roles.split(",") if r], trained_on)
    arrays_bytes = 8 * sum(len(r) * len(r.columns) for r in campaign.runs)
    campaign.runs = list(runs)  # the other runs' data are not needed again: free them
    settings = Settings(
        alpha=args.alpha,
        min_share=args.min_share,
        n_null=args.n_null,
        max_effects=args.max_effects,
        seed=args.seed,
        cache_mb=diagnosis_cache_mb(sum(len(r) for r in runs), limit, arrays_bytes=arrays_bytes),
    )

    def split(text: str) -> tuple[str, ...]:
        return tuple(c for c in text.split(",") if c)

    d = diagnose(
        model,
        runs,
        settings=settings,
        exclude_columns=split(args.exclude_columns),
        include_columns=split(args.include_columns),
        quiet=args.quiet,
    )
    ba = before_after(d)
    payload = to_json(d, ba, model_name=model_name, data_name=campaign.name)
    bridged = getattr(model, "bridged", {})
    if bridged:
        payload["notes"].append(
            f"samples where the probe calibration gave no flow were bridged "
            f"by interpolation: {bridged}"
        )
    print(
        f"diagnosed {len(runs)} runs ({payload['data']['samples']} samples) of "
        f"{campaign.name} with {model_name}"
    )
    print(summary(payload))
    for note in payload["notes"]:
        print(f"note: {note}")
    if args.augment is not None:
        base_path = None if args.model == "linear" else str(Path(args.model).resolve())
        aug = augmented_model(d, base_path=base_path)
        if args.model == "linear":
            linear_path = args.augment.with_name(args.augment.stem + ".base.safetensors")
            model.save(linear_path)
            aug.base_path = linear_path.name
        aug.save(args.augment)
        print(f"wrote {args.augment}")
        payload["augmented_model"] = str(args.augment)
    if args.report is not None:
        from ..residuals.figures import write_report

        path = write_report(d, ba, payload, args.report)
        print(f"wrote {path}")
    emit_json(args, payload)
    return 0

"""``tusk diagnose``: find the residual of a model in recorded runs, trace it to a missing effect,
add it, report the error before and after."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import RunFormatError
from . import add_common, emit_json
from .executor_options import add_executor_options, executor_from_args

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

--augment OUT writes the augmented model: the base model with every effect's fix applied, a
wrench model that `tusk evaluate`, `tusk track`, `tusk onboard`, `tusk allocate bench` and
`tusk diagnose` itself take (its file names the base model's file by path and SHA-256).
--iterate diagnoses the augmented model again on the same runs, round after round, until the
verdict is `none` (at most --max-rounds); one section per round, with the errors after each.
The JSON's `servo` is the actuator-dynamics estimate (for `--servo-from`).

examples:
  tusk diagnose affine_sym.safetensors paper-campaign --json diag.json --report diag/
  tusk diagnose linear my-runs/ --augment augmented.safetensors
  tusk diagnose affine_sym.safetensors my-runs/ --iterate --augment fixed.safetensors
  tusk evaluate fixed.safetensors my-runs/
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
    p.add_argument(
        "--iterate",
        action="store_true",
        help="diagnose the augmented model again until the verdict is none",
    )
    p.add_argument(
        "--max-rounds", type=int, default=4, help="rounds of --iterate at most (default 4)"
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
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes (or a local Ray's CPUs) for the null tests of the families' grids; "
        "the diagnosis does not depend on it (default 1: in this process, the least memory)",
    )
    add_executor_options(p)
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


def data_name(campaign) -> str:
    """The data's own name: its folder's (a campaign.json name may be a generator's preset)."""
    return campaign.root.name if campaign.root is not None else campaign.name


def _round_payload(r, model_name: str, name: str) -> dict:
    from ..residuals.report import to_json

    payload = to_json(r.diagnosis, r.before_after, model_name=model_name, data_name=name)
    payload["round"] = r.index
    return payload


def _diagnose(args: argparse.Namespace) -> int:
    """The diagnosis within ``--max-memory``: checked from the files' size before reading,
    and a hard cap while it runs (tusk.memory)."""
    from .. import memory

    limit = memory.parse_size(args.max_memory) if args.max_memory else None
    files = memory.campaign_files(args.data[0] if len(args.data) == 1 else args.data)
    memory.check_reading(files, limit)
    from ..residuals.heap import large_arrays_on_heap
    from ..residuals.threads import single_blas_thread

    # BLAS on one thread for the whole command (the base model's fit, the report's
    # descriptors), as for the diagnosis itself: threads that wait for one another on shared
    # cores cost CPU time and gain no wall time on these tall, skinny products; and large
    # arrays kept on the heap (tusk.residuals.heap: no page faults for every long-run array)
    with (
        memory.MemoryCap(limit, "tusk diagnose", memory.DIAGNOSE_FIX),
        single_blas_thread(),
        large_arrays_on_heap(),
    ):
        return _diagnose_within(args, limit)


def _diagnose_within(args: argparse.Namespace, limit: float | None) -> int:
    from ..errors import ConfigError
    from ..memory import diagnosis_cache_mb
    from ..residuals import Settings
    from ..residuals.iterate import final_model, iterate
    from ..residuals.report import summary
    from ..runs import read_runs

    if args.max_rounds < 1:
        raise ConfigError("--max-rounds", f"{args.max_rounds}: give at least 1")
    source = args.data[0] if len(args.data) == 1 else args.data
    campaign = read_runs(source, quiet=args.quiet)
    name = data_name(campaign)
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

    base_path = None if args.model == "linear" else str(Path(args.model).resolve())
    with executor_from_args(args, args.workers) as executor:
        rounds = iterate(
            model,
            runs,
            settings=settings,
            max_rounds=args.max_rounds if args.iterate else 1,
            base_path=base_path,
            data_name=name,
            exclude_columns=split(args.exclude_columns),
            include_columns=split(args.include_columns),
            quiet=args.quiet,
            executor=executor,
        )
    payloads = [
        _round_payload(r, model_name if r.index == 1 else r.model.name, name) for r in rounds
    ]
    payload = payloads[0]
    bridged = getattr(model, "bridged", {})
    if bridged:
        payload["notes"].append(
            f"samples where the probe calibration gave no flow were bridged "
            f"by interpolation: {bridged}"
        )
    print(
        f"diagnosed {len(runs)} runs ({payload['data']['samples']} samples) of "
        f"{name} with {model_name}"
    )
    for p, r in zip(payloads, rounds, strict=True):
        if args.iterate:
            print(f"\n== round {r.index}: {p['model']} ==")
        print(summary(p, rules=r is rounds[-1]))
        for note in p["notes"]:
            print(f"note: {note}")
    if args.iterate:
        payload["rounds"] = [
            {
                k: p[k]
                for k in ("round", "model", "verdict", "effects", "rmse_before", "rmse_after")
            }
            for p in payloads
        ]
        payload["final_verdict"] = payloads[-1]["verdict"]
        payload["servo"] = next((p["servo"] for p in payloads if p["servo"]), None)
        ended = "none" if payloads[-1]["verdict"] == "none" else f"not none after {len(rounds)}"
        print(
            f"\niterate: {len(rounds)} round(s), verdict {ended}; held-out RMSE (6-D) by round: "
            + "; ".join(
                f"{p['round']}: {p['rmse_before']['aggregate']:.4g} -> "
                f"{p['rmse_after']['aggregate']:.4g}"
                for p in payloads
            )
        )
    final = final_model(rounds)
    if args.augment is not None:
        if final is rounds[0].model and not rounds[0].diagnosis.effects:
            print(f"note: no effect found, so no augmented model is written to {args.augment}")
        else:
            if args.model == "linear":
                linear_path = args.augment.with_name(args.augment.stem + ".base.safetensors")
                model.save(linear_path)
                final.layers[0].base_path = str(linear_path)
            final.save(args.augment)
            print(f"wrote {args.augment} ({final.name})")
            payload["augmented_model"] = str(args.augment)
    if args.report is not None:
        _reports(rounds, payloads, args.report, iterated=args.iterate)
    emit_json(args, payload)
    return 0


def _reports(rounds, payloads, out: Path, *, iterated: bool) -> None:
    """One report per round (DIR, or DIR/round-K with an index DIR/report.md)."""
    from ..residuals.figures import write_report

    if not iterated:
        print(
            f"wrote {write_report(rounds[0].diagnosis, rounds[0].before_after, payloads[0], out)}"
        )
        return
    lines = ["# Residual diagnosis, round by round", ""]
    for r, p in zip(rounds, payloads, strict=True):
        sub = out / f"round-{r.index}"
        write_report(r.diagnosis, r.before_after, p, sub)
        effects = ", ".join(e["family"] for e in p["effects"]) or "none"
        lines += [
            f"## Round {r.index}: {p['model']}",
            "",
            f"Verdict `{p['verdict']}`; effects: {effects}; held-out RMSE (6-D) "
            f"{p['rmse_before']['aggregate']:.4g} -> {p['rmse_after']['aggregate']:.4g}. "
            f"[The round's report](round-{r.index}/report.md).",
            "",
        ]
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {out / 'report.md'}")

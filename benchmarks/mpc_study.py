"""The MPC tracking study: slow servos, fast targets, MPC against the one-step allocator.

    python benchmarks/mpc_study.py MODEL [--seeds 3] [--duration 10] [--servo-from DIAG]
                                         [--diagnose] [--json PATH] [--figure PATH]

Set-ups: :func:`tusk.tracking.programs.servo_setups` at 10 m/s (Stage II schedule, Fz steps
every 0.5 s and 0.5/1/2 Hz sinusoids of 6 % of q S), flown through the ``slow-servo`` tunnel
(20 ms delay, 60 ms lag, 100 deg/s, 1 deg backlash, 0.2 deg deadband). Every controller has the
same weights (the default coefficients rule) and the same limits (+-25 deg, 150 deg/s on the
commands); the MPC plans over 14 steps of 10 ms (the delay plus two lags) with the target
previewed from the set-up's schedule. Controllers, all with the learned MODEL and the
tunnel oracle (the oracle with one-step and MPC only):

- ``one-step``: the box allocator;
- ``mpc``: the MPC with the true servo model;
- ``mpc (no preview)``: the same with the target held over the horizon;
- ``mpc (diagnosed)``: with the servo model of a diagnosis (``--servo-from DIAG``, or
  ``--diagnose``: ``tusk diagnose MODEL`` on the set-ups flown one-step with the allocation
  defaults, tunnel seeds apart from the rounds');
- ``mpc (lag x2)``: a deliberately wrong servo model, twice the lag.

Rounds (``--seeds``) are paired: round r flies every controller with the same tunnel seed.
Reported: Fz RMSE and the 6-D RMSE per controller (mean and std over rounds), and the paired
reduction against the one-step allocator of the same model per round. Runs one process
(``nice -n 10`` on a shared machine); the load average is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from tusk.allocation.servo import ServoModel, servo_from_file
from tusk.controller import ControllerSetup
from tusk.report.mpc import step_figure
from tusk.runs import TARGETS, WRENCH
from tusk.tracking.loop import round_seed, track_run
from tusk.tracking.programs import SLOW_SERVO, SLOW_SERVO_MPC, servo_setups

TRUTH = SLOW_SERVO
MPC = SLOW_SERVO_MPC
FZ = WRENCH.index("Fz_n")
DIAGNOSIS_ROUND = 100


def controllers(diagnosed: ServoModel | None) -> dict[str, ControllerSetup]:
    out = {
        "one-step": ControllerSetup(),
        "mpc": ControllerSetup(backend="mpc", mpc=MPC, servo=TRUTH),
        "mpc (no preview)": ControllerSetup(
            backend="mpc", mpc=replace(MPC, preview=False), servo=TRUTH
        ),
        "mpc (lag x2)": ControllerSetup(
            backend="mpc", mpc=MPC, servo=replace(TRUTH, lag_s=2 * TRUTH.lag_s, source="lag x2")
        ),
    }
    if diagnosed is not None:
        out["mpc (diagnosed)"] = ControllerSetup(backend="mpc", mpc=MPC, servo=diagnosed)
    return out


def errors(run) -> np.ndarray:
    return run.matrix(WRENCH) - run.matrix(TARGETS)


def fly(model, label, ctl: dict, setups, seeds: int, keep=None) -> dict:
    """label/controller -> per round {fz, rmse}; ``keep`` collects the runs of round 0."""
    out = {}
    for name, setup_ctl in ctl.items():
        rounds = []
        for r in range(seeds):
            runs = [
                track_run(
                    model,
                    s,
                    controller=setup_ctl,
                    seed=round_seed(s, r),
                    label=f"{label}-{name}".replace(" ", "_").replace("(", "").replace(")", ""),
                )
                for s in setups
            ]
            e = np.concatenate([errors(run) for run in runs])
            rounds.append(
                {
                    "round": r,
                    "fz_rmse_n": float(np.sqrt(np.mean(e[:, FZ] ** 2))),
                    "rmse_6d": float(np.sqrt(np.mean(e**2))),
                    "per_program_fz": {
                        run.meta.get("program", run.name): float(
                            np.sqrt(np.mean(errors(run)[:, FZ] ** 2))
                        )
                        for run in runs
                    },
                    "status_counts": [run.meta["tracking"]["status_counts"] for run in runs],
                }
            )
            if keep is not None and r == 0:
                keep[(label, name)] = runs
        out[name] = rounds
        fz = [x["fz_rmse_n"] for x in rounds]
        print(f"  {label:<10} {name:<18} Fz RMSE {np.mean(fz):.3f} +- {np.std(fz):.3f} N")
    return out


def diagnose_servo(model_path: str, model, setups, out_dir: Path):
    """The servo model of ``tusk diagnose MODEL`` on recorded one-step runs of ``setups``.

    The recording flies the allocation defaults (the ``fixed`` rule: W = I, l0 1e-4, l1 1e-3),
    as a user's recorded runs would: the coefficients rule smooths the commands so much that the
    lag carries under the 10 % materiality share of the residual (4.8 % here, docs/mpc.md).
    Tunnel seeds of round :data:`DIAGNOSIS_ROUND`, apart from the evaluation rounds.
    """
    from tusk.cli import main as tusk_main
    from tusk.tracking.experiment import write_tracking_runs

    recorder = ControllerSetup(weights_rule="fixed")
    runs = [
        track_run(model, s, controller=recorder, seed=round_seed(s, DIAGNOSIS_ROUND), label="rec")
        for s in setups
    ]
    root = write_tracking_runs({"one-step": runs}, out_dir / "recorded", name="mpc-study")
    diag = out_dir / "diagnosis.json"
    args = ["diagnose", model_path, str(root), "--roles", "tracking", "--json", str(diag)]
    tusk_main([*args, "--quiet"])
    doc = json.loads(diag.read_text())
    try:
        return servo_from_file(diag), doc
    except Exception as exc:  # noqa: BLE001 - the study reports a diagnosis that found none
        print(f"  diagnosis gave no servo model: {exc}")
        return None, doc


def reductions(result: dict, base: str = "one-step") -> dict:
    """Paired per-round reduction of Fz and 6-D RMSE against ``base`` (same model)."""
    out = {}
    for label, per in result.items():
        ref = per[base]
        for name, rounds in per.items():
            if name == base:
                continue
            fz = [1 - a["fz_rmse_n"] / b["fz_rmse_n"] for a, b in zip(rounds, ref, strict=True)]
            six = [1 - a["rmse_6d"] / b["rmse_6d"] for a, b in zip(rounds, ref, strict=True)]
            out[f"{label}: {name}"] = {
                "fz_reduction_mean": float(np.mean(fz)),
                "fz_reduction_std": float(np.std(fz)),
                "rmse_6d_reduction_mean": float(np.mean(six)),
                "rmse_6d_reduction_std": float(np.std(six)),
                "per_round_fz": fz,
            }
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model", help="learned model file")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="set-up length [s]")
    parser.add_argument("--servo-from", type=Path, help="diagnosis JSON for 'mpc (diagnosed)'")
    parser.add_argument("--diagnose", action="store_true", help="diagnose the one-step runs")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--figure", type=Path, help="step-response figure (PNG)")
    parser.add_argument("--work", type=Path, help="folder for the diagnosis (default: temp)")
    args = parser.parse_args(argv)
    from tusk.learning import load_model

    start, load_before = time.perf_counter(), os.getloadavg()
    model = load_model(args.model)
    setups = servo_setups([10.0], duration_s=args.duration)
    kept: dict = {}
    result = {}
    print("one-step and MPC, learned model and oracle:")
    result["affine-sym"] = fly(model, "affine-sym", controllers(None), setups, args.seeds, kept)
    oracle_ctl = {k: v for k, v in controllers(None).items() if k in ("one-step", "mpc")}
    result["oracle"] = fly("oracle", "oracle", oracle_ctl, setups, args.seeds, kept)
    diagnosed, diag_doc = None, None
    if args.servo_from is not None:
        diagnosed = servo_from_file(args.servo_from)
    elif args.diagnose:
        work = args.work or Path(tempfile.mkdtemp(prefix="mpc_study_"))
        diagnosed, diag_doc = diagnose_servo(args.model, model, setups, work)
    if diagnosed is not None:
        print(f"diagnosed servo: {diagnosed}")
        ctl = {"mpc (diagnosed)": controllers(diagnosed)["mpc (diagnosed)"]}
        result["affine-sym"].update(fly(model, "affine-sym", ctl, setups, args.seeds))
    red = reductions(result)
    for k, v in red.items():
        fz = f"{100 * v['fz_reduction_mean']:+.1f} +- {100 * v['fz_reduction_std']:.1f} %"
        print(f"{k:<32} Fz {fz}   6-D {100 * v['rmse_6d_reduction_mean']:+.1f} %")
    oracle_mpc = np.mean([x["fz_rmse_n"] for x in result["oracle"]["mpc"]])
    learned_mpc = np.mean([x["fz_rmse_n"] for x in result["affine-sym"]["mpc"]])
    print(f"learned MPC / oracle MPC Fz RMSE: {learned_mpc / oracle_mpc:.2f}")
    load_after = os.getloadavg()
    wall = time.perf_counter() - start
    print(f"{wall:.0f} s; load average {load_before[0]:.1f} -> {load_after[0]:.1f}")
    if args.figure:
        steps = {
            k: next(r for r in runs if r.meta.get("program") == "steps")
            for k, runs in kept.items()
        }
        step_figure(steps, args.figure)
        print(f"wrote {args.figure}")
    out = {
        "model": str(args.model),
        "setups": [s.name for s in setups],
        "duration_s": args.duration,
        "seeds": args.seeds,
        "servo_truth": TRUTH.to_dict(),
        "servo_diagnosed": None if diagnosed is None else diagnosed.to_dict(),
        "diagnosis_effects": None if diag_doc is None else diag_doc.get("effects"),
        "mpc": MPC.to_dict(),
        "results": result,
        "reductions": red,
        "wall_time_s": wall,
        "load_average_before_after": [load_before, load_after],
    }
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()

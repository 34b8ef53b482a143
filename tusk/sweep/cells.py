"""One cell of a sweep, as a task: train, evaluate and optionally track, from arrays alone.

A task carries the training and validation arrays, the probe calibration as arrays and header,
the tracking set-ups as runs, and plain values; it returns plain numbers and the model file's
bytes. Nothing in it refers to the machine that sent it, so any executor can run it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..learning.evaluate import speed_key

IN_DISTRIBUTION_MPS = 10.0
SHIFTED_MPS = 14.0


def _evaluation_numbers(evaluation: dict) -> dict:
    """The numbers the sweep's table shows from :func:`tusk.learning.evaluate_arrays`."""
    per_speed = evaluation["per_speed"]
    out = {"val_rmse": evaluation["overall"]["rmse"]}
    for v in (IN_DISTRIBUTION_MPS, SHIFTED_MPS):
        g = per_speed.get(speed_key(v))
        out[f"val_rmse_{v:g}"] = None if g is None else g["rmse"]
        out[f"val_fz_rmse_{v:g}"] = None if g is None else g["rmse_per_channel"][2]
    deg = evaluation["degradation_pct"]
    out["degradation_pct"] = None if deg is None else deg["rmse"]
    return out


def _tracking_numbers(result: dict) -> dict:
    overall = result["models"]["model"]["per_round"][0]["overall"]
    return {
        "track_rmse": overall["rmse"],
        "track_fz_rmse": overall["rmse_per_channel"][2],
        "track_rmssd_deg": overall["rmssd_mean_deg"],
        "track_saturated_share": overall["saturated_share"],
    }


def _track(model, setups, *, controller: str | None, track_s: float | None) -> dict:
    """Round 0 of the tracking experiment with the cell's controller set-up and its target."""
    from ..controller import WrenchTarget
    from ..runs import read_run
    from ..tracking import tracking_experiment, truncated, with_target
    from .spec import controller_setup

    setup = controller_setup(controller)
    target = None
    if setup.target_rule == "file":
        target = WrenchTarget.from_run(read_run(setup.target_path()))
    else:  # before truncating: the program is relative to the set-up's mean attitude
        setups = with_target(setups, setup.target_rule)
    setups = [truncated(s, track_s) for s in setups]
    return tracking_experiment(
        {"model": model}, setups, rounds=1, controller=setup, target=target, quiet=True
    )


def run_cell(task) -> dict:
    """Train ``model`` with ``training`` and ``seed``; evaluate; track when set-ups are given.

    ``task``: (model name, TrainConfig dict, seed, train arrays, validation arrays, calibration
    arrays, calibration header, tracking set-ups or None, ``{"controller": file or None,
    "track_s": seconds or None}``). Returns the
    cell's numbers, its training time and epochs, and ``model_bytes`` (the model file).
    """
    from ..calibration.aircraft import AircraftCalibration
    from ..learning import TrainConfig
    from ..learning.evaluate import evaluate_arrays
    from ..learning.train import fit_arrays

    model_name, training, seed, train, val, cal_arrays, cal_header, setups, track = task
    config = TrainConfig.from_dict(training)
    model = fit_arrays(train, model_name, config=config, seed=seed, quiet=True)
    model.calibration = AircraftCalibration.from_arrays(cal_arrays, cal_header)
    numbers = _evaluation_numbers(evaluate_arrays(model, val))
    if setups is not None:
        numbers.update(_tracking_numbers(_track(model, setups, **track)))
    with tempfile.TemporaryDirectory() as tmp:
        path = model.save(Path(tmp) / "model.safetensors")
        model_bytes = path.read_bytes()
    return {
        "numbers": numbers,
        "train_time_s": model.info["training"]["time_s"],
        "epochs": model.info["training"]["epochs"],
        "model_bytes": model_bytes,
    }

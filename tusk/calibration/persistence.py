"""Saving and loading calibrations: safetensors weights plus a JSON header (tusk.persist).

Two kinds of file: ``probe_calibration`` (one :class:`ProbeCalibrator`) and
``aircraft_calibration`` (an :class:`AircraftCalibration`, the aircraft's two probes).
:func:`load_calibration` returns whichever the file holds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ModelFileError
from ..persist import file_kind, load_arrays, save_arrays

PROBE_KIND = "probe_calibration"
AIRCRAFT_KIND = "aircraft_calibration"
KINDS = (PROBE_KIND, AIRCRAFT_KIND)


def save_calibration(calibration, path) -> Path:
    """Write a fitted :class:`ProbeCalibrator` or :class:`AircraftCalibration` to ``path``."""
    from .aircraft import AircraftCalibration

    kind = AIRCRAFT_KIND if isinstance(calibration, AircraftCalibration) else PROBE_KIND
    arrays, header = calibration.to_arrays()
    return save_arrays(path, arrays, header, kind=kind)


def load_calibration(path):
    """Read a file written by ``save``: a :class:`ProbeCalibrator` or an
    :class:`AircraftCalibration`, whichever it holds.

    Raises
    ------
    ModelFileError
        When the file is missing, not a tusk file, another kind of model or another
        conventions version.
    """
    from .aircraft import AircraftCalibration
    from .calibrator import ProbeCalibrator

    if not Path(path).is_file():
        raise ModelFileError(f"{path}: file not found")
    try:
        kind = file_kind(path)
    except ModelFileError as exc:
        reason = exc.__cause__ or exc
        raise ModelFileError(f"{path}: not a tusk calibration file ({reason})") from exc
    if kind not in KINDS:
        raise ModelFileError(f"{path}: holds a {kind!r}, not a calibration ({' or '.join(KINDS)})")
    arrays, header = load_arrays(path, kind=kind)
    if kind == PROBE_KIND:
        return ProbeCalibrator.from_arrays(arrays, header, source=str(path))
    return AircraftCalibration.from_arrays(arrays, header, source=str(path))


def _scores_to_json(cv: dict) -> dict:
    return {k: {str(d): s for d, s in v.items()} for k, v in cv.items()}


def _scores_from_json(cv: dict) -> dict:
    return {k: {int(d): s for d, s in v.items()} for k, v in cv.items()}


def probe_to_arrays(cal) -> tuple[dict[str, np.ndarray], dict]:
    """A fitted ProbeCalibrator as (arrays, JSON header)."""
    from .nn_design import OUTPUTS, POLY_SCALE

    header = {
        "method": cal.method_,
        "params": cal.get_params(),
        "n_points": cal.n_points_,
        "fingerprint": cal.fingerprint_,
        "seed": cal.seed_,
        "cv_rmse": _scores_to_json(cal.cv_rmse_),
        "poly_scale": POLY_SCALE,
    }
    arrays = {"range": cal.range_}
    if cal.method_ == "nn":
        arrays.update({f"nn.{k}": v for k, v in cal.params_.items()})
        arrays.update(
            {
                "x_mean": cal.x_mean_,
                "x_std": cal.x_std_,
                "y_mean": cal.y_mean_,
                "y_std": cal.y_std_,
            }
        )
        header.update(
            train_info=cal.train_info_, outputs=list(OUTPUTS), skip_degree=cal.skip_degree_
        )
    else:
        arrays.update({f"poly.{k}": v for k, v in cal.coef_.items()})
        header["degree"] = cal.degree_
    return arrays, header


def probe_from_arrays(cls, arrays: dict, header: dict, *, source: str = ""):
    """Rebuild a fitted ``cls`` (ProbeCalibrator) from :func:`probe_to_arrays` output."""
    from .nn_design import POLY_SCALE

    try:
        if header.get("poly_scale", POLY_SCALE) != POLY_SCALE:
            raise ModelFileError(f"poly_scale {header['poly_scale']} is not {POLY_SCALE}")
        params = dict(header["params"])
        params["degrees"] = tuple(params["degrees"])
        cal = cls(**params)
        cal.method_ = header["method"]
        cal.n_points_ = int(header["n_points"])
        cal.fingerprint_ = header["fingerprint"]
        cal.seed_ = int(header["seed"])
        cal.cv_rmse_ = _scores_from_json(header["cv_rmse"])
        cal.range_ = arrays["range"]
        if cal.method_ == "nn":
            cal.params_ = {k[3:]: v for k, v in arrays.items() if k.startswith("nn.")}
            cal.x_mean_, cal.x_std_ = arrays["x_mean"], arrays["x_std"]
            cal.y_mean_, cal.y_std_ = arrays["y_mean"], arrays["y_std"]
            cal.train_info_ = header.get("train_info", {})
            cal.skip_degree_ = {k: int(d) for k, d in header["skip_degree"].items()}
        else:
            cal.coef_ = {k[5:]: v for k, v in arrays.items() if k.startswith("poly.")}
            cal.degree_ = {k: int(d) for k, d in header["degree"].items()}
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: not a valid probe calibration ({exc!r})") from exc
    return cal

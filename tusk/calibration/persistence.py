"""Saving and loading calibrations: safetensors weights plus a JSON header (tusk.persist).

Two kinds of file: ``probe_calibration`` (one :class:`ProbeCalibrator`) and
``aircraft_calibration`` (an :class:`AircraftCalibration`, the aircraft's two probes).
:func:`load_calibration` returns whichever the file holds.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ModelFileError
from ..persist import load_arrays, save_arrays

PROBE_KIND = "probe_calibration"
AIRCRAFT_KIND = "aircraft_calibration"
KINDS = (PROBE_KIND, AIRCRAFT_KIND)


def file_kind(path) -> str:
    """The ``kind`` recorded in a tusk safetensors file's header."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: file not found")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
        return str(json.loads(meta["tusk"]).get("kind"))
    except (SafetensorError, OSError, ValueError, KeyError) as exc:
        raise ModelFileError(f"{path}: not a tusk calibration file ({exc!r})") from exc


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

    kind = file_kind(path)
    if kind not in KINDS:
        raise ModelFileError(f"{path}: holds a {kind!r}, not a calibration ({' or '.join(KINDS)})")
    arrays, header = load_arrays(path, kind=kind)
    if kind == PROBE_KIND:
        return ProbeCalibrator.from_arrays(arrays, header, source=str(path))
    return AircraftCalibration.from_arrays(arrays, header, source=str(path))

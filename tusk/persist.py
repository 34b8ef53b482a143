"""Saved models and calibrations: safetensors weights plus a JSON header, never pickles.

A file from someone else cannot run code on the loading machine: safetensors holds only arrays,
and the header is plain JSON. The header records what the file is (``kind``), tusk's conventions
version and whatever the saver adds (architecture, normalization, data fingerprint).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ModelFileError
from .runs import CONVENTIONS
from .textio import parse_json

# What a tusk file may hold: float arrays (float16 would lose the weights' precision; integer
# bytes are what a relabelled float tensor reads as), every value finite.
ARRAY_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _file_error(path, problem: str, fix: str | None = None) -> ModelFileError:
    return ModelFileError(f"{path}: {problem}" + (f" ({fix})" if fix else ""))


_HEADER_KEY = "tusk"


def save_arrays(
    path: str | Path, arrays: dict[str, np.ndarray], header: dict, *, kind: str
) -> Path:
    """Write ``arrays`` and ``header`` (JSON-serializable) to ``path`` as one safetensors file."""
    from safetensors.numpy import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    full = {"kind": kind, "conventions": CONVENTIONS, "tusk_version": __version__, **header}
    contiguous = {k: np.ascontiguousarray(v) for k, v in arrays.items()}
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(contiguous, str(tmp), metadata={_HEADER_KEY: json.dumps(full)})
    tmp.replace(path)
    return path


def _read(path: str | Path, *, arrays: bool) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays (if asked) and the parsed tusk header of a safetensors file."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: file not found")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
            data = {k: fh.get_tensor(k) for k in fh.keys()} if arrays else {}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a tusk safetensors file ({exc})") from exc
    if _HEADER_KEY not in meta:
        raise ModelFileError(f"{path}: safetensors file without a tusk header")
    header = parse_json(meta[_HEADER_KEY], f"{path}: tusk header", _file_error)
    if not isinstance(header, dict):
        raise ModelFileError(f"{path}: the tusk header is {type(header).__name__}, not an object")
    for name, array in data.items():
        _check_array(path, name, array)
    return data, header


def _check_array(path: Path, name: str, array: np.ndarray) -> None:
    """Refuse a tensor that is not float32/float64 or holds NaN or inf."""
    if array.dtype not in ARRAY_DTYPES:
        raise ModelFileError(
            f"{path}: tensor '{name}' is {array.dtype}, tusk files hold float32 or float64 "
            "(the file is damaged or was converted; save it again with tusk)"
        )
    bad = int(np.count_nonzero(~np.isfinite(array)))
    if bad:
        raise ModelFileError(
            f"{path}: tensor '{name}' holds {bad} NaN or inf value(s) of {array.size} "
            "(a diverged fit or a damaged file; fit it again)"
        )


def read_header(path: str | Path) -> dict:
    """The JSON header of a file written by :func:`save_arrays`, without reading its arrays."""
    return _read(path, arrays=False)[1]


def file_kind(path: str | Path) -> str:
    """What a tusk file holds (the header's ``kind``: a model, a calibration, ...)."""
    return str(read_header(path).get("kind"))


def load_arrays(path: str | Path, *, kind: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read a file written by :func:`save_arrays`; check its ``kind`` and conventions."""
    arrays, header = _read(path, arrays=True)
    if header.get("kind") != kind:
        raise ModelFileError(f"{path}: holds a {header.get('kind')!r}, expected a {kind!r}")
    if header.get("conventions") != CONVENTIONS:
        raise ModelFileError(
            f"{path}: conventions {header.get('conventions')!r}, this tusk uses {CONVENTIONS!r}"
        )
    return arrays, header


def fingerprint(*arrays: np.ndarray) -> str:
    """Short SHA-256 of the bytes of ``arrays``: which data a model was fit on."""
    digest = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    return digest.hexdigest()[:16]


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex): which file another one was built on."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()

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
    try:
        return data, json.loads(meta[_HEADER_KEY])
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: unreadable tusk header ({exc})") from exc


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

"""Checks of a wrench-model file against the architecture its own header declares.

A model file is refused (:class:`~tusk.errors.ModelFileError`, naming the file and the tensor or
header field) unless its tensors are exactly the ones the declared structure, width, depth and
observation size imply (the same names, those shapes) and the normalization is finite with
positive scales; :mod:`tusk.persist` has already refused any tensor that is not float32 or
float64 or holds NaN or inf. A file edited by hand, relabelled (F32 bytes
read as I32), truncated to float16 or grown by a tensor would otherwise load and fly wrong
numbers. :func:`check_model_file` is what :func:`tusk.learning.load_model` calls before it builds
the model.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import ModelFileError
from .specs import N_U, N_Y

_NORM_SIZES = {
    "o_mean": "n_obs",
    "o_scale": "n_obs",
    "u_scale": N_U,
    "y_mean": N_Y,
    "y_scale": N_Y,
}


def expected_weight_shapes(
    structure: str, n_obs: int, *, width: int, depth: int
) -> dict[str, tuple[int, ...]]:
    """Tensor name -> shape of a network of :mod:`tusk.learning.nets` (its state dict)."""
    n_in = n_obs + (N_U if structure == "unstructured" else 0)
    shapes: dict[str, tuple[int, ...]] = {}
    for i in range(depth - 1):
        shapes[f"hidden.{i}.weight"] = (width, n_in if i == 0 else width)
        shapes[f"hidden.{i}.bias"] = (width,)
    heads = {"head_a": N_Y, "head_b": N_Y * N_U} if structure == "affine" else {"head": N_Y}
    for name, n_out in heads.items():
        shapes[f"{name}.weight"] = (n_out, width)
        shapes[f"{name}.bias"] = (n_out,)
    return shapes


def _field(path: Path, header: Mapping, key: str, kind: type, what: str):
    value = header.get(key)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ModelFileError(
            f"{path}: header field '{key}' is {type(value).__name__}, expected {what} "
            "(the file is damaged or not written by tusk; train the model again)"
        )
    return value


def check_header(path: Path, header) -> None:
    """The header's structural fields have the types :func:`load_model` reads."""
    if not isinstance(header, Mapping):
        raise ModelFileError(f"{path}: the tusk header is {type(header).__name__}, not an object")
    _field(path, header, "model", str, "a model name")
    arch = _field(path, header, "architecture", Mapping, "an object")
    norm = _field(path, header, "normalization", Mapping, "an object")
    for key in ("width", "depth"):
        value = arch.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 4096:
            raise ModelFileError(
                f"{path}: architecture '{key}' is {value!r}, expected a whole number in 1..4096"
            )
    if arch["depth"] < 2:
        raise ModelFileError(f"{path}: architecture 'depth' is {arch['depth']}, at least 2")
    for key in ("calibration", "training", "data"):
        if header.get(key) is not None and not isinstance(header[key], Mapping):
            raise ModelFileError(
                f"{path}: header field '{key}' is {type(header[key]).__name__}, expected an "
                "object or null"
            )
    for key in _NORM_SIZES:
        if not isinstance(norm.get(key), list):
            raise ModelFileError(f"{path}: normalization '{key}' is missing or not a list")
    u0 = header.get("u0_deg", [0.0] * N_U)
    if not isinstance(u0, list):
        raise ModelFileError(f"{path}: header field 'u0_deg' is not a list of {N_U} numbers")


def _check_finite(path: Path, name: str, values: np.ndarray) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        raise ModelFileError(
            f"{path}: '{name}' holds {int(bad.sum())} NaN or inf value(s) of "
            f"{values.size}; the training diverged or the file is damaged (train it again)"
        )


def check_model_file(
    path: Path, header: Mapping, weights: Mapping[str, np.ndarray], structure: str, n_obs: int
) -> None:
    """Refuse ``weights`` and the header's normalization unless they match the architecture.

    Parameters
    ----------
    path : the model file, for messages.
    header : its parsed header (checked by :func:`check_header` first).
    weights : the network tensors (the calibration's are checked by their own loader).
    structure, n_obs : the structure and observation size the header's model name implies.
    """
    check_header(path, header)
    arch = header["architecture"]
    expected = expected_weight_shapes(structure, n_obs, width=arch["width"], depth=arch["depth"])
    missing = sorted(set(expected) - set(weights))
    extra = sorted(set(weights) - set(expected))
    if missing or extra:
        parts = [f"missing {', '.join(missing[:4])}"] if missing else []
        parts += [f"unexpected {', '.join(extra[:4])}"] if extra else []
        raise ModelFileError(
            f"{path}: tensors do not match the declared {structure} network "
            f"(width {arch['width']}, depth {arch['depth']}): {'; '.join(parts)}"
        )
    for name, shape in expected.items():
        array = weights[name]  # dtype and finiteness: tusk.persist checked every tensor
        if array.shape != shape:
            raise ModelFileError(
                f"{path}: tensor '{name}' has shape {array.shape}, the declared architecture "
                f"(n_obs {n_obs}, width {arch['width']}, depth {arch['depth']}) gives {shape}"
            )
    norm = header["normalization"]
    for key, size in _NORM_SIZES.items():
        size = n_obs if size == "n_obs" else size
        try:
            values = np.asarray(norm[key], dtype=float)
        except (TypeError, ValueError):
            raise ModelFileError(
                f"{path}: normalization '{key}' is not a list of numbers"
            ) from None
        if values.shape != (size,):
            raise ModelFileError(
                f"{path}: normalization '{key}' has {values.size} values, expected {size}"
            )
        _check_finite(path, f"normalization.{key}", values)
        if key.endswith("scale") and (values <= 0).any():
            raise ModelFileError(f"{path}: normalization '{key}' holds a scale <= 0")
    try:
        u0 = np.asarray(header.get("u0_deg", [0.0] * N_U), dtype=float)
    except (TypeError, ValueError):
        u0 = np.empty(0)
    if u0.shape != (N_U,) or not np.isfinite(u0).all():
        raise ModelFileError(f"{path}: 'u0_deg' must be {N_U} finite numbers")

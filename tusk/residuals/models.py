"""Loading a base model from a file: a ``tusk.learning`` model, or the linear fallback."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ModelFileError
from .base import BaseModel, LearnedModel
from .linear import KIND as LINEAR_KIND
from .linear import LinearAffineModel


def file_kind(path: str | Path) -> str:
    """The ``kind`` in a tusk safetensors file's header."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: model file not found")
    try:
        with safe_open(str(path), framework="numpy") as fh:
            meta = fh.metadata() or {}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a tusk model file ({exc})") from exc
    try:
        return str(json.loads(meta.get("tusk", "{}")).get("kind", ""))
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: unreadable tusk header ({exc})") from exc


def load_base_model(path: str | Path) -> BaseModel:
    """A :class:`~tusk.residuals.base.BaseModel` from a model file of any kind tusk writes."""
    if file_kind(path) == LINEAR_KIND:
        return LinearAffineModel.load(path)
    from ..learning import load_model

    return LearnedModel(load_model(path))  # raises ModelFileError for anything else

"""Loading a base model from a file: a ``tusk.learning`` model, or the linear fallback."""

from __future__ import annotations

from pathlib import Path

from .base import BaseModel, LearnedModel
from .linear import KIND as LINEAR_KIND
from .linear import LinearAffineModel


def load_base_model(path: str | Path) -> BaseModel:
    """A :class:`~tusk.residuals.base.BaseModel` from a model file of any kind tusk writes.

    Raises
    ------
    ModelFileError
        The file is missing, not a tusk file, or of a kind that is no wrench model.
    """
    from ..persist import file_kind

    if file_kind(path) == LINEAR_KIND:
        return LinearAffineModel.load(path)
    from ..learning import load_model

    return LearnedModel(load_model(path))

"""Loading a base model from a file: a ``tusk.learning`` model, the linear fallback, or an
augmented model."""

from __future__ import annotations

from pathlib import Path

from .augmented import KIND as AUGMENTED_KIND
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

    kind = file_kind(path)
    if kind == LINEAR_KIND:
        return LinearAffineModel.load(path)
    if kind == AUGMENTED_KIND:
        from .augmented import load_augmented

        return load_augmented(path)
    from ..learning.model import load_wrench_model

    return LearnedModel(load_wrench_model(path))

"""Close the loop: diagnose, apply the fixes, diagnose the augmented model again.

Each round diagnoses the current model on the same runs, scores its effects on held-out folds
(:func:`~tusk.residuals.augment.before_after`) and, when it found any, makes the augmented
model (:func:`~tusk.residuals.augment.augmented_model`) the next round's model. The loop ends at
the first round whose verdict is ``none`` (nothing material is left) or after ``max_rounds``.
The rounds nest: the last augmented model holds every round's fixes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..runs import Run
from .augment import BeforeAfter, augmented_model, before_after
from .augmented import AugmentedModel
from .base import as_base_model
from .diagnose import Diagnosis, Settings, diagnose

MAX_ROUNDS = 4


@dataclass(repr=False)
class Round:
    """One round: its number (from 1), the model diagnosed, the diagnosis, the held-out errors
    before and after its effects, and the model with its fixes (None at verdict ``none``)."""

    index: int
    model: object
    diagnosis: Diagnosis
    before_after: BeforeAfter
    augmented: AugmentedModel | None

    def __repr__(self) -> str:
        return (
            f"Round({self.index}, verdict={self.diagnosis.verdict!r}, rmse "
            f"{self.before_after.rmse_before['aggregate']:.4g} -> "
            f"{self.before_after.rmse_after['aggregate']:.4g})"
        )


def iterate(
    model,
    runs: Sequence[Run],
    *,
    settings: Settings | None = None,
    max_rounds: int = MAX_ROUNDS,
    base_path: str | None = None,
    data_name: str = "",
    exclude_columns: Sequence[str] = (),
    include_columns: Sequence[str] = (),
    quiet: bool = True,
    executor=None,
) -> list[Round]:
    """Diagnose and augment until the verdict is ``none`` (see the module docstring).

    ``base_path``: the first model's file (recorded in the augmented model); the other
    arguments are :func:`~tusk.residuals.diagnose`'s.
    """
    current = as_base_model(model)
    rounds: list[Round] = []
    for k in range(1, max_rounds + 1):
        d = diagnose(
            current,
            runs,
            settings=settings,
            exclude_columns=exclude_columns,
            include_columns=include_columns,
            quiet=quiet,
            executor=executor,
        )
        ba = before_after(d)
        aug = (
            augmented_model(d, base_path=base_path if k == 1 else None, data_name=data_name)
            if d.effects
            else None
        )
        rounds.append(Round(k, current, d, ba, aug))
        if aug is None:
            break
        current = aug
    return rounds


def final_model(rounds: list[Round]):
    """The model with every round's fixes (the first model when no round found one)."""
    for r in reversed(rounds):
        if r.augmented is not None:
            return r.augmented
    return rounds[0].model

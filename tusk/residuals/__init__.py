"""Residual diagnosis: find the residual of a wrench model in recorded runs, trace it to an
effect the model lacks, add the effect, and report the error before and after.

Typical use::

    from tusk.residuals import diagnose, before_after, augmented_model, load_base_model
    model = load_base_model("affine_sym.safetensors")     # or LinearAffineModel().fit(runs)
    d = diagnose(model, campaign.by_role("validation"))
    d.verdict, d.effects                                  # family name or "none", evidence
    ba = before_after(d)                                  # held-out RMSE before and after
    augmented_model(d).save("augmented.safetensors")      # a wrench model: base + the fixes
    rounds = iterate(model, runs)                          # diagnose, augment, again until none
    final_model(rounds).save("fixed.safetensors")          # tusk.learning.load_model reads it

See docs/diagnosis.md for the method, the decision rules and the JSON schema. Importing this
package imports neither torch nor matplotlib.
"""

from ..allocation.servo import ServoModel
from .actuator import LagAwareCommander, lag_aware_commands, servo_response
from .augment import BeforeAfter, augmented_model, before_after
from .augmented import AugmentedModel, load_augmented
from .base import BaseModel, FiniteFlow, LearnedModel, as_base_model
from .diagnose import FAMILIES, Diagnosis, Effect, Settings, diagnose
from .iterate import Round, final_model, iterate
from .linear import LinearAffineModel
from .models import load_base_model

__all__ = [
    "FAMILIES",
    "AugmentedModel",
    "BaseModel",
    "BeforeAfter",
    "Diagnosis",
    "Effect",
    "FiniteFlow",
    "LagAwareCommander",
    "LearnedModel",
    "LinearAffineModel",
    "Round",
    "ServoModel",
    "Settings",
    "as_base_model",
    "augmented_model",
    "before_after",
    "diagnose",
    "final_model",
    "iterate",
    "lag_aware_commands",
    "load_augmented",
    "load_base_model",
    "servo_response",
]

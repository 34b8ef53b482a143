"""Learned wrench models: observation, the control-affine network with its symmetry prior and
its baselines, training, evaluation, B analysis and a numpy fast path for the onboard loop.

Typical use::

    from tusk.learning import fit, evaluate, load_model
    model = fit(campaign, "affine-sym", seed=0)        # calibrates from the campaign if needed
    model.save("affine_sym.safetensors")
    model = load_model("affine_sym.safetensors")       # numpy only, carries its calibration
    o = model.observation(run)                         # (N, 13)
    A, B = model.affine_terms(o)                       # (N, 6), (N, 6, 4): y = A + B u
    y = model.predict(o, u)
    report = evaluate(model, campaign)                 # per speed / stage RMSE, degradation

Models learn in the dynamic-pressure scaling by default (:mod:`tusk.learning.scaling`: y / V_r^2
from speed-free observations, so they carry the V^2 growth of the loads to other speeds);
``TrainConfig(scaling="none")`` is the paper's dimensional parameterization.

Importing this package does not import torch; training and :meth:`WrenchModel.to_torch` do.
"""

from .banalysis import b_analysis, b_analysis_campaign
from .dataset import RunArrays, campaign_arrays
from .evaluate import evaluate, evaluate_arrays, metrics
from .model import WrenchModel, load_model
from .observation import FlowCalibration, controls, observation, observation_frame, wrench
from .scaling import scale_observation
from .specs import (
    DEFAULT_SCALING,
    MODEL_NAMES,
    MODELS,
    OBS_NAMES,
    SCALINGS,
    SIGN,
    ModelSpec,
    TrainConfig,
    model_spec,
)
from .symmetry import symmetry_residual
from .train import default_calibration, fit, fit_arrays

__all__ = [
    "DEFAULT_SCALING",
    "MODELS",
    "MODEL_NAMES",
    "OBS_NAMES",
    "SCALINGS",
    "SIGN",
    "FlowCalibration",
    "ModelSpec",
    "RunArrays",
    "TrainConfig",
    "WrenchModel",
    "b_analysis",
    "b_analysis_campaign",
    "campaign_arrays",
    "controls",
    "default_calibration",
    "evaluate",
    "evaluate_arrays",
    "fit",
    "fit_arrays",
    "load_model",
    "metrics",
    "model_spec",
    "observation",
    "observation_frame",
    "scale_observation",
    "symmetry_residual",
    "wrench",
]

"""Model names, their structure, and the training hyperparameters with their defaults.

Importable without torch: the CLI lists the names and the defaults from here.

The five models of the paper's comparisons:

=====================  ============  ==========  ===============
name                   structure     wing taps   symmetry prior
=====================  ============  ==========  ===============
``affine-sym``         affine        yes         yes
``affine``             affine        yes         no
``affine-nows``        affine        no          no
``unstructured``       unstructured  yes         no
``unstructured-nows``  unstructured  no          no
=====================  ============  ==========  ===============

*affine*: y = A(o) + B(o) u, A and B heads on a shared backbone. *unstructured*: an MLP
(o, u) -> y, whose ``affine_terms`` are its linearization in u.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ..errors import ConfigError
from ..runs import CONTROLS, PROBE_PORTS, TAPS, TIME, WRENCH

# The paper's mirror signs: B[:, la] + SIGN * B[:, ra] = 0 for a left/right-symmetric airframe
# (tusk's sign conventions make a positive command on either flaperon roll right wing down).
SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
FLAPERONS = (0, 1)  # columns of u (and B) of the left and right flaperon

FLOW_NAMES = ("V0_mps", "alpha0_deg", "beta0_deg", "V1_mps", "alpha1_deg", "beta1_deg")
TAP_NAMES = TAPS  # the wing taps, named once in tusk.runs
OBS_NAMES = FLOW_NAMES + TAP_NAMES
N_FLOW, N_OBS, N_U, N_Y = len(FLOW_NAMES), len(OBS_NAMES), len(CONTROLS), len(WRENCH)
# columns a model already reads or predicts: never an extra input
RESERVED_COLUMNS = frozenset((TIME, *PROBE_PORTS, *TAPS, *CONTROLS, *WRENCH))

# Parameterizations of the wrench (tusk.learning.scaling): "dynamic-pressure" predicts
# y / V_r^2 from speed-free observations; "none" is the paper's dimensional y = A(o) + B(o) u.
SCALINGS = ("dynamic-pressure", "none")
DEFAULT_SCALING = "dynamic-pressure"


def check_scaling(scaling) -> str:
    """``scaling`` if it is one of :data:`SCALINGS`, else :class:`ConfigError` listing them."""
    if scaling not in SCALINGS:
        raise ConfigError(
            "scaling", f"unknown scaling {scaling!r}; the scalings are {', '.join(SCALINGS)}"
        )
    return scaling


@dataclass(frozen=True)
class ModelSpec:
    """What a model name means.

    Attributes
    ----------
    name : the CLI and API name.
    structure : ``"affine"`` or ``"unstructured"``.
    taps : whether the observation includes the wing taps ps0..ps6.
    symmetry : whether training adds the soft symmetry loss on B's flaperon columns.
    label : the name used in tables (the paper's).
    """

    name: str
    structure: str
    taps: bool
    symmetry: bool
    label: str

    @property
    def obs_names(self) -> tuple[str, ...]:
        return OBS_NAMES if self.taps else FLOW_NAMES

    @property
    def n_obs(self) -> int:
        return len(self.obs_names)


MODELS: dict[str, ModelSpec] = {
    s.name: s
    for s in (
        ModelSpec("affine-sym", "affine", True, True, "Affine Sym"),
        ModelSpec("affine", "affine", True, False, "Affine"),
        ModelSpec("affine-nows", "affine", False, False, "Affine w/o WS"),
        ModelSpec("unstructured", "unstructured", True, False, "Unstructured"),
        ModelSpec("unstructured-nows", "unstructured", False, False, "Unstructured w/o WS"),
    )
}
MODEL_NAMES = tuple(MODELS)


def model_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of ``name``; raises :class:`ConfigError` listing the names."""
    try:
        return MODELS[name]
    except KeyError:
        raise ConfigError(
            "model", f"unknown model {name!r}; the models are {', '.join(MODEL_NAMES)}"
        ) from None


@dataclass
class TrainConfig:
    """Hyperparameters of training, with the defaults ``tusk train`` uses.

    Attributes
    ----------
    width : hidden units per layer.
    depth : k, the number of weight layers; the first k-1 (hidden) layers are shared by the A and
        B heads of an affine model, the k-th is each head's own linear layer. The unstructured
        model has the same depth and width.
    lr : Adam learning rate; halved when the held-out loss stalls for ``patience // 4`` epochs.
    weight_decay : Adam weight decay (L2).
    batch_size : rows per Adam step.
    max_epochs, patience : stop after ``max_epochs`` or when the held-out loss has not improved
        for ``patience`` epochs; the best held-out state is kept.
    holdout_fraction : share of the training runs held out for early stopping (at least one run;
        a campaign with a single training run holds out its last contiguous block instead).
    max_rows : training rows are subsampled with one stride per campaign (every k-th row of each
        run) to at most about this many; neighbouring samples are near copies, so little is lost.
    sym_lambda : weight lambda of the symmetry loss (models with the prior only).
    sym_delta : Huber thresholds delta_i per wrench channel, in normalized units (see
        :mod:`tusk.learning.symmetry`); one number applies to all six channels.
    u0_deg : the control the unstructured models are linearized at by ``affine_terms`` (deg,
        in u order); default zero, the trim of tusk's conventions.
    threads : torch CPU threads during training. 1 by default: networks this small gain nothing
        from more (measured: 1.07 ms per Adam step of 256 rows with 1 or 2 threads), training is
        then deterministic on any machine, and several threads slow training many times over
        when other processes share the cores. None leaves torch's setting alone.
    scaling : the parameterization (:mod:`tusk.learning.scaling`): ``"dynamic-pressure"``
        (default) learns y / V_r^2 from speed-free observations, so the model carries the V^2
        growth of the loads to other speeds; ``"none"`` is the paper's dimensional y = A(o) +
        B(o) u.
    extra_inputs : run columns added to the observation after the taps (``tusk train --inputs
        +motor_rpm``: a channel the diagnosis found unused); every run must have them, and so
        must every run or frame the model is used on.
    """

    width: int = 64
    depth: int = 3
    lr: float = 3e-3
    weight_decay: float = 0.0
    batch_size: int = 256
    max_epochs: int = 200
    patience: int = 20
    holdout_fraction: float = 0.2
    max_rows: int = 40_000
    sym_lambda: float = 1.0
    sym_delta: tuple[float, ...] = (0.1,) * N_Y
    u0_deg: tuple[float, ...] = (0.0,) * N_U
    threads: int | None = 1
    scaling: str = DEFAULT_SCALING
    extra_inputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.extra_inputs, str):
            self.extra_inputs = (self.extra_inputs,)
        self.extra_inputs = tuple(self.extra_inputs)
        if isinstance(self.sym_delta, (int, float)):
            self.sym_delta = (float(self.sym_delta),) * N_Y
        self.sym_delta = tuple(float(d) for d in self.sym_delta)
        self.u0_deg = tuple(float(v) for v in self.u0_deg)
        self._check()

    def _check(self) -> None:
        positive_ints = ("width", "depth", "batch_size", "max_epochs", "patience", "max_rows")
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(name, f"must be a positive integer, got {value!r}")
        if self.depth < 2:
            raise ConfigError(
                "depth", f"must be at least 2 (one shared hidden layer), got {self.depth}"
            )
        if not (self.lr > 0 and np.isfinite(self.lr)):
            raise ConfigError("lr", f"must be a positive number, got {self.lr!r}")
        if not (0 < self.holdout_fraction < 1):
            raise ConfigError(
                "holdout_fraction", f"must be in (0, 1), got {self.holdout_fraction!r}"
            )
        if self.weight_decay < 0 or self.sym_lambda < 0:
            raise ConfigError("weight_decay/sym_lambda", "must not be negative")
        if len(self.sym_delta) != N_Y or min(self.sym_delta) <= 0:
            raise ConfigError(
                "sym_delta", f"needs {N_Y} positive thresholds, got {self.sym_delta}"
            )
        if len(self.u0_deg) != N_U or not np.all(np.isfinite(self.u0_deg)):
            raise ConfigError("u0_deg", f"needs {N_U} finite values, got {self.u0_deg}")
        check_scaling(self.scaling)
        for c in self.extra_inputs:
            if not isinstance(c, str) or not c or c in RESERVED_COLUMNS:
                raise ConfigError(
                    "extra_inputs",
                    f"{c!r} is not an extra input: name a run column other than the probe "
                    "ports, taps, controls, wrench and time (which the model has or predicts)",
                )
        if len(set(self.extra_inputs)) != len(self.extra_inputs):
            raise ConfigError("extra_inputs", f"a column is named twice: {self.extra_inputs}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(
                "threads", f"must be a positive integer or None, got {self.threads!r}"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> TrainConfig:
        """Build from a mapping; an unknown key raises :class:`ConfigError` naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                unknown[0], f"unknown training option; known: {', '.join(sorted(known))}"
            )
        return cls(**values)

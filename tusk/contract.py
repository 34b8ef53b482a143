"""The model contract: what every kind of wrench model offers, as ``typing.Protocol``s.

A wrench model maps an observation o (the calibrated flow of the two probes and, for the models
with wing taps, the tap pressures; :mod:`tusk.learning.observation`) and the controls u [deg] to
the wrench y [N, N m] in the control-affine form y = A(o) + B(o) u. Every model kind satisfies
the same protocol with the same meaning: the trained :class:`tusk.learning.WrenchModel`, the
tunnel's own law (:class:`tusk.tracking.TunnelOracle`, which needs no calibration) and the
augmented model of the residual loop. Code that takes a model types it with these protocols and
calls nothing else, so any kind can be flown, evaluated or allocated for.

- :class:`FlowCalibration`: a probe calibration, port pressures and density -> flow.
- :class:`FrameModel`: what the per-tick controller needs
  (:class:`tusk.controller.WrenchController`): one onboard frame -> o, the airspeed measured in
  it, and o -> (A, B).
- :class:`WrenchModelContract`: a whole model as a file holds it: batch observations of a run,
  the flow of the calibrated probes, prediction, and the file (``header``, ``save``);
  :func:`tusk.learning.load_model` returns whichever kind the file holds.

Shapes: N samples, ``n_obs`` observation entries (13 with taps, 6 without), 6 wrench channels
(:data:`tusk.runs.WRENCH`), 4 controls (:data:`tusk.runs.CONTROLS`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from .runs import Run


@runtime_checkable
class FlowCalibration(Protocol):
    """A probe calibration: what the observation needs from it."""

    def flow(self, pressures_pa: np.ndarray, rho_kgm3: np.ndarray) -> np.ndarray:
        """(N, 10) port pressures [Pa] in :data:`tusk.runs.PROBE_PORTS` order and (N,) density
        [kg/m^3] -> (N, 6) ``[V0_mps, alpha0_deg, beta0_deg, V1_mps, alpha1_deg, beta1_deg]``;
        NaN rows where the pressures are outside what it was calibrated for."""
        ...


@runtime_checkable
class FrameModel(Protocol):
    """What one control tick needs from a model: a frame -> o -> (A, B)."""

    name: str
    taps: bool  # whether o holds the wing taps
    affine: bool  # y is affine in u (affine_terms exact); else a linearization at u0

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float) -> np.ndarray:
        """One frame (probe pressures (10,) [Pa], taps (7,) [Pa], density [kg/m^3]) -> o
        (n_obs,). Never raises on a frame the calibration cannot reduce: its flow entries are
        NaN, which the allocator answers with its safe fallback command."""
        ...

    def affine_terms(self, o, u0=None) -> tuple[np.ndarray, np.ndarray]:
        """A (6,) [N, N m] and B (6, 4) [N/deg, N m/deg] for o (n_obs,); (N, 6) and (N, 6, 4)
        for a batch (N, n_obs); y = A + B u. ``u0`` [deg]: the linearization point of a model
        that is not affine in u (ignored by affine ones). NaN where o has no usable flow."""
        ...

    def airspeed_mps(self, o) -> float:
        """The airspeed [m/s] measured in o (for a calibrated model the mean of the two probes'
        V, :func:`measured_speed_mps`); NaN when o holds no valid flow."""
        ...


@runtime_checkable
class WrenchModelContract(FrameModel, Protocol):
    """A whole wrench model, as its file holds it."""

    n_obs: int
    obs_names: tuple[str, ...]

    def observation(self, run: Run, calibration=None, *, invalid: str = "raise") -> np.ndarray:
        """o of every sample of ``run`` (N, n_obs), with the model's own calibration unless one
        is given; ``invalid``: ``"raise"`` (a sample without flow raises
        :class:`tusk.errors.CalibrationError`) or ``"nan"`` (such rows are NaN)."""
        ...

    def flow(self, pressures_pa: np.ndarray, rho_kgm3: np.ndarray) -> np.ndarray:
        """The flow of the calibrated probes, as :meth:`FlowCalibration.flow` (N, 6); the
        measured airspeed the controller's weights rule uses is the mean of V0 and V1."""
        ...

    def predict(self, o, u) -> np.ndarray:
        """The wrench (N, 6) [N, N m] (or (6,)) at observations o and controls u [deg]."""
        ...

    def predict_run(self, run: Run) -> np.ndarray:
        """The wrench (N, 6) [N, N m] the model predicts along ``run`` (its observations and
        ``u_*_deg`` columns; a model with actuator dynamics applies them along the run)."""
        ...

    def header(self) -> dict:
        """The file header: at least ``model`` (the name), ``observation`` (the names of o),
        ``controls`` and ``wrench`` (the column names)."""
        ...

    def save(self, path: str | Path) -> Path:
        """Write the model to one file that :func:`tusk.learning.load_model` reads back."""
        ...


# the entries of o that hold the two probes' airspeed (o = [V0, alpha0, beta0, V1, ...])
SPEED_ENTRIES = (0, 3)


def measured_speed_mps(o) -> float:
    """The measured airspeed [m/s] of an observation: the mean of the two probes' V; NaN when
    the frame has no valid flow (the calibration gave NaN or the speed is not positive)."""
    try:
        v = 0.5 * (float(o[SPEED_ENTRIES[0]]) + float(o[SPEED_ENTRIES[1]]))
    except (IndexError, TypeError, ValueError):  # not an observation with flow (a bad frame)
        return math.nan
    return v if 0.0 < v < math.inf else math.nan  # NaN fails the comparison too

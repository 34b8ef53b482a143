"""What the diagnosis needs from a wrench model, and adapters to it.

Any object with

- ``observe(run) -> (N, n_o)``: the observation o of every sample of a run,
- ``predict(o, u) -> (N, 6)``: the wrench [N, N m] for observations o and controls u [deg],
- ``affine_terms(o) -> (A (N, 6), B (N, 6, 4))``: y = A + B u (exact or linearized),
- ``input_columns``: the run columns ``observe`` reads (the unused-channel family tests every
  other logged column),

is a :class:`BaseModel`. :func:`as_base_model` turns a ``tusk.learning`` model (which carries
its probe calibration) into one; :class:`~tusk.residuals.linear.LinearAffineModel` is one.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import DimensionError
from ..runs import CONTROLS, PROBE_PORTS, TAPS, WRENCH, Run


@runtime_checkable
class BaseModel(Protocol):
    """The protocol the diagnosis is written against (see the module docstring)."""

    input_columns: tuple[str, ...]

    def observe(self, run: Run) -> np.ndarray: ...

    def predict(self, o: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def affine_terms(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class FiniteFlow:
    """A probe calibration whose gaps are bridged: samples where ``calibration.flow`` gives no
    finite flow (a vortex across a probe, a port spread too small) are filled by linear
    interpolation in sample order, per column. ``bridged`` counts the samples filled by the
    last call. For diagnosing (and training on) recorded runs with a few such samples; a run
    with many of them needs a better calibration instead.
    """

    def __init__(self, calibration) -> None:
        self.calibration = calibration
        self.bridged = 0

    def flow(self, pressures_pa, rho_kgm3) -> np.ndarray:
        flow = np.array(self.calibration.flow(pressures_pa, rho_kgm3), dtype=float)
        bad = ~np.isfinite(flow)
        self.bridged = int(bad.any(axis=1).sum())
        if bad.all(axis=0).any():
            return flow  # a column with no finite value at all: leave it to the caller's check
        idx = np.arange(len(flow))
        for j in np.flatnonzero(bad.any(axis=0)):
            ok = ~bad[:, j]
            flow[~ok, j] = np.interp(idx[~ok], idx[ok], flow[ok, j])
        return flow

    def save(self, path):
        return self.calibration.save(path)


class LearnedModel:
    """A ``tusk.learning`` model seen through :class:`BaseModel`.

    Parameters
    ----------
    model : an object with ``predict(o, u)`` and ``affine_terms(o)`` (numpy, batch first) and a
        probe calibration (``model.calibration``).
    observe : optional override, ``run -> o``; by default ``tusk.learning.observation(run,
        model.calibration, taps=...)``.
    """

    def __init__(self, model, *, observe=None) -> None:
        self.model = model
        self._observe = observe
        spec = getattr(model, "spec", None)
        self.taps = bool(getattr(spec, "taps", True))
        # the columns o and u are made of (density enters only through the calibration)
        self.input_columns = (
            *PROBE_PORTS,
            *(TAPS if self.taps else ()),
            *getattr(model, "extra_inputs", ()),
            *CONTROLS,
        )
        self.name = getattr(spec, "name", type(model).__name__)
        self.bridged: dict[str, int] = {}

    # the wrench-model contract, passed through to the learned model
    spec = property(lambda self: getattr(self.model, "spec", None))
    n_obs = property(lambda self: self.model.n_obs)
    affine = property(lambda self: bool(getattr(self.model, "affine", True)))
    obs_names = property(lambda self: tuple(self.model.obs_names))
    extra_inputs = property(lambda self: tuple(getattr(self.model, "extra_inputs", ())))

    @property
    def calibration(self):
        return self.model.calibration

    @calibration.setter
    def calibration(self, value) -> None:
        self.model.calibration = value

    def observation(self, run: Run, calibration=None, *, invalid: str = "raise") -> np.ndarray:
        return self.model.observation(run, calibration, invalid=invalid)

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float, extra=None):
        if self.extra_inputs:
            return self.model.observation_frame(pressures_pa, taps_pa, rho_kgm3, extra=extra)
        return self.model.observation_frame(pressures_pa, taps_pa, rho_kgm3)

    def save(self, path):
        return self.model.save(path)

    def flow(self, pressures_pa, rho_kgm3) -> np.ndarray:
        return self.model.flow(pressures_pa, rho_kgm3)

    def airspeed_mps(self, o) -> float:
        return self.model.airspeed_mps(o)

    def header(self) -> dict:
        return self.model.header()

    def observe(self, run: Run) -> np.ndarray:
        """o of every sample; samples where the probe calibration gives no flow are bridged by
        interpolation (:class:`FiniteFlow`) and counted in ``bridged``."""
        if self._observe is not None:
            return np.asarray(self._observe(run), dtype=float)
        from ..learning import observation

        calibration = FiniteFlow(self.model.calibration)
        o = observation(
            run, calibration, taps=self.taps, extra=tuple(getattr(self.model, "extra_inputs", ()))
        )
        if calibration.bridged:
            self.bridged[run.name] = calibration.bridged
        return o

    @property
    def trained_on(self) -> tuple[str, ...]:
        """Names of the runs the model was trained on (from its file), if it says."""
        info = getattr(self.model, "info", {}) or {}
        training = info.get("training", {}) if isinstance(info, dict) else {}
        return tuple(training.get("runs_train", ())) + tuple(training.get("runs_holdout", ()))

    def predict(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(self.model.predict(o, u), dtype=float)

    def affine_terms(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.model.affine_terms(o)
        return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def as_base_model(model) -> BaseModel:
    """``model`` itself when it already has ``observe``; else a :class:`LearnedModel`."""
    if hasattr(model, "observe") and hasattr(model, "input_columns"):
        return model
    return LearnedModel(model)


def predict_run(
    model: BaseModel, run: Run, *, o: np.ndarray | None = None, u: np.ndarray | None = None
) -> np.ndarray:
    """The model's wrench for every sample of ``run`` (o and u from the run unless given; a
    model that predicts whole runs, the augmented model, from the run itself)."""
    if callable(getattr(model, "predict_run", None)):
        y = np.asarray(model.predict_run(run), dtype=float)
        return _checked(y, run)
    o = model.observe(run) if o is None else o
    u = run.matrix(CONTROLS) if u is None else u
    return _checked(np.asarray(model.predict(o, u), dtype=float), run)


def _checked(y: np.ndarray, run: Run) -> np.ndarray:
    if y.shape != (len(run), len(WRENCH)):
        raise DimensionError(
            f"model.predict returned shape {y.shape} for run '{run.name}', "
            f"expected ({len(run)}, {len(WRENCH)})"
        )
    return y


def control_matrix(model: BaseModel, o: np.ndarray, u: np.ndarray) -> np.ndarray:
    """B(o) of every sample, (N, 6, 4): from ``affine_terms`` (the linearization for models
    that are not affine)."""
    _, b = model.affine_terms(o)
    b = np.asarray(b, dtype=float)
    if b.shape != (len(o), len(WRENCH), len(CONTROLS)):
        raise DimensionError(
            f"model.affine_terms returned B of shape {b.shape}, expected "
            f"({len(o)}, {len(WRENCH)}, {len(CONTROLS)})"
        )
    return b

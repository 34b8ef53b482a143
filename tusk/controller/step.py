"""The per-tick sensing-to-control step shared by in-process tracking and the onboard loop.

One sensor frame (probe and tap pressures, air density) goes through the model's calibration to
the observation o, the model gives A(o), B(o), and the allocator turns the target wrench into a
command. :mod:`tusk.tracking` calls it with the virtual tunnel's samples, :mod:`tusk.io` with
frames from the serial link: the same code, so the two paths can be compared sample for sample.

A target is a :class:`WrenchTarget`: the desired wrench [N, N m] as a function of time, from a
table (a run's ``target_*`` columns) held piecewise constant between its samples.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from ..contract import FrameModel
from ..errors import DimensionError
from ..runs import TARGETS, TIME, Run


@dataclass
class WrenchTarget:
    """Desired wrench y_des(t): rows of ``y_des`` (n, 6) [N, N m] at times ``t_s`` (n,) [s].

    Between samples the previous row holds (zero-order hold, as a logged set-point would); before
    the first sample the first row, after the last the last row.
    """

    t_s: np.ndarray
    y_des: np.ndarray

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float)
        self.y_des = np.asarray(self.y_des, dtype=float)
        if self.y_des.ndim != 2 or self.y_des.shape != (len(self.t_s), 6):
            raise DimensionError(
                f"target: y_des must be (n, 6) with n = len(t_s) = {len(self.t_s)}, "
                f"got {self.y_des.shape}"
            )
        self._times = self.t_s.tolist()

    @classmethod
    def from_run(cls, run: Run) -> WrenchTarget:
        """The ``target_Fx_n .. target_Tz_nm`` columns of a run (raises naming what is missing)."""
        run.require([TIME, *TARGETS], "tracking target")
        return cls(run[TIME], run.matrix(TARGETS))

    @classmethod
    def constant(cls, y_des) -> WrenchTarget:
        return cls(np.zeros(1), np.asarray(y_des, dtype=float).reshape(1, 6))

    def at(self, t_s: float) -> np.ndarray:
        """y_des at time ``t_s`` [s], shape (6,)."""
        i = bisect.bisect_right(self._times, t_s) - 1  # a Python list: 1 us, not 5 (numpy)
        return self.y_des[min(max(i, 0), len(self._times) - 1)]


@dataclass
class ControlStep:
    """What one tick computed: the command and what led to it."""

    u_deg: np.ndarray  # (4,) command [deg]
    o: np.ndarray  # observation
    y_des: np.ndarray  # (6,) target [N, N m]
    y_pred: np.ndarray  # (6,) model wrench at the command: A + B u
    status: str  # allocation status ("optimal", "saturated", "fallback-...")
    saturated: bool  # a position or rate bound was active: the target was out of reach


class Reweight:
    """The coefficients rule's W at the airspeed measured each tick: W(V) = W(1 m/s) / V^2.

    W scales with 1 / q and q with V^2 (:mod:`tusk.tracking.weights`), so one vector and a
    division give the rule's W at any speed exactly. A speed below ``min_speed_mps`` weighs as
    at it; a tick without a valid airspeed (NaN: the probes give no flow) keeps the last W (the
    allocator then falls back on the NaN observation anyway).
    """

    def __init__(self, w_unit: np.ndarray, *, speed_mps: float, min_speed_mps: float) -> None:
        self.w_unit = np.asarray(w_unit, dtype=float)
        self.w2_unit = self.w_unit * self.w_unit  # W'W at 1 m/s: the allocator takes squares
        self.min_speed_mps = float(min_speed_mps)
        self.speed_mps = float(speed_mps)  # the speed the current W is for

    def weights(self, speed_mps: float) -> np.ndarray:
        """W (6,) at ``speed_mps`` [m/s] (clamped below at ``min_speed_mps``)."""
        v = max(float(speed_mps), self.min_speed_mps)
        return self.w_unit / (v * v)

    def __call__(self, allocator, speed_mps: float) -> None:
        if speed_mps == speed_mps:  # not NaN: re-weight, else keep the last W
            v = max(speed_mps, self.min_speed_mps)
            if v != self.speed_mps:
                v2 = v * v
                allocator.set_squared_weights(self.w2_unit / (v2 * v2))
                self.speed_mps = v


class LinearizedAtPrevious:
    """A model that is not control-affine, linearized at the allocator's previous command.

    Forwards the frame contract (:class:`tusk.contract.FrameModel`) and answers
    ``affine_terms(o)`` with the model's linearization at ``allocator.u_prev`` (a successive
    linearization; the set-up's ``linearize = "previous"``).
    """

    affine = True

    def __init__(self, model: FrameModel) -> None:
        self.model = model
        self.name = model.name
        self.taps = model.taps
        self.allocator = None

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        return self.model.observation_frame(pressures_pa, taps_pa, rho_kgm3)

    def airspeed_mps(self, o) -> float:
        return self.model.airspeed_mps(o)

    def affine_terms(self, o, u0=None):
        return self.model.affine_terms(o, self.allocator.u_prev if u0 is None else u0)


@dataclass
class WrenchController:
    """Frame -> observation -> (A, B) -> allocated command, every tick.

    Parameters
    ----------
    model : any model kind of the contract (:class:`tusk.contract.FrameModel`: a
        :class:`tusk.learning.WrenchModel`, the tunnel oracle, an augmented model).
    allocator : the allocator (:class:`tusk.allocation.Allocator` or the MPC allocator; it
        keeps the previous command and never raises; its solution says whether bounds were
        active or the command is a fallback).
    target : the desired wrench over time (None: set later, as the onboard loop does).
    reweight : the weights rule at the measured airspeed (:class:`Reweight`; None: fixed W),
        applied before each allocation with ``model.airspeed_mps(o)``.

    Build one from a :class:`~tusk.controller.setup.ControllerSetup` with
    :meth:`ControllerSetup.controller`: tracking and the onboard loop both do.
    """

    model: FrameModel
    allocator: object
    target: WrenchTarget | None
    reweight: Reweight | None = None
    _statuses: dict = field(default_factory=dict, repr=False)

    def step(self, t_s: float, pressures_pa, taps_pa, rho_kgm3: float, dt_s: float) -> ControlStep:
        """One tick at time ``t_s`` [s] with a control period ``dt_s`` [s]; never raises.

        A frame the calibration cannot reduce (a non-finite observation) reaches the allocator as
        a NaN observation, which answers with its safe fallback command.
        """
        try:
            o = np.asarray(
                self.model.observation_frame(pressures_pa, taps_pa, rho_kgm3), dtype=float
            )
        except Exception:  # noqa: BLE001 - a bad frame must not stop the loop; the allocator falls back
            o = np.full(1, np.nan)
        if self.reweight is not None:
            try:
                speed = float(self.model.airspeed_mps(o))
            except Exception:  # noqa: BLE001 - no airspeed: keep the last weights
                speed = float("nan")
            self.reweight(self.allocator, speed)
        y_des = self.target.at(t_s)
        sol = self.allocator.step(o, y_des, dt_s)
        status = sol.status.value
        self._statuses[status] = self._statuses.get(status, 0) + 1
        return ControlStep(sol.u, o, y_des, sol.wrench, status, sol.saturated)

    @property
    def status_counts(self) -> dict[str, int]:
        """How many ticks ended with each allocation status."""
        return dict(self._statuses)

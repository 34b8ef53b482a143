"""The per-tick sensing-to-control step shared by in-process tracking and the onboard loop.

One sensor frame (probe and tap pressures, air density) goes through the model's calibration to
the observation o, the model gives A(o), B(o), and the allocator turns the target wrench into a
command. :mod:`tusk.tracking` calls it with the virtual tunnel's samples, :mod:`tusk.io` with
frames from the serial link: the same code, so the two paths can be compared sample for sample.

A target is a :class:`WrenchTarget`: the desired wrench [N, N m] as a function of time, from a
table (a run's ``target_*`` columns) held piecewise constant between its samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .contract import FrameModel
from .errors import DimensionError
from .runs import TARGETS, TIME, Run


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
        i = int(np.searchsorted(self.t_s, t_s, side="right")) - 1
        return self.y_des[min(max(i, 0), len(self.t_s) - 1)]


@dataclass
class ControlStep:
    """What one tick computed: the command and what led to it."""

    u_deg: np.ndarray  # (4,) command [deg]
    o: np.ndarray  # observation
    y_des: np.ndarray  # (6,) target [N, N m]
    y_pred: np.ndarray  # (6,) model wrench at the command: A + B u
    status: str  # allocation status ("optimal", "saturated", "fallback-...")
    saturated: bool  # a position or rate bound was active: the target was out of reach


@dataclass
class WrenchController:
    """Frame -> observation -> (A, B) -> allocated command, every tick.

    Parameters
    ----------
    model : any model kind of the contract (:class:`tusk.contract.FrameModel`: a
        :class:`tusk.learning.WrenchModel`, the tunnel oracle, an augmented model).
    allocator : a :class:`tusk.allocation.Allocator` (it keeps the previous command and never
        raises; its solution says whether bounds were active or the command is a fallback).
    target : the desired wrench over time.
    """

    model: FrameModel
    allocator: object
    target: WrenchTarget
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
        y_des = self.target.at(t_s)
        sol = self.allocator.step(o, y_des, dt_s)
        status = sol.status.value
        self._statuses[status] = self._statuses.get(status, 0) + 1
        return ControlStep(sol.u, o, y_des, sol.wrench, status, sol.saturated)

    @property
    def status_counts(self) -> dict[str, int]:
        """How many ticks ended with each allocation status."""
        return dict(self._statuses)

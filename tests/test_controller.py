"""The per-tick step shared by tracking and the onboard loop: targets, statuses, no raising."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import Allocator
from tusk.controller import WrenchController, WrenchTarget
from tusk.errors import DimensionError, RunFormatError
from tusk.runs import TARGETS, TIME, Run

B = np.vstack([np.eye(4), np.zeros((2, 4))])  # u moves Fx..Tx one to one [N/deg]


class Plant:
    """A model with A = 0 and a fixed B; the observation is the frame's first pressure."""

    def __init__(self):
        self.frames = 0

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        self.frames += 1
        return np.array([pressures_pa[0], rho_kgm3])

    def affine_terms(self, o):
        return np.zeros(6), B


def test_target_holds_each_row_until_the_next():
    t = WrenchTarget([1.0, 2.0, 3.0], np.arange(18.0).reshape(3, 6))
    assert t.at(0.5)[0] == 0.0  # before the first sample: the first row
    assert t.at(1.0)[0] == 0.0 and t.at(1.99)[0] == 0.0
    assert t.at(2.0)[0] == 6.0 and t.at(2.5)[0] == 6.0
    assert t.at(99.0)[0] == 12.0  # after the last: the last row
    assert WrenchTarget.constant(np.ones(6)).at(-5.0).tolist() == [1.0] * 6


def test_target_from_run_and_its_errors():
    run = Run(
        {TIME: np.array([0.0, 1.0]), **{c: np.array([i, i + 1.0]) for i, c in enumerate(TARGETS)}}
    )
    t = WrenchTarget.from_run(run)
    assert t.at(1.0).tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    with pytest.raises(RunFormatError, match="target_Fz_n"):
        WrenchTarget.from_run(Run({TIME: np.zeros(2), "target_Fx_n": np.zeros(2)}))
    with pytest.raises(DimensionError, match=r"\(n, 6\)"):
        WrenchTarget([0.0, 1.0], np.zeros((2, 5)))


def test_step_allocates_the_target_and_counts_statuses():
    plant = Plant()
    alloc = Allocator(plant, limits={"lb": -25, "ub": 25, "rate": 150}, l0=1e-9, l1=1e-9)
    target = WrenchTarget([0.0, 1.0], [[1.0, 0.5, 0.0, 0.0, 0.0, 0.0], [9, 9, 9, 9, 0, 0]])
    ctrl = WrenchController(plant, alloc, target)
    step = ctrl.step(0.5, np.ones(10), np.zeros(7), 1.2, 0.01)
    np.testing.assert_allclose(step.u_deg, [1.0, 0.5, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(step.y_pred, step.y_des, atol=1e-6)
    assert step.status == "optimal" and not step.saturated
    assert step.o.tolist() == [1.0, 1.2]
    step = ctrl.step(1.5, np.ones(10), np.zeros(7), 1.2, 0.01)  # 9 deg away: 1.5 per tick
    assert step.saturated and step.status == "saturated"
    np.testing.assert_allclose(step.u_deg, [2.5, 2.0, 1.5, 1.5], atol=1e-9)
    assert ctrl.status_counts == {"optimal": 1, "saturated": 1}
    assert plant.frames == 2


def test_a_bad_frame_gives_the_safe_command_and_never_raises():
    class Broken(Plant):
        def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
            raise ValueError("blocked port")

    alloc = Allocator(Broken(), limits={"lb": -25, "ub": 25, "rate": 150})
    alloc.u_prev = [3.0, 0.0, 0.0, 0.0]
    ctrl = WrenchController(alloc.model, alloc, WrenchTarget.constant(np.zeros(6)))
    step = ctrl.step(0.0, np.ones(10), np.zeros(7), 1.2, 0.01)
    assert step.status == "fallback-nan" and not step.saturated
    np.testing.assert_array_equal(step.u_deg, [3.0, 0.0, 0.0, 0.0])  # held
    assert ctrl.status_counts == {"fallback-nan": 1}

"""Allocation under hostile data: overflowing model output falls back without a solve, a
per-solve time budget makes a late answer the fallback, pinned variables never reach a generic
solver, and the onboard pipeline counts non-finite model output as events."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tusk.allocation import Allocator, available_backends
from tusk.allocation.backends import make_backend
from tusk.allocation.pinned import reduce_pinned
from tusk.allocation.problem import AllocationQP, rate_box
from tusk.allocation.solve import MAX_QP_MAGNITUDE, run_backend, unusable_data
from tusk.errors import AllocationError
from tusk.io import protocol as P

LIMITS = {"lb": -25.0, "ub": 25.0, "rate": 150.0}
BACKENDS = available_backends()
GENERIC = [b for b in BACKENDS if b.startswith(("qpsolvers:", "casadi", "osqp"))]


def terms(seed: int, scale: float = 1.0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=6), rng.normal(size=(6, 4)) * scale, rng.normal(size=6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scale", [1e155, 1e60, np.inf])
def test_overflowing_model_terms_fall_back_without_reaching_the_solver(backend, scale, capfd):
    alloc = Allocator(None, backend=backend, limits=LIMITS, n_controls=4)
    alloc.u_prev = [1.0, -2.0, 3.0, 0.5]
    capfd.readouterr()  # a solver's banner at set-up (qpOASES prints its licence) is not it
    A, B, y = terms(0, scale)
    sol = alloc.step_terms(A, B, y, 0.0025)
    assert sol.status.value in ("fallback-nan", "fallback-input")
    assert np.allclose(sol.u, [1.0, -2.0, 3.0, 0.5])  # the safe command: hold, clamped
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # no matrices, no numpy overflow warning


def test_the_data_check_passes_physical_problems_and_names_the_magnitude():
    alloc = Allocator(None, limits=LIMITS, n_controls=4)
    A, B, y = terms(1)
    assert alloc.step_terms(A, B, y, 0.01).status.value in ("optimal", "saturated")
    qp = AllocationQP(H=np.eye(4) * 1e101, f=np.zeros(4), lo=-np.ones(4), hi=np.ones(4))
    status, why = unusable_data(qp)
    assert status.value == "fallback-input" and f"{MAX_QP_MAGNITUDE:g}" in why


@pytest.mark.parametrize("where", ["H", "f"])
def test_a_nan_in_either_term_of_the_qp_is_unusable(where):
    # the NaN in f comes second: Python's max(finite, nan) would have returned the finite one
    H, f = np.eye(4), np.ones(4)
    (H if where == "H" else f)[1] = np.nan
    qp = AllocationQP(H=H, f=f, lo=-np.ones(4), hi=np.ones(4))
    assert unusable_data(qp)[0].value == "fallback-nan"


class Slow:
    """A backend that answers right but late."""

    name = "slow"

    def __init__(self, inner, delay_s):
        self.inner, self.delay_s = inner, delay_s

    def solve(self, qp):
        time.sleep(self.delay_s)
        return self.inner.solve(qp)

    def reset(self):
        self.inner.reset()


def test_an_answer_over_the_time_budget_becomes_the_fallback():
    box = make_backend("box", 4)
    qp = AllocationQP(
        H=np.eye(4), f=np.ones(4), lo=-np.ones(4) * 0.5, hi=np.ones(4), u_prev=np.zeros(4)
    )
    late = run_backend(Slow(box, 0.02), qp, budget_s=0.005)
    assert late.status.value == "fallback-solver" and "over budget" in late.info
    assert np.allclose(late.u, 0.0)
    on_time = run_backend(Slow(box, 0.0), qp, budget_s=5.0)
    assert on_time.status.value in ("optimal", "saturated")
    assert run_backend(Slow(box, 0.02), qp).status.value in ("optimal", "saturated")  # no budget


def test_the_allocator_takes_a_time_budget_and_checks_it():
    alloc = Allocator(None, limits=LIMITS, n_controls=4, time_budget_s=1.0)
    assert alloc.time_budget_s == 1.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(AllocationError, match="time_budget_s"):
            Allocator(None, limits=LIMITS, n_controls=4, time_budget_s=bad)


def pinned_problems(n_problems: int = 60, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(n_problems):
        M = rng.normal(size=(6, 4))
        H = M.T @ M + 0.1 * np.eye(4)
        u_prev = rng.uniform(-30, 30, size=4)
        step = np.where(rng.random(4) < 0.5, 0.0, 1.0)  # half the actuators may not move
        lo, hi, rec = rate_box(u_prev, -25 * np.ones(4), 25 * np.ones(4), step)
        yield AllocationQP(
            H=H, f=rng.normal(size=4) * 5, lo=lo, hi=hi, u_prev=u_prev, recovering=rec
        )


@pytest.mark.parametrize("backend", [b for b in GENERIC if b.startswith("qpsolvers:")])
def test_pinned_variables_are_substituted_for_qpsolvers_backends(backend):
    box = make_backend("box", 4)
    solver = make_backend(backend, 4)
    pinned_any = 0
    for qp in pinned_problems():
        pinned_any += reduce_pinned(qp) is not None
        ref = run_backend(box, qp)
        sol = run_backend(solver, qp)
        assert not sol.failed, sol.info
        assert np.abs(sol.u - ref.u).max() < 1e-5
    assert pinned_any >= 30


def test_the_reduced_problem_has_the_same_solution():
    box = make_backend("box", 4)
    for qp in pinned_problems(20, seed=3):
        reduced = reduce_pinned(qp)
        if reduced is None or reduced.qp is None:
            continue
        sub = run_backend(make_backend("box", reduced.qp.n), reduced.qp)
        assert np.allclose(reduced.expand(sub.u), run_backend(box, qp).u, atol=1e-9)


# -- onboard: non-finite model output ------------------------------------------------------------
class Overflowing:
    """A frame model whose terms overflow on every ``bad``-th observation."""

    n_obs = 13

    def __init__(self, bad_every: int):
        self.calls, self.bad_every = 0, bad_every

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
        return np.ones(13)

    def affine_terms(self, o, u0=None):
        self.calls += 1
        B = np.vstack([np.eye(4), np.zeros((2, 4))])
        if self.bad_every and self.calls % self.bad_every == 0:
            B = np.where(B != 0, np.inf, 0.0)
        return np.zeros(6), B


def live_frame(seq: int) -> P.Sensor:
    return P.Sensor(seq, seq * 2500, (100.0,) * 10, (0.0,) * 7, (0.0,) * 4, 0, int(P.Status.ARMED))


def test_non_finite_model_output_onboard_is_counted_and_an_event():
    from tusk.controller import WrenchController, WrenchTarget
    from tusk.io.host.pipeline import OnboardCompute

    model = Overflowing(bad_every=0)
    alloc = Allocator(model, limits=LIMITS, n_controls=4)
    controller = WrenchController(model, alloc, WrenchTarget.constant([1.0, 1.0, 1.0, 1.0, 0, 0]))
    compute = OnboardCompute(controller, rate_hz=400.0, rho_kgm3=1.2)
    for seq in range(1, 21):
        u_good, _ = compute(live_frame(seq))
    assert compute.nonfinite_ticks == 0 and compute.drain_events() == []
    model.bad_every = 1
    held = []
    for seq in range(21, 31):
        u, extras = compute(live_frame(seq))
        held.append(np.asarray(u))
        assert extras["alloc_status"] >= 0 and all(np.isfinite(list(extras.values())))
    assert compute.nonfinite_ticks == 10
    events = compute.drain_events()
    assert [k for k, _ in events] == ["model_nonfinite"]  # one event for the spell
    assert all(np.allclose(h, u_good) for h in held)  # the safe command: the last one held
    model.bad_every = 0
    compute(live_frame(31))
    assert [k for k, _ in compute.drain_events()] == ["model_finite"]

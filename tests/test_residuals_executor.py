"""The diagnosis's null tests on the executor (issue 18): the grid points of every family's
shift test run as tasks, and the diagnosis is the same, null draw for null draw, in this
process, on a pool of 1 or 2 workers and on a local Ray."""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from tusk.executor import make_executor
from tusk.residuals import LinearAffineModel, Settings, diagnose

from .independent_plant import effect, simulate_campaign

# a shift-tested grid each (delay, servo models, tubing-lag cutoffs on the nuisance-free
# features) and the periodic family's peak test, which stays in the driver
FAMILIES = ("measurement-delay", "actuator-dynamics", "sensor-dynamics", "periodic")
SETTINGS = Settings(max_effects=2, n_null=160, families=FAMILIES)


@pytest.fixture(scope="module")
def lagged():
    camp = simulate_campaign(effect("actuator-dynamics", 1.0, seed=4), seed=4, duration_s=10.0)
    return LinearAffineModel().fit(camp.by_role("training")), camp.by_role("validation")


@pytest.fixture(scope="module")
def in_process(lagged):
    return diagnose(*lagged, settings=SETTINGS)


def _same(a, b) -> None:
    """The same verdict, effects and estimates, and every finding's statistics and null
    draws equal to the bit."""
    assert a.verdict == b.verdict
    assert [e.family for e in a.effects] == [e.family for e in b.effects]
    assert len(a.steps) == len(b.steps)
    for step_a, step_b in zip(a.steps, b.steps, strict=True):
        assert list(step_a) == list(step_b)
        for name, f in step_a.items():
            g = step_b[name]
            assert (f.share, f.p_value, f.p_channel) == (g.share, g.p_value, g.p_channel), name
            assert repr(f.parameters) == repr(g.parameters), name
            np.testing.assert_array_equal(f.null, g.null, err_msg=name)
            np.testing.assert_array_equal(f.share_per_channel, g.share_per_channel)


@pytest.mark.parametrize("workers", [1, 2])
def test_the_null_tests_on_a_pool_give_the_same_diagnosis(lagged, in_process, workers):
    assert in_process.verdict == "actuator-dynamics"
    with make_executor("local", workers=workers) as pool:
        on_pool = diagnose(*lagged, settings=SETTINGS, executor=pool)
    _same(in_process, on_pool)


@pytest.mark.slow  # a local Ray starts in 5-20 s
@pytest.mark.ray
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason="ray is not installed (pip install 'tusk-control[ray]')",
)
def test_the_null_tests_on_ray_give_the_same_diagnosis(lagged, in_process, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local Ray, never a cluster
    assert "RAY_ADDRESS" not in os.environ
    with make_executor("ray", workers=2) as ray_pool:
        on_ray = diagnose(*lagged, settings=SETTINGS, executor=ray_pool)
    _same(in_process, on_ray)

"""The servo model, the lag-aware command, the linear fallback model, the augmented model."""

from __future__ import annotations

import numpy as np
import pytest

from tusk import runs
from tusk.errors import ModelFileError, NotFittedError
from tusk.residuals import (
    LagAwareCommander,
    LinearAffineModel,
    ServoModel,
    lag_aware_commands,
    load_augmented,
    servo_response,
)
from tusk.residuals.augmented import AugmentedModel
from tusk.residuals.base import FiniteFlow
from tusk.residuals.models import load_base_model

from .conftest import make_run

T = np.arange(300) / 100.0


def step(at_s=1.0, size=20.0):
    return np.where(T >= at_s, size, 0.0)[:, None]


def test_delay_shifts_the_response():
    out = servo_response(ServoModel(delay_s=0.05), T, step())
    assert out[104, 0] == 0.0 and out[105, 0] == 20.0


def test_lag_reaches_63_percent_after_one_time_constant():
    out = servo_response(ServoModel(lag_s=0.1), T, step())  # responds from the step's sample on
    assert out[109, 0] == pytest.approx(20 * (1 - np.exp(-1)), rel=1e-9)


def test_rate_limit_bounds_the_speed():
    out = servo_response(ServoModel(rate_dps=100.0), T, step())
    assert np.max(np.diff(out[:, 0])) == pytest.approx(1.0)  # 100 deg/s * 0.01 s
    assert out[-1, 0] == pytest.approx(20.0)


def test_backlash_holds_the_surface_at_a_reversal():
    u = np.concatenate([np.linspace(0, 10, 100), np.linspace(10, 9, 100), np.full(100, 9.0)])
    out = servo_response(ServoModel(backlash_deg=2.0), T, u[:, None])
    assert out[99, 0] == pytest.approx(9.0)  # trails the rising input by half the play
    assert np.ptp(out[100:200, 0]) < 1e-12  # the 1 deg reversal is inside the 2 deg play


def test_lag_aware_commands_undo_a_lag_and_delay():
    act = ServoModel(delay_s=0.02, lag_s=0.05)
    want = 10 * np.sin(2 * np.pi * 0.5 * T)[:, None]
    applied = servo_response(act, T, lag_aware_commands(T, want, act))
    naive = servo_response(act, T, want)
    inner = slice(20, 280)
    assert np.sqrt(np.mean((applied - want)[inner] ** 2)) < 0.1 * np.sqrt(
        np.mean((naive - want)[inner] ** 2)
    )


def test_lag_aware_commander_tracks_better_than_the_plain_command():
    act = ServoModel(lag_s=0.06)
    want = 10 * np.sign(np.sin(2 * np.pi * 0.7 * T))[:, None]
    want[:10] = 0.0  # start at rest, as the servo model does
    cmd = LagAwareCommander(act, 0.01, gain_limit=6.0, n_controls=1)
    cmd.reset([0.0])
    lead = np.array([cmd.step(w) for w in np.vstack([want[1:], want[-1:]])])
    err_lead = servo_response(act, T, lead) - want
    err_plain = servo_response(act, T, want) - want
    assert np.sqrt(np.mean(err_lead**2)) < 0.6 * np.sqrt(np.mean(err_plain**2))


def test_actuator_model_round_trips_through_its_dict():
    act = ServoModel(0.02, 0.03, np.inf, 1.0)
    assert act.to_dict()["rate_dps"] is None
    assert ServoModel.from_dict(act.to_dict()) == act


def affine_runs(n_runs=3, seed=0):
    """Runs whose wrench is exactly affine in u with A, B linear in the pressures."""
    rng = np.random.default_rng(99)  # one plant for every call
    wa = rng.normal(size=(18, 6))
    wb = rng.normal(size=(4, 18, 6)) * 0.1
    out = []
    for i in range(n_runs):
        run = make_run(400, seed=seed + i)
        p = run.matrix(runs.PROBE_PORTS + runs.TAPS)
        phi = np.hstack([np.ones((400, 1)), p])
        y = phi @ wa + sum((phi @ wb[j]) * run[c][:, None] for j, c in enumerate(runs.CONTROLS))
        out.append(run.with_columns(**dict(zip(runs.WRENCH, y.T, strict=True))))
    return out


def test_linear_model_recovers_an_affine_plant_and_its_affine_terms(tmp_path):
    train = affine_runs()
    model = LinearAffineModel(ridge=1e-12).fit(train)
    test = affine_runs(1, seed=9)[0]
    o, u = model.observe(test), test.matrix(runs.CONTROLS)
    np.testing.assert_allclose(model.predict(o, u), test.matrix(runs.WRENCH), atol=1e-6)
    a, b = model.affine_terms(o)
    np.testing.assert_allclose(
        a + np.einsum("ncj,nj->nc", b, u), model.predict(o, u), rtol=1e-10, atol=1e-10
    )
    back = load_base_model(model.save(tmp_path / "lin.safetensors"))
    np.testing.assert_array_equal(back.predict(o, u), model.predict(o, u))
    assert back.trained_on == model.trained_on


def test_unfitted_linear_model_raises():
    with pytest.raises(NotFittedError, match="fit"):
        LinearAffineModel().predict(np.zeros((2, 17)), np.zeros((2, 4)))


def test_load_base_model_rejects_a_missing_or_foreign_file(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        load_base_model(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="junk"):
        load_base_model(tmp_path / "junk.safetensors")


def test_finite_flow_bridges_gaps_by_interpolation():
    class Holes:
        def flow(self, p, rho):
            out = np.tile(np.arange(len(p), dtype=float)[:, None], (1, 6))
            out[3:5, 0] = np.nan
            return out

    f = FiniteFlow(Holes())
    out = f.flow(np.zeros((8, 10)), np.ones(8))
    np.testing.assert_allclose(out[:, 0], np.arange(8.0))
    assert f.bridged == 2


def test_augmented_model_file_round_trip(tmp_path):
    train = affine_runs()
    base = LinearAffineModel().fit(train)
    base_path = base.save(tmp_path / "base.safetensors")
    act = ServoModel(0.01, 0.02).to_dict()
    aug = AugmentedModel(
        base,
        [
            {
                "family": "actuator-dynamics",
                "term": {"actuator": act},
                "coef": np.full((6, 1), 0.9),
                "shared": False,
            }
        ],
        np.ones(6),
        0.02,
        [{"family": "drift", "term": {"order": 3}}],
        base_path=str(base_path),
    )
    back = load_augmented(aug.save(tmp_path / "aug.safetensors"))
    run = train[0]
    np.testing.assert_allclose(back.predict_run(run), aug.predict_run(run))
    assert back.servo == ServoModel(0.01, 0.02, source="diagnosis")
    assert back.wrench_shift_s == 0.02 and back.per_run == aug.per_run
    assert not np.allclose(
        back.predict_run(run), base.predict(base.observe(run), run.matrix(runs.CONTROLS))
    )

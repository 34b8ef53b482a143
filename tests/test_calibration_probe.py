"""ProbeCalibrator: estimator contract, accuracy on a sphere probe, fast path, save/load."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.calibration import ProbeCalibrator, load_calibration, neural
from tusk.calibration.sphere import sphere_pressures_pa
from tusk.errors import CalibrationError, DimensionError, ModelFileError, NotFittedError
from tusk.persist import save_arrays

QUICK_NN = {"max_steps": 8, "width": 8}  # contract tests: the procedure, not its accuracy


def sphere_points(n, *, seed, noise_pa=0.0, max_deg=12.0, q_range=(60.0, 100.0)):
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(-max_deg, max_deg, n)
    beta = rng.uniform(-max_deg, max_deg, n)
    q = rng.uniform(*q_range, n)
    p = sphere_pressures_pa(alpha, beta, q, cp_offsets=[0.0, 0.01, -0.01, 0.015, 0.0])
    return p + rng.normal(0.0, noise_pa, p.shape), alpha, beta, q


@pytest.fixture(scope="module")
def fitted_nn():
    p, a, b, q = sphere_points(200, seed=1)
    return ProbeCalibrator("nn", **QUICK_NN).fit(p, a, b, q, seed=3)


def test_init_stores_hyperparameters_only_and_predict_needs_fit():
    cal = ProbeCalibrator("polynomial", degree=4)
    assert not [k for k in vars(cal) if k.endswith("_")]
    assert cal.get_params()["degree"] == 4
    with pytest.raises(NotFittedError, match="not fitted yet"):
        cal.predict(np.ones((1, 5)))
    with pytest.raises(NotFittedError):
        cal.save("never.safetensors")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "spline"}, "config 'method': 'spline'; use one of"),
        ({"inputs": "cs"}, "config 'inputs': 'cs'; use one of"),
        ({"method": "polynomial", "degree": 0}, "config 'degree': 0; give 1..10"),
        ({"width": 0}, "config 'width': 0; give a positive integer"),
    ],
)
def test_bad_hyperparameters_raise_config_error_naming_the_key(kwargs, match):
    from tusk.errors import ConfigError

    p, a, b, q = sphere_points(40, seed=0)
    with pytest.raises(ConfigError, match=match):
        ProbeCalibrator(**kwargs).fit(p, a, b, q)


def test_unknown_keyword_is_rejected():
    with pytest.raises(TypeError):
        ProbeCalibrator("nn", widht=16)


def test_bad_fit_data_is_named():
    p, a, b, q = sphere_points(40, seed=0)
    with pytest.raises(DimensionError, match="beta_deg has 39 values"):
        ProbeCalibrator("polynomial").fit(p, a, b[:-1], q)
    q_bad = q.copy()
    q_bad[3] = np.nan
    with pytest.raises(CalibrationError, match="q_pa has 1 non-finite"):
        ProbeCalibrator("polynomial").fit(p, a, b, q_bad)


def test_polynomial_recovers_a_noise_free_sphere_probe():
    p, a, b, q = sphere_points(400, seed=2)
    pt, at, bt, qt = sphere_points(100, seed=5, max_deg=11.0)
    cal = ProbeCalibrator("polynomial", degree=6).fit(p, a, b, q)
    est = cal.predict(pt)
    assert np.sqrt(np.mean((est.alpha_deg - at) ** 2)) < 0.01
    assert np.sqrt(np.mean((est.beta_deg - bt) ** 2)) < 0.01
    assert np.sqrt(np.mean(((est.q_pa - qt) / qt) ** 2)) < 1e-4
    assert cal.degree_ == {"alpha_deg": 6, "beta_deg": 6, "ct": 6}


def test_polynomial_degree_is_chosen_by_cross_validation():
    p, a, b, q = sphere_points(300, seed=2, noise_pa=0.3)
    cal = ProbeCalibrator("polynomial", degrees=(2, 3, 4)).fit(p, a, b, q, seed=1)
    for name, scores in cal.cv_rmse_.items():
        assert set(scores) == {2, 3, 4}
        assert cal.degree_[name] == min(scores, key=scores.get)


@pytest.mark.slow
def test_nn_calibrates_a_noisy_sphere_probe_as_well_as_the_polynomial():
    p, a, b, q = sphere_points(490, seed=4, noise_pa=0.05)
    pt, at, bt, qt = sphere_points(95, seed=6, noise_pa=0.05, max_deg=11.0)
    results = {}
    for method in ("nn", "polynomial"):
        est = ProbeCalibrator(method).fit(p, a, b, q, seed=0).predict(pt)
        results[method] = (
            np.sqrt(np.mean((est.alpha_deg - at) ** 2)),
            np.sqrt(np.mean((est.beta_deg - bt) ** 2)),
            np.sqrt(np.mean(((est.q_pa - qt) / qt) ** 2)),
        )
    nn, poly = results["nn"], results["polynomial"]
    assert nn[0] < 0.05 and nn[1] < 0.05 and nn[2] < 2e-3
    # same noise, same points: the neural calibration is within 30 % of the baseline or better
    assert all(n <= 1.3 * pl for n, pl in zip(nn, poly, strict=True)), results


def test_nn_fit_is_deterministic_for_a_seed(fitted_nn):
    p, a, b, q = sphere_points(200, seed=1)
    again = ProbeCalibrator("nn", **QUICK_NN).fit(p, a, b, q, seed=3)
    other = ProbeCalibrator("nn", **QUICK_NN).fit(p, a, b, q, seed=4)
    pt = sphere_points(20, seed=9)[0]
    np.testing.assert_array_equal(again.predict(pt).alpha_deg, fitted_nn.predict(pt).alpha_deg)
    assert not np.array_equal(other.predict(pt).alpha_deg, fitted_nn.predict(pt).alpha_deg)


def test_numpy_path_equals_torch(fitted_nn):
    torch = pytest.importorskip("torch")
    pt = sphere_points(50, seed=9)[0]
    from tusk.calibration.nn_design import nn_design, skip_terms

    design = nn_design(pt, fitted_nn.inputs, min_dp_pa=fitted_nn.min_dp_pa, on_low_dp="raise")
    phi, offset = skip_terms(design, fitted_nn.skip_degree_, fitted_nn.inputs)
    xn = (design.x - fitted_nn.x_mean_) / fitted_nn.x_std_
    phi, offset = phi / fitted_nn.y_std_, (offset - fitted_nn.y_mean_) / fitted_nn.y_std_
    tparams = {k: torch.as_tensor(v) for k, v in fitted_nn.params_.items()}
    with torch.no_grad():
        ref = neural.torch_forward(
            torch, tparams, *map(torch.as_tensor, (xn, phi, offset))
        ).numpy()
    fast = neural.forward(fitted_nn.params_, xn, phi, offset)
    np.testing.assert_allclose(fast, ref, rtol=1e-6, atol=1e-12)
    # the single-sample path gives the batch result
    est = fitted_nn.predict(pt)
    for i in range(5):
        q, a, b = fitted_nn.predict_one(pt[i])
        np.testing.assert_allclose(
            [q, a, b], [est.q_pa[i], est.alpha_deg[i], est.beta_deg[i]], rtol=1e-12
        )


@pytest.mark.parametrize("method", ["nn", "polynomial"])
def test_save_load_reproduces_predictions_exactly(tmp_path, fitted_nn, method):
    p, a, b, q = sphere_points(200, seed=1)
    cal = fitted_nn if method == "nn" else ProbeCalibrator("polynomial").fit(p, a, b, q)
    path = cal.save(tmp_path / f"{method}.safetensors")
    back = load_calibration(path)
    assert isinstance(back, ProbeCalibrator) and back.get_params() == cal.get_params()
    pt = sphere_points(30, seed=11)[0]
    e1, e2 = cal.predict(pt), back.predict(pt)
    for name in ("alpha_deg", "beta_deg", "q_pa"):
        np.testing.assert_array_equal(getattr(e2, name), getattr(e1, name))
    assert back.predict_one(pt[0]) == cal.predict_one(pt[0])


def test_load_rejects_foreign_files(tmp_path):
    path = save_arrays(tmp_path / "m.safetensors", {"w": np.zeros(2)}, {}, kind="wrench_model")
    with pytest.raises(ModelFileError, match="not a calibration"):
        load_calibration(path)
    (tmp_path / "junk.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ModelFileError, match="not a tusk calibration file"):
        load_calibration(tmp_path / "junk.safetensors")


def test_low_dp_in_predict_raises_or_flags(fitted_nn):
    p = sphere_points(3, seed=9)[0]
    p[1] = 0.2  # tunnel off: all ports read the same
    with pytest.raises(CalibrationError, match="rows 1"):
        fitted_nn.predict(p)
    est = fitted_nn.predict(p, on_low_dp="nan")
    assert est.valid.tolist() == [True, False, True]
    assert (
        np.isnan([est.alpha_deg[1], est.q_pa[1]]).all()
        and np.isfinite(est.alpha_deg[[0, 2]]).all()
    )
    assert np.isnan(fitted_nn.predict_one(p[1])).all()
    assert np.isnan(est.speed_mps(1.2)[1]) and np.isfinite(est.speed_mps(1.2)[0])


@pytest.mark.parametrize("method", ["nn", "polynomial"])
def test_out_of_range_samples_are_clipped_or_flagged(fitted_nn, method):
    p, a, b, q = sphere_points(200, seed=1)
    clip = fitted_nn if method == "nn" else ProbeCalibrator("polynomial").fit(p, a, b, q)
    far = sphere_pressures_pa([0.0, 20.0, 35.0], [0.0, 25.0, -30.0], 80.0)  # fit: |angles| < 12
    est = clip.predict(far)
    assert est.in_range.tolist() == [True, False, False]
    # clipped: bounded estimates near the edge of the calibrated range, never a runaway
    assert np.all(np.abs(est.alpha_deg[1:]) < 20.0) and np.all(np.abs(est.beta_deg[1:]) < 20.0)
    for i in range(3):
        np.testing.assert_allclose(
            clip.predict_one(far[i]), [est.q_pa[i], est.alpha_deg[i], est.beta_deg[i]], rtol=1e-9
        )
    flag = ProbeCalibrator(**{**clip.get_params(), "out_of_range": "nan"})
    flag.__dict__.update({k: v for k, v in vars(clip).items() if k.endswith("_")})
    nan = flag.predict(far)
    assert np.isfinite(nan.alpha_deg[0]) and np.isnan(nan.alpha_deg[1:]).all()
    assert np.isnan(flag.predict_one(far[2])).all()

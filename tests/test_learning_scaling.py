"""The dynamic-pressure scaling: the transform, its guard, the homogeneity it gives A and B,
persistence (old files are dimensional), training equivalence with the scaled arrays, and speed
extrapolation on the synthetic campaign."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from tusk.errors import ConfigError, ModelFileError
from tusk.learning import (
    SCALINGS,
    TrainConfig,
    b_analysis,
    campaign_arrays,
    evaluate,
    fit,
    fit_arrays,
    load_model,
    scale_observation,
)
from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign

torch = pytest.importorskip("torch")
from .test_learning_models import inputs, random_model  # noqa: E402

CAL = LinearProbeCalibration()
NAMES = ("affine-sym", "unstructured", "affine-nows", "unstructured-nows")


def reference(o: np.ndarray):
    """The transform written out as the lead's experiment does: V_r = max(V0, V1)."""
    vr = np.maximum(o[:, 0], o[:, 3])
    out = o.copy()
    out[:, 0] /= vr
    out[:, 3] /= vr
    out[:, 6:] /= (vr**2)[:, None]
    return out, vr**2


def test_scaled_observation_is_speed_free_and_numpy_equals_torch():
    model = random_model("affine")
    o, _ = inputs(model, n=40)
    o_s, q = scale_observation(o)
    expected, q_ref = reference(o)
    np.testing.assert_array_equal(o_s, expected)
    np.testing.assert_array_equal(q, q_ref)
    assert np.all(np.max(o_s[:, [0, 3]], axis=1) == 1.0)  # the faster probe is the reference
    ot_s, qt = scale_observation(torch.tensor(o))
    np.testing.assert_array_equal(ot_s.numpy(), o_s)
    np.testing.assert_array_equal(qt.numpy(), q)
    o6_s, q6 = scale_observation(o[:, :6])  # without taps
    np.testing.assert_array_equal(o6_s, o_s[:, :6])
    np.testing.assert_array_equal(q6, q)


@pytest.mark.parametrize("name", NAMES)
def test_terms_are_homogeneous_of_degree_two_in_speed(name):
    # o' = (k V0, a0, b0, k V1, a1, b1, k^2 ps) is the same flow at k times the speed: every
    # load, and so A and B, grows by k^2; the B balance and the relative symmetry residual
    # (the prior's meaning) do not change.
    model = random_model(name, scaling="dynamic-pressure")
    o, u = inputs(model, n=30)
    k = 1.4
    o2 = o.copy()
    o2[:, [0, 3]] *= k
    o2[:, 6:] *= k**2
    for a, b in zip(model.affine_terms(o2), model.affine_terms(o), strict=True):
        np.testing.assert_allclose(a, k**2 * b, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.predict(o2, u), k**2 * model.predict(o, u), rtol=1e-10)
    b1, b2 = b_analysis(model, o), b_analysis(model, o2)
    assert b2["ratio_fz"] == pytest.approx(b1["ratio_fz"], rel=1e-10)
    np.testing.assert_allclose(b2["symmetry_residual"], k**2 * np.array(b1["symmetry_residual"]))
    np.testing.assert_allclose(b2["symmetry_residual_rel"], b1["symmetry_residual_rel"])


@pytest.mark.parametrize("name", NAMES)
def test_no_reference_speed_gives_nan_without_warnings(name):
    model = random_model(name, scaling="dynamic-pressure")
    o, u = inputs(model, n=6)
    o[0, [0, 3]] = 0.0  # no flow
    o[1, [0, 3]] = -1.0
    o[2, 3] = np.nan  # one probe without an estimate
    o[3, 0] = np.nan
    o[4, 0] = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        A, B = model.affine_terms(o)
        y = model.predict(o, u)
        singles = [model.affine_terms(o[i]) for i in range(6)]
        with torch.no_grad():
            yt = model.to_torch(torch.float64)(torch.tensor(o), torch.tensor(u)).numpy()
    for i in range(5):
        assert np.isnan(A[i]).all() and np.isnan(B[i]).all() and np.isnan(y[i]).all()
        assert np.isnan(singles[i][0]).all() and np.isnan(singles[i][1]).all()
        assert np.isnan(yt[i]).all()
    assert np.isfinite(A[5]).all() and np.isfinite(singles[5][1]).all()
    np.testing.assert_allclose(singles[5][0], A[5], rtol=1e-12)


@pytest.mark.parametrize("scaling", SCALINGS)
def test_save_load_keeps_the_scaling(scaling, tmp_path):
    from tusk.persist import load_arrays

    model = random_model("unstructured", scaling=scaling, u0=(1.0, 0.0, -1.0, 2.0))
    path = model.save(tmp_path / "m.safetensors")
    _, header = load_arrays(path, kind="tusk.wrench-model")
    assert header["scaling"] == scaling and header["format_version"] == 2
    loaded = load_model(path)
    assert loaded.scaling == scaling
    o, u = inputs(model)
    np.testing.assert_array_equal(loaded.predict(o, u), model.predict(o, u))
    for a, b in zip(loaded.affine_terms(o), model.affine_terms(o), strict=True):
        np.testing.assert_array_equal(a, b)


def _rewrite(path, out, **changes):
    """The model file at ``path`` with its header changed (None removes a key)."""
    from tusk.persist import load_arrays, save_arrays

    arrays, header = load_arrays(path, kind="tusk.wrench-model")
    header = {k: v for k, v in header.items() if k not in ("kind", "conventions", "tusk_version")}
    for k, v in changes.items():
        if v is None:
            header.pop(k)
        else:
            header[k] = v
    return save_arrays(out, arrays, header, kind="tusk.wrench-model")


def test_files_from_before_the_option_are_dimensional(tmp_path):
    model = random_model("affine-sym", scaling="none")
    path = model.save(tmp_path / "m.safetensors")
    old = _rewrite(path, tmp_path / "old.safetensors", scaling=None, format_version=1)
    loaded = load_model(old)
    assert loaded.scaling == "none"
    o, u = inputs(model)
    np.testing.assert_array_equal(loaded.predict(o, u), model.predict(o, u))
    bad = _rewrite(path, tmp_path / "bad.safetensors", scaling="q")
    with pytest.raises(ModelFileError, match="unknown scaling 'q'"):
        load_model(bad)
    with pytest.raises(ConfigError, match="scaling"):
        TrainConfig(scaling="dynamic")


def test_dimensional_model_computes_the_plain_network():
    # "none" is the paper's y = A(o) + B(o) u: the network on normalized o, nothing else.
    model = random_model("affine", scaling="none")
    o, u = inputs(model)
    net = model.to_torch(torch.float64)
    n = model.norm
    with torch.no_grad():
        A_n, B_n = net.terms_normalized(torch.tensor((o - n["o_mean"]) / n["o_scale"]))
    A = n["y_mean"] + n["y_scale"] * A_n.numpy()
    B = B_n.numpy() * n["y_scale"][:, None] / n["u_scale"][None, :]
    np.testing.assert_allclose(model.affine_terms(o)[0], A, rtol=1e-12)
    np.testing.assert_allclose(model.affine_terms(o)[1], B, rtol=1e-12)


@pytest.fixture(scope="module")
def small_campaign():
    return synthetic_campaign(seed=5, n_training=4, duration_s=6.0, rate_hz=25.0)


@pytest.mark.parametrize("name", ["affine-sym", "unstructured"])
def test_training_is_the_dimensional_training_on_scaled_arrays(small_campaign, name):
    # The default equals the experiment that motivated it: train the dimensional model on
    # (o~, y / V_r^2) and predict V_r^2 model(o~, u).
    runs = campaign_arrays(small_campaign, CAL, role="training", taps=True, purpose="test")
    cfg = TrainConfig(width=8, max_epochs=4, patience=4)
    scaled = fit_arrays(runs, name, config=cfg, seed=1, quiet=True)
    tilde = []
    for r in runs:
        o_s, q = reference(r.o)
        tilde.append(dataclasses.replace(r, o=o_s, y=r.y / q[:, None]))
    plain = fit_arrays(
        tilde, name, config=dataclasses.replace(cfg, scaling="none"), seed=1, quiet=True
    )
    assert scaled.scaling == "dynamic-pressure" and plain.scaling == "none"
    for k, v in plain.weights.items():
        np.testing.assert_array_equal(scaled.weights[k], v)
    val = campaign_arrays(small_campaign, CAL, role="validation", taps=True, purpose="test")
    o, u = val[-1].o, val[-1].u  # 14 m/s
    o_s, q = reference(o)
    np.testing.assert_allclose(
        scaled.predict(o, u), q[:, None] * plain.predict(o_s, u), rtol=1e-12, atol=1e-12
    )


@pytest.mark.parametrize("name", ["affine-sym", "unstructured"])
def test_scaled_model_extrapolates_in_speed_where_the_dimensional_one_cannot(name):
    # The synthetic plant's wrench and taps are proportional to q at fixed attitude, gust and
    # deflections, and every training run is at 10 m/s. The scaled model meets nothing new at
    # 7 or 14 m/s, so its error may grow no faster than the loads, by (14/10)^2 = 1.96 (half
    # again as slack). The dimensional model cannot learn the V^2 law from one speed: it misses
    # the loads' growth there, errors several times the scaled model's.
    camp = synthetic_campaign(seed=11, n_training=6, duration_s=20.0, rate_hz=25.0)
    rmse = {}
    for scaling in SCALINGS:
        cfg = TrainConfig(width=32, max_epochs=60, patience=15, scaling=scaling)
        model = fit(camp, name, calibration=CAL, seed=0, config=cfg, quiet=True)
        rmse[scaling] = {v: g["rmse"] for v, g in evaluate(model, camp)["per_speed"].items()}
    q_ratio = (14 / 10) ** 2
    scaled, plain = rmse["dynamic-pressure"], rmse["none"]
    assert scaled["14"] < 1.5 * q_ratio * scaled["10"]
    assert scaled["7"] < 1.5 * scaled["10"]
    assert scaled["14"] < plain["14"] / 3
    assert scaled["7"] < plain["7"] / 3

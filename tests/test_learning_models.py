"""Wrench networks, their affine terms, and the numpy fast path against torch, for both
parameterizations (dynamic-pressure scaling and the dimensional "none")."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.errors import DimensionError
from tusk.learning import MODEL_NAMES, SCALINGS, WrenchModel, model_spec

torch = pytest.importorskip("torch")
from tusk.learning.nets import build_net, weights  # noqa: E402

AFFINE = [n for n in MODEL_NAMES if model_spec(n).structure == "affine"]
UNSTRUCTURED = [n for n in MODEL_NAMES if model_spec(n).structure == "unstructured"]


def random_model(
    name: str,
    *,
    seed: int = 0,
    width: int = 16,
    depth: int = 3,
    u0=(0.0,) * 4,
    scaling: str = "none",
) -> WrenchModel:
    """An untrained model with random weights and a non-trivial normalization."""
    spec = model_spec(name)
    torch.manual_seed(seed)
    net = build_net(spec.structure, spec.n_obs, width=width, depth=depth)
    rng = np.random.default_rng(seed)
    n = spec.n_obs
    norm = {
        "o_mean": rng.normal(size=n) * 5,
        "o_scale": rng.uniform(0.5, 3.0, n),
        "u_scale": rng.uniform(2.0, 8.0, 4),
        "y_mean": rng.normal(size=6),
        "y_scale": rng.uniform(0.1, 5.0, 6),
    }
    return WrenchModel(
        spec, weights(net), norm, width=width, depth=depth, u0_deg=u0, scaling=scaling
    )


def inputs(model: WrenchModel, n: int = 32, seed: int = 1):
    """Physical observations (probe speeds 6-15 m/s, taps of the order of q) and controls."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(6.0, 15.0, n)
    v1 = v0 * (1 + 0.05 * rng.normal(size=n))  # either probe may be the faster
    angles = rng.normal(0.0, 5.0, size=(n, 4))
    taps = 0.6 * v0[:, None] ** 2 * rng.normal(0.0, 0.5, size=(n, 7))
    o = np.column_stack([v0, angles[:, :2], v1, angles[:, 2:], taps])[:, : model.n_obs]
    u = rng.uniform(-15, 15, size=(n, 4))
    return o, u


def assert_close_rel(actual, expected, rel=1e-5):
    """Equal within ``rel`` of the array's largest magnitude (float32 reference)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = max(float(np.abs(expected).max()), 1e-12)
    assert np.abs(actual - expected).max() <= rel * scale


@pytest.mark.parametrize("scaling", SCALINGS)
@pytest.mark.parametrize("name", AFFINE)
def test_affine_terms_reproduce_predict_exactly(name, scaling):
    model = random_model(name, scaling=scaling)
    o, u = inputs(model)
    A, B = model.affine_terms(o)
    np.testing.assert_array_equal(model.predict(o, u), A + np.einsum("nij,nj->ni", B, u))
    net = model.to_torch(torch.float64)
    ot, ut = torch.tensor(o), torch.tensor(u)
    At, Bt = net.affine_terms(ot)
    y = net(ot, ut)
    torch.testing.assert_close(y, At + torch.einsum("nij,nj->ni", Bt, ut), rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("scaling", SCALINGS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_numpy_path_matches_torch(name, scaling):
    model = random_model(name, u0=(1.0, -2.0, 0.5, 3.0), scaling=scaling)
    o, u = inputs(model, n=50)
    net = model.to_torch()  # float32, as trained
    ot, ut = torch.tensor(o, dtype=torch.float32), torch.tensor(u, dtype=torch.float32)
    At, Bt = net.affine_terms(ot, torch.tensor(model.u0_deg, dtype=torch.float32))
    A, B = model.affine_terms(o)
    assert_close_rel(A, At.numpy())
    assert_close_rel(B, Bt.numpy())
    with torch.no_grad():
        assert_close_rel(model.predict(o, u), net(ot, ut).numpy())
    # a single sample gives the batch's row
    A1, B1 = model.affine_terms(o[3])
    assert A1.shape == (6,) and B1.shape == (6, 4)
    np.testing.assert_allclose(A1, A[3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B1, B[3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        model.predict(o[3], u[3]), model.predict(o, u)[3], rtol=1e-12, atol=1e-12
    )


@pytest.mark.parametrize("name", AFFINE)
def test_single_sample_result_is_not_overwritten_by_next_call(name):
    model = random_model(name, scaling="dynamic-pressure")
    o, _ = inputs(model, n=2)
    A0, B0 = model.affine_terms(o[0])
    A0c, B0c = A0.copy(), B0.copy()
    model.affine_terms(o[1])
    np.testing.assert_array_equal(A0, A0c)
    np.testing.assert_array_equal(B0, B0c)


@pytest.mark.parametrize("scaling", SCALINGS)
@pytest.mark.parametrize("name", UNSTRUCTURED)
def test_unstructured_linearization_matches_finite_differences(name, scaling):
    u0 = np.array([2.0, -1.0, 4.0, 0.5])
    model = random_model(name, u0=u0, scaling=scaling)
    o, _ = inputs(model, n=8)
    A, B = model.affine_terms(o)
    h = 1e-5
    U0 = np.tile(u0, (len(o), 1))
    fd = np.stack(
        [
            (model.predict(o, U0 + h * e) - model.predict(o, U0 - h * e)) / (2 * h)
            for e in np.eye(4)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(B, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(
        A + np.einsum("nij,j->ni", B, u0), model.predict(o, U0), rtol=1e-12, atol=1e-10
    )
    # torch autograd (float64) against the same finite differences
    net = model.to_torch(torch.float64)
    _, Bt = net.affine_terms(torch.tensor(o), torch.tensor(u0))
    np.testing.assert_allclose(Bt.numpy(), fd, rtol=1e-6, atol=1e-8)
    # another linearization point, per call
    A2, B2 = model.affine_terms(o, u0=np.zeros(4))
    np.testing.assert_allclose(A2, model.predict(o, np.zeros((len(o), 4))), rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("scaling", SCALINGS)
@pytest.mark.parametrize("name", ["affine-sym", "unstructured"])
def test_gradcheck_forward_float64(name, scaling):
    model = random_model(name, width=8, scaling=scaling)
    net = model.to_torch(torch.float64)
    o, u = inputs(model, n=3)
    ot = torch.tensor(o, requires_grad=True)
    ut = torch.tensor(u, requires_grad=True)
    assert torch.autograd.gradcheck(net, (ot, ut))


@pytest.mark.parametrize("scaling", SCALINGS)
def test_gradcheck_unstructured_B_wrt_observation(scaling):
    model = random_model("unstructured-nows", width=8, scaling=scaling)
    net = model.to_torch(torch.float64)
    o, _ = inputs(model, n=2)
    ot = torch.tensor(o, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: net.affine_terms(x, create_graph=True)[1], (ot,))


@pytest.mark.parametrize("name", ["affine-nows", "unstructured-nows"])
def test_model_without_taps_accepts_full_observation(name):
    model = random_model(name, scaling="dynamic-pressure")
    o6, u = inputs(model, n=5)
    o13 = np.hstack([o6, np.full((5, 7), 123.0)])
    np.testing.assert_array_equal(model.predict(o13, u), model.predict(o6, u))
    np.testing.assert_array_equal(model.affine_terms(o13)[1], model.affine_terms(o6)[1])


def test_wrong_shapes_raise_dimension_error():
    model = random_model("affine")
    o, u = inputs(model, n=4)
    with pytest.raises(DimensionError, match=r"\(N, 13\)"):
        model.affine_terms(o[:, :6])
    with pytest.raises(DimensionError, match="u must have shape"):
        model.predict(o, u[:3])
    with pytest.raises(DimensionError, match="u must have shape"):
        model.predict(o, u[:, :3])

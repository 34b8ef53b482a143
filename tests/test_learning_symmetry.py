"""The symmetry loss and residual of tusk.learning.symmetry."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.learning.specs import SIGN
from tusk.learning.symmetry import huber, symmetry_loss, symmetry_residual

torch = pytest.importorskip("torch")


def _mirrored_B(rng: np.random.Generator, n: int) -> np.ndarray:
    """B whose flaperon columns are exact mirrors: B[:, ra] = -s * B[:, la]."""
    B = rng.normal(size=(n, 6, 4))
    B[:, :, 1] = -SIGN * B[:, :, 0]
    return B


def test_loss_matches_hand_computed_value():
    # One sample; r = B[:, 0] + s * B[:, 1] set by hand to (0.05, -0.3, 0, 2.0, -0.1, 0.1).
    B = np.zeros((1, 6, 4))
    B[0, :, 0] = [0.05, 0.0, 1.0, 1.5, -0.1, 0.3]
    B[0, :, 1] = [0.0, 0.3, -1.0, -0.5, 0.0, 0.2]
    delta = [0.1, 0.1, 0.1, 0.5, 0.2, 0.1]
    # r = (0.05, -0.3, 0.0, 2.0, -0.1, 0.1)
    # Huber: 0.5*0.05^2 = 0.00125; 0.1*(0.3-0.05) = 0.025; 0; 0.5*(2.0-0.25) = 0.875;
    #        0.5*0.1^2 = 0.005 (|r| <= 0.2); 0.5*0.1^2 = 0.005 (|r| = delta)
    expected = 2.5 * (0.00125 + 0.025 + 0.0 + 0.875 + 0.005 + 0.005)
    got = symmetry_loss(torch.tensor(B), delta, 2.5)
    assert float(got) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(
        symmetry_residual(B)[0], [0.05, -0.3, 0.0, 2.0, -0.1, 0.1], atol=1e-15
    )


def test_loss_is_batch_mean_of_per_sample_sums():
    rng = np.random.default_rng(3)
    B = rng.normal(size=(7, 6, 4))
    delta = np.full(6, 0.4)
    per_sample = huber(symmetry_residual(B), delta).sum(axis=1)
    assert float(symmetry_loss(torch.tensor(B), delta, 0.7)) == pytest.approx(
        0.7 * per_sample.mean()
    )


def test_loss_and_residual_vanish_for_mirrored_B():
    B = _mirrored_B(np.random.default_rng(0), 5)
    assert float(symmetry_loss(torch.tensor(B), [0.1] * 6, 10.0)) == 0.0
    np.testing.assert_array_equal(symmetry_residual(B), 0.0)


def test_only_flaperon_columns_matter():
    rng = np.random.default_rng(1)
    B = _mirrored_B(rng, 4)
    B[:, :, 2:] = rng.normal(size=(4, 6, 2)) * 100  # elevator and rudder columns are free
    assert float(symmetry_loss(torch.tensor(B), [0.1] * 6, 1.0)) == 0.0


def test_sign_convention_of_a_roll_pair():
    # A pure roll pair: both flaperons give the same positive Tx and opposite Fz: symmetric.
    B = np.zeros((1, 6, 4))
    B[0, 2, :2] = [-0.2, 0.2]  # Fz: left TE down adds lift (-z), right TE up removes it
    B[0, 3, :2] = [0.05, 0.05]  # Tx: both roll right wing down
    np.testing.assert_allclose(symmetry_residual(B), 0.0, atol=1e-15)


def test_gradcheck_float64():
    rng = np.random.default_rng(2)
    # keep |r| away from delta, where the Huber function's second derivative jumps
    B = torch.tensor(rng.normal(size=(3, 6, 4)), dtype=torch.float64, requires_grad=True)
    delta = torch.tensor([0.05, 0.1, 3.0, 3.0, 0.2, 0.07], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda b: symmetry_loss(b, delta, 1.3), (B,))


def test_gradient_of_huber_is_capped_at_delta():
    B = torch.zeros((1, 6, 4), dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        B[0, 2, 0] = 5.0  # r_Fz = 5, far beyond delta
    symmetry_loss(B, [0.1] * 6, 1.0).backward()
    assert float(B.grad[0, 2, 0]) == pytest.approx(0.1)
    assert float(B.grad[0, 2, 1]) == pytest.approx(0.1 * SIGN[2])

"""The soft left/right symmetry prior on the flaperon columns of B.

For a mirror-symmetric airframe, tusk's sign conventions make the left flaperon's column of B
the mirror of the right one's:

.. math::

    r = B_{:,la} + s \\odot B_{:,ra} = 0, \\qquad s = (1, -1, 1, -1, 1, -1),

and the paper adds, per sample, the penalty

.. math::

    L_{sym} = \\lambda \\sum_{i=1}^{6} H_{\\delta_i}(r_i), \\qquad
    H_\\delta(r) = \\begin{cases} r^2 / 2 & |r| \\le \\delta \\\\
                                  \\delta (|r| - \\delta / 2) & |r| > \\delta \\end{cases}

averaged over the batch. The Huber form keeps a real asymmetry (the gust generator disturbs only
the right wing) from being forced to zero: past delta the pull is constant.

**Units.** The loss acts on B in the network's normalized units,
``B_n[i, j] = B[i, j] * u_scale[j] / y_scale[i]``: each wrench channel divided by its standard
deviation in the training data, each control multiplied by its scale. The two flaperons share
one scale (:func:`tusk.learning.train` pools them), so ``r_n = 0`` exactly when the physical
``r = 0``; and the row scaling makes the six channels commensurate (N and N m become "standard
deviations of the channel per flaperon scale"), so one delta and one lambda mean the same on
every channel. In physical units, lambda and delta would weigh Fz in N against Tx in N m, and
their right values would change with the airframe's size and the tunnel speed.
"""

from __future__ import annotations

import numpy as np

from .specs import FLAPERONS, SIGN

LA, RA = FLAPERONS


def symmetry_residual(B: np.ndarray) -> np.ndarray:
    """r = B[..., :, la] + s * B[..., :, ra] for B of shape (..., 6, 4): shape (..., 6)."""
    B = np.asarray(B, dtype=float)
    return B[..., :, LA] + SIGN * B[..., :, RA]


def huber(r: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Huber function H_delta(r), elementwise (numpy), for checks and reports."""
    a = np.abs(r)
    return np.where(a <= delta, 0.5 * r * r, delta * (a - 0.5 * delta))


def symmetry_loss(B, delta, lam: float):
    """L_sym of a batch of B (torch, differentiable).

    Parameters
    ----------
    B : (N, 6, 4) tensor, in the units the thresholds are given in (normalized in training).
    delta : (6,) thresholds delta_i (sequence or tensor), positive.
    lam : weight lambda.

    Returns
    -------
    A scalar tensor: lambda times the batch mean of sum_i H_delta_i(r_i).
    """
    import torch

    sign = torch.as_tensor(SIGN, dtype=B.dtype, device=B.device)
    delta = torch.as_tensor(delta, dtype=B.dtype, device=B.device)
    r = B[:, :, LA] + sign * B[:, :, RA]
    a = r.abs()
    h = torch.where(a <= delta, 0.5 * r * r, delta * (a - 0.5 * delta))
    return lam * h.sum(dim=1).mean()

"""Dynamic-pressure scaling: the parameterization that lets a wrench model generalize over speed.

Aerodynamic loads scale with the dynamic pressure q = rho V^2 / 2: at fixed attitude and
deflections the wrench grows with V^2, and so do the wing taps' pressures. A model trained at one
tunnel speed cannot learn that from its data (V only varies by the tunnel's turbulence there), so
a network in dimensional units extrapolates blindly to another speed. With the scaling
``"dynamic-pressure"`` (the default) the network sees and predicts speed-free quantities:

.. math::

    V_r = \\max(V_0, V_1), \\quad
    \\tilde o = [V_0 / V_r, \\alpha_0, \\beta_0, V_1 / V_r, \\alpha_1, \\beta_1,
                 p_{s0} / V_r^2, \\dots, p_{s6} / V_r^2], \\quad
    y = V_r^2 \\, \\tilde F(\\tilde o, u).

The reference speed is the larger probe airspeed: a wake or the blockage of the rig only slows a
probe down, so the faster probe is nearer the freestream. Density is left out (tunnel air is
within a few percent of constant; ``V_r^2`` is ``2 q / rho``), so a constant factor rho / 2 is
absorbed by the network.

The control-affine structure is kept exactly: ``A(o) = V_r^2 A~(o~)``, ``B(o) = V_r^2 B~(o~)``
are functions of o, and the symmetry residual ``B_la + s B_ra`` scales by the same positive
factor, so the prior means the same. ``"none"`` is the paper's literal, dimensional
parameterization y = A(o) + B(o) u (model files written before the option mean it).

An observation without a usable reference speed (V_r not finite or not positive: no flow
estimate) gives NaN outputs, never inf or an exception: the onboard allocator falls back on NaN.
"""

from __future__ import annotations

import numpy as np

from .specs import DEFAULT_SCALING, N_FLOW, SCALINGS, check_scaling

__all__ = ["DEFAULT_SCALING", "SCALINGS", "check_scaling", "scale_data", "scale_observation"]

V0_COL, V1_COL = 0, 3  # probe airspeeds in o


def _ops(a):
    """maximum, isfinite, where, concatenate of numpy or torch, by the type of ``a``."""
    if isinstance(a, np.ndarray):
        return np.maximum, np.isfinite, np.where, np.concatenate
    import torch

    return torch.maximum, torch.isfinite, torch.where, torch.cat


def scale_observation(o):
    """(o~, V_r^2) of observations o (..., n_obs), numpy array or torch tensor.

    ``V_r^2`` [m^2/s^2] has o's leading shape and is NaN where V_r is not finite or not positive
    (so are the V columns of o~ there). Works for o with or without the tap columns.
    """
    maximum, isfinite, where, concatenate = _ops(o)
    vr = maximum(o[..., V0_COL], o[..., V1_COL])
    vr = where(isfinite(vr) & (vr > 0), vr, float("nan"))
    q = vr * vr
    parts = [
        o[..., V0_COL : V0_COL + 1] / vr[..., None],
        o[..., V0_COL + 1 : V1_COL],
        o[..., V1_COL : V1_COL + 1] / vr[..., None],
        o[..., V1_COL + 1 : N_FLOW],
        o[..., N_FLOW:] / q[..., None],
    ]
    return concatenate(parts, -1), q


def scale_data(o: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Training arrays in the scaled parameterization: (o~, y / V_r^2, V_r^2)."""
    o_s, q = scale_observation(np.asarray(o, dtype=float))
    return o_s, np.asarray(y, dtype=float) / q[:, None], q

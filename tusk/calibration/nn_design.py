"""Inputs and classical skip terms of the neural calibrator, all computed from the Cp features.

The network sees x = (Cp_1..Cp_5) or, with ``inputs="cp+cs"``, also the static coefficient
C_s = p_max / dp. Each output of f(x) -> (Cd, alpha, beta) is an MLP plus a *skip term*: the
Treaster-Yocum polynomial written in the Cp features (exact algebra, see
:func:`~tusk.calibration.features.treaster_yocum_from_cp`), with trainable coefficients that
start at their least-squares values. The MLP starts near zero, so training starts from the
classical reduction and early stopping keeps only the corrections that help on held-out points:

- alpha, beta: sum_k w_k m_k(C_alpha, C_beta), m_k the monomials up to the skip degree;
- Cd with ``cp+cs``: (C_s - Cp_1) - E sum_k w_k m_k, i.e. q = p_1 - C_t D with C_t a polynomial
  (E = D / dp); with ``cp``: E sum_k w_k m_k, i.e. q = (q / D) D.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError
from .features import ProbeFeatures, probe_features, treaster_yocum_from_cp
from .polynomial import monomials, n_terms

OUTPUTS = ("cd", "alpha_deg", "beta_deg")
INPUTS = ("cp+cs", "cp")
POLY_SCALE = 3.0  # C_alpha, C_beta reach about +-3 at 20 deg; scaled to about +-1 for conditioning


@dataclass
class NnDesign:
    """Per-sample quantities of the neural calibrator (NaN where not ``valid``)."""

    x: np.ndarray  # (N, n_in) inputs before normalization
    u: np.ndarray  # (N,) C_alpha / POLY_SCALE
    v: np.ndarray  # (N,) C_beta / POLY_SCALE
    e: np.ndarray  # (N,) E = D / dp
    feats: ProbeFeatures
    valid: np.ndarray


def nn_design(pressures_pa, inputs: str, *, min_dp_pa: float, on_low_dp: str) -> NnDesign:
    """Inputs and Treaster-Yocum quantities of (N, 5) port pressures [Pa]."""
    feats = probe_features(pressures_pa, min_dp_pa=min_dp_pa, on_low_dp=on_low_dp)
    c_alpha, c_beta, e = treaster_yocum_from_cp(feats.cp)
    valid = feats.valid & np.isfinite(e) & (e * feats.dp_pa >= min_dp_pa)
    if on_low_dp == "raise" and not valid.all():
        rows = np.flatnonzero(~valid)
        raise CalibrationError(
            f"centre minus outer mean D = p_1 - pbar is below {min_dp_pa:g} Pa in {len(rows)} of "
            f"{len(valid)} samples (rows {', '.join(map(str, rows[:5]))}): the flow is outside "
            "the "
            "probe's range or a port is blocked; pass on_low_dp='nan' to get NaN for them"
        )
    x = feats.cp
    if inputs == "cp+cs":
        with np.errstate(invalid="ignore", divide="ignore"):
            x = np.column_stack([x, feats.p_max_pa / np.where(feats.valid, feats.dp_pa, np.nan)])
    nan = np.where(valid, 1.0, np.nan)
    return NnDesign(
        x * nan[:, None],
        c_alpha / POLY_SCALE * nan,
        c_beta / POLY_SCALE * nan,
        e * nan,
        feats,
        valid,
    )


def skip_targets(design: NnDesign, cd: np.ndarray, alpha_deg, beta_deg, inputs: str) -> dict:
    """What each skip polynomial fits: alpha, beta, and C_t (``cp+cs``) or q / D (``cp``)."""
    if inputs == "cp+cs":
        cd_poly = (design.x[:, 5] - design.x[:, 0] - cd) / design.e
    else:
        cd_poly = cd / design.e
    return {
        "cd": cd_poly,
        "alpha_deg": np.asarray(alpha_deg, float),
        "beta_deg": np.asarray(beta_deg, float),
    }


def skip_terms(design: NnDesign, degrees: dict, inputs: str) -> tuple[np.ndarray, np.ndarray]:
    """Skip design (N, K, 3) and fixed offsets (N, 3), outputs in :data:`OUTPUTS` order.

    Output o uses the first n_terms(degree_o) of K columns (graded monomials); the rest are zero.
    Invalid rows are zero (the caller sets their outputs to NaN).
    """
    k = max(n_terms(int(degrees[o])) for o in OUTPUTS)
    u = np.nan_to_num(design.u)
    v = np.nan_to_num(design.v)
    e = np.nan_to_num(design.e)
    mono = monomials(u, v, max(int(degrees[o]) for o in OUTPUTS))
    phi = np.zeros((len(u), k, len(OUTPUTS)))
    offset = np.zeros((len(u), len(OUTPUTS)))
    for j, name in enumerate(OUTPUTS):
        t = n_terms(int(degrees[name]))
        phi[:, :t, j] = mono[:, :t]
    if inputs == "cp+cs":
        phi[:, :, 0] *= -e[:, None]
        offset[:, 0] = np.nan_to_num(design.x[:, 5] - design.x[:, 0])
    else:
        phi[:, :, 0] *= e[:, None]
    return phi, offset

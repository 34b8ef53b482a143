"""What a model's B(o) looks like over data: mean, spread, mirror symmetry, flaperon balance.

For B of every sample (physical units, [N/deg] and [N m/deg]):

- ``B_mean``, ``B_std``: (6, 4) over the samples (the heatmap of the paper's Fig. 5 shows
  ``B_mean`` transposed);
- ``symmetry_residual``: mean over samples of |B[:, la] + s B[:, ra]| per channel, and
  ``symmetry_residual_rel``: the same over the mean of (|B[:, la]| + |B[:, ra]|) / 2, so 0 is
  a perfect mirror and 2 two columns of equal size and the wrong relative sign;
- ``flaperon_ratio``: mean |B[i, la]| / mean |B[i, ra]| per channel; ``ratio_fz`` that of Fz,
  the paper's balance figure (3.8 without the prior, about 1 with it).
"""

from __future__ import annotations

import numpy as np

from ..errors import RunFormatError
from ..runs import CONTROLS, WRENCH, Campaign
from .dataset import run_speed_mps, runs_with_role
from .specs import FLAPERONS
from .symmetry import symmetry_residual

LA, RA = FLAPERONS
FZ = WRENCH.index("Fz_n")


def b_analysis(model, o: np.ndarray) -> dict:
    """B statistics of ``model`` (anything with ``affine_terms``) over ``o`` (N, n_obs)."""
    _, B = model.affine_terms(np.atleast_2d(o))
    r = np.abs(symmetry_residual(B)).mean(axis=0)
    size = 0.5 * (np.abs(B[:, :, LA]) + np.abs(B[:, :, RA])).mean(axis=0)
    la, ra = np.abs(B[:, :, LA]).mean(axis=0), np.abs(B[:, :, RA]).mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(size > 0, r / size, np.nan)
        ratio = np.where(ra > 0, la / ra, np.nan)
    return {
        "model": getattr(model, "name", "model"),
        "channels": list(WRENCH),
        "controls": list(CONTROLS),
        "n_samples": int(len(B)),
        "B_mean": B.mean(axis=0).tolist(),
        "B_std": B.std(axis=0).tolist(),
        "symmetry_residual": r.tolist(),
        "symmetry_residual_rel": rel.tolist(),
        "flaperon_ratio": ratio.tolist(),
        "ratio_fz": float(ratio[FZ]),
    }


def b_analysis_campaign(
    model,
    campaign: Campaign,
    *,
    role: str = "validation",
    speed_mps: float | None = None,
    calibration=None,
) -> dict:
    """:func:`b_analysis` over every sample of the campaign's runs of ``role`` (only those at
    ``speed_mps``, to 0.1 m/s, when given; see :func:`tusk.learning.dataset.run_speed_mps`)."""
    runs = runs_with_role(campaign, role, f"B analysis of model '{model.name}'")
    obs = [model.observation(r, calibration, invalid="nan") for r in runs]
    obs = [o[np.isfinite(o).all(axis=1)] for o in obs]  # samples without a flow estimate
    if speed_mps is not None:
        obs = [
            o
            for r, o in zip(runs, obs, strict=True)
            if abs(run_speed_mps(r, o) - speed_mps) < 0.05
        ]
        if not obs:
            raise RunFormatError(
                None,
                f"campaign '{campaign.name}' has no {role} runs at "
                f"{speed_mps:g} m/s for the B analysis",
            )
    out = b_analysis(model, np.concatenate(obs))
    out["speed_mps"] = speed_mps
    return out

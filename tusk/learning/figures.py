"""Figures of the wrench models (matplotlib, Agg backend): B heatmaps and RMSE per speed.

:func:`plot_b_heatmaps` is the analog of the paper's Fig. 5: the mean B over the validation data,
transposed (controls down, wrench channels across), one panel per model. Colours are scaled per
wrench channel by the largest |B| of that channel over all panels (N/deg and N m/deg share no
scale), so a column reads the same way in every panel; the numbers are in physical units.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import require

_UNITS = ("N/deg", "N/deg", "N/deg", "N m/deg", "N m/deg", "N m/deg")
_CONTROL_LABELS = ("δ_la", "δ_ra", "δ_el", "δ_ru")


def _pyplot():
    matplotlib = require("matplotlib", "plots", "tusk.learning figures")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_b_heatmaps(analyses: Mapping[str, dict], path: str | Path) -> Path:
    """Heatmaps of B transposed, one per model.

    Parameters
    ----------
    analyses : label -> the dict of :func:`tusk.learning.b_analysis` (``B_mean``, ``ratio_fz``).
    path : the PNG to write.
    """
    plt = _pyplot()
    mats = {k: np.asarray(a["B_mean"]).T for k, a in analyses.items()}  # (4, 6) each
    col_max = np.max([np.abs(m).max(axis=0) for m in mats.values()], axis=0)
    col_max = np.where(col_max > 0, col_max, 1.0)
    ncols = min(len(mats), 3)
    nrows = -(-len(mats) // ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.0 * ncols, 3.9 * nrows), squeeze=False, constrained_layout=True
    )
    channels = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
    image = None
    for ax, (label, m) in zip(axes.flat, mats.items(), strict=False):
        image = ax.imshow(m / col_max, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
        for (i, j), v in np.ndenumerate(m):
            ax.text(j, i, f"{v:.3f}", ha="center", va="center", fontsize=8)
        ax.set_xticks(
            range(6), [f"{c}\n[{u}]" for c, u in zip(channels, _UNITS, strict=True)], fontsize=8
        )
        ax.set_yticks(range(4), _CONTROL_LABELS)
        ratio = analyses[label].get("ratio_fz")
        title = label if ratio is None else f"{label}: |B_Fz,la| / |B_Fz,ra| = {ratio:.2f}"
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("control [deg]")
    for ax in list(axes.flat)[len(mats) :]:
        ax.axis("off")
    cbar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8)
    cbar.set_label("B / max |B| of the channel (all panels)")
    fig.suptitle(
        "Mean control effectiveness B, transposed (values in physical units per degree)",
        fontsize=11,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_rmse_by_speed(
    summaries: Mapping[str, dict], path: str | Path, *, dashed: Sequence[str] = ()
) -> Path:
    """6-D RMSE (mean ± std over seeds) against validation speed, one line per model.

    ``summaries``: label -> a model's ``summary`` from
    :func:`tusk.learning.comparison.paper_comparison`; the labels in ``dashed`` (the
    dimensional ablation) are drawn dashed with open markers.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for label, s in summaries.items():
        keys = [k for k in s["per_speed"] if k != "unknown"]
        v = [float(k) for k in keys]
        m = [s["per_speed"][k]["rmse"]["mean"] for k in keys]
        e = [s["per_speed"][k]["rmse"]["std"] for k in keys]
        style = dict(ls="--", mfc="none") if label in dashed else {}
        ax.errorbar(v, m, yerr=e, marker="o", capsize=3, label=label, **style)
    ax.axvline(10.0, color="0.7", lw=1, ls="--", label="training speed")
    ax.set_xlabel("tunnel speed [m/s]")
    ax.set_ylabel("RMSE over the 6-D wrench [N, N m]")
    ax.set_title("Wrench estimation error by speed (validation runs)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path

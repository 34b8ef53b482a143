"""Figures of calibrated flow against truth (the paper's Fig. 3), with matplotlib's Agg backend.

:func:`plot_campaign_evaluation`: for each subset of an in-vivo evaluation (``clean`` held-out
points, ``gust``), estimated vs true V, alpha and beta for each probe. :func:`plot_pcf_errors`:
the errors of one PCF file's test points against the cone angle. ``tusk demo`` calls these.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import require

_QUANTITIES = (("V", "m/s"), ("alpha", "deg"), ("beta", "deg"))
_TITLES = {"clean": "held-out grid points, no gust", "gust": "gust active"}


def _pyplot():
    matplotlib = require("matplotlib", "plots", "calibration figures")
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_campaign_evaluation(
    evaluation: dict, out_dir, *, prefix: str = "calibration"
) -> list[Path]:
    """Write one PNG per subset of ``evaluation`` (``evaluate_campaign``); return the paths."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, result in evaluation.items():
        if not len(result.points):
            continue
        pts = result.points
        truth_samples = np.column_stack([pts.speed_mps, pts.alpha_deg, pts.beta_deg])
        hold_est, hold_truth = result.hold_flow()
        fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), constrained_layout=True)
        for probe in (0, 1):
            stats = result.stats[f"probe{probe}"]["points"]
            for j, (qty, unit) in enumerate(_QUANTITIES):
                ax = axes[probe, j]
                col = 3 * probe + j
                ax.plot(
                    truth_samples[:, j],
                    result.flow[:, col],
                    ".",
                    ms=2,
                    alpha=0.15,
                    color="tab:gray",
                    label="samples",
                )
                ax.plot(
                    hold_truth[:, j],
                    hold_est[:, col],
                    "o",
                    ms=5,
                    mfc="none",
                    color="tab:red" if probe == 0 else "tab:blue",
                    label="hold means",
                )
                lo = np.nanmin([truth_samples[:, j].min(), np.nanmin(hold_est[:, col])])
                hi = np.nanmax([truth_samples[:, j].max(), np.nanmax(hold_est[:, col])])
                pad = 0.05 * (hi - lo + 1e-9)
                ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k-", lw=0.8, label="ideal")
                key = "speed_rms_pct" if qty == "V" else f"{qty}_rms_deg"
                err = f"{stats[key]:.2f} %" if qty == "V" else f"{stats[key]:.2f} deg"
                ax.set_title(f"probe {probe}: {qty} (rms {err})")
                ax.set_xlabel(f"true {qty} [{unit}]")
                ax.set_ylabel(f"estimated {qty} [{unit}]")
                ax.grid(True, alpha=0.3)
                if probe == 0 and j == 0:
                    ax.legend(loc="upper left", fontsize=8)
        flag = " (in-sample)" if result.in_sample else ""
        fig.suptitle(f"Probe calibration: {_TITLES.get(name, name)}{flag}")
        path = out_dir / f"{prefix}_{name}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_pcf_errors(test_points, estimate, path, *, title: str = "") -> Path:
    """Errors in alpha, beta [deg] and q [%] of a PCF file's test points vs the cone angle."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    theta = test_points.theta_deg
    errors = (
        ("alpha", estimate.alpha_deg - test_points.alpha_deg, "deg"),
        ("beta", estimate.beta_deg - test_points.beta_deg, "deg"),
        ("q", 100.0 * (estimate.q_pa - test_points.q_pa) / test_points.q_pa, "%"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), constrained_layout=True)
    for ax, (name, err, unit) in zip(axes, errors, strict=True):
        ax.plot(theta, err, "o", ms=4, mfc="none", label="test points")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel("cone angle theta [deg]")
        ax.set_ylabel(f"{name} error [{unit}]")
        ax.set_title(f"{name}: rms {np.sqrt(np.mean(err**2)):.3f} {unit}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title or path.stem)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

"""Figures of the demo report (matplotlib, Agg backend) and the helpers they share.

- :func:`plot_fz_estimation`: measured Fz of a validation run and each model's estimate (the
  paper's Fig. 6, estimation panel);
- :func:`plot_fz_tracking`: target and measured Fz of one tracking set-up per model, with the
  flaperon commands below (Fig. 6, tracking panel);
- :func:`plot_rmssd`: RMSSD of each control input per model (bars, mean and std over rounds);
- :func:`plot_tracking_rmse`: Fz tracking RMSE against tunnel speed per model.

The probe-calibration scatter and the B heatmaps come from :mod:`tusk.calibration.figures` and
:mod:`tusk.learning.figures`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import require

CONTROL_LABELS = ("δ_la", "δ_ra", "δ_el", "δ_ru")
MODEL_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def pyplot():
    """matplotlib.pyplot on the Agg backend (raises a clear error naming the ``plots`` extra)."""
    matplotlib = require("matplotlib", "plots", "tusk report figures")
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: str | Path, *, dpi: int = 130) -> Path:
    """Write ``fig`` to ``path`` (folders made) and close it."""
    plt = pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def color(i: int) -> str:
    return MODEL_COLORS[i % len(MODEL_COLORS)]


def plot_fz_estimation(
    t_s, fz_measured, estimates: Mapping[str, np.ndarray], path, *, title: str
) -> Path:
    """Measured Fz [N] of one run against time [s] and each model's estimate (label -> (n,))."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 3.8))
    ax.plot(t_s, fz_measured, color="k", lw=1.4, label="measured (balance)")
    for i, (label, fz) in enumerate(estimates.items()):
        rmse = float(np.sqrt(np.mean((np.asarray(fz) - fz_measured) ** 2)))
        ax.plot(t_s, fz, color=color(i), lw=0.9, alpha=0.85, label=f"{label} (RMSE {rmse:.2f} N)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Fz [N] (body z down)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="best")
    return save(fig, path)


def plot_fz_tracking(traces: Mapping[str, Mapping[str, np.ndarray]], path, *, title: str) -> Path:
    """Target and measured Fz per model and the flaperon commands, against time.

    ``traces``: label -> ``t_s``, ``target_fz``, ``fz`` [N], ``u_la``, ``u_ra`` [deg].
    """
    plt = pyplot()
    fig, (ax, ax_u) = plt.subplots(
        2, 1, figsize=(10, 6.4), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    first = next(iter(traces.values()))
    ax.plot(first["t_s"], first["target_fz"], color="k", lw=1.6, ls="--", label="target")
    for i, (label, tr) in enumerate(traces.items()):
        rmse = float(np.sqrt(np.mean((tr["fz"] - tr["target_fz"]) ** 2)))
        ax.plot(tr["t_s"], tr["fz"], color=color(i), lw=0.9, label=f"{label} (RMSE {rmse:.2f} N)")
        ax_u.plot(tr["t_s"], tr["u_la"], color=color(i), lw=0.9, label=f"{label} δ_la")
        ax_u.plot(tr["t_s"], tr["u_ra"], color=color(i), lw=0.9, ls=":", label=f"{label} δ_ra")
    ax.set_ylabel("Fz [N] (body z down)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="best")
    ax_u.set_xlabel("time [s]")
    ax_u.set_ylabel("flaperon command [deg]")
    ax_u.grid(alpha=0.3)
    ax_u.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.22))
    return save(fig, path)


def plot_rmssd(summaries: Mapping[str, dict], path, *, title: str) -> Path:
    """Bars of RMSSD [deg per tick] per control input and their mean, one bar per model.

    ``summaries``: label -> a group summary with ``rmssd_deg`` and ``rmssd_mean_deg`` (mean and
    std over rounds, as :func:`tusk.tracking.summarize_rounds` gives).
    """
    plt = pyplot()
    names = [*CONTROL_LABELS, "mean"]
    x = np.arange(len(names))
    width = 0.8 / max(len(summaries), 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (label, s) in enumerate(summaries.items()):
        mean = [*s["rmssd_deg"]["mean"], s["rmssd_mean_deg"]["mean"]]
        std = [*s["rmssd_deg"]["std"], s["rmssd_mean_deg"]["std"]]
        ax.bar(
            x + (i - (len(summaries) - 1) / 2) * width,
            mean,
            width,
            yerr=std,
            capsize=3,
            color=color(i),
            label=label,
        )
    ax.set_xticks(x, names)
    ax.set_xlabel("control input")
    ax.set_ylabel("RMSSD of the command [deg per tick]")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return save(fig, path)


def plot_tracking_rmse(
    summaries: Mapping[str, dict], path, *, channel: int = 2, unit: str = "N", name: str = "Fz"
) -> Path:
    """Tracking RMSE of one channel (mean and std over rounds) against speed, per model.

    ``summaries``: label -> a model's ``summary`` from :func:`tusk.tracking.tracking_experiment`.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for i, (label, s) in enumerate(summaries.items()):
        keys = list(s["per_speed"])
        v = [float(k) for k in keys]
        m = [s["per_speed"][k]["rmse_per_channel"]["mean"][channel] for k in keys]
        e = [s["per_speed"][k]["rmse_per_channel"]["std"][channel] for k in keys]
        ax.errorbar(v, m, yerr=e, marker="o", capsize=3, color=color(i), label=label)
    ax.axvline(10.0, color="0.7", lw=1, ls="--", label="training speed")
    ax.set_xlabel("tunnel speed [m/s]")
    ax.set_ylabel(f"{name} tracking RMSE [{unit}]")
    ax.set_title(f"{name} tracking error by speed (Stage I and II)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)

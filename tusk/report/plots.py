"""The demo's figures, from its results and the runs it kept (see :mod:`tusk.report.figures`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..runs import CONTROLS, TARGETS, TIME, WRENCH, Run
from ..tracking.setups import setup_speed_mps
from .figures import plot_fz_estimation, plot_fz_tracking, plot_rmssd, plot_tracking_rmse
from .tables import label

FZ = WRENCH.index("Fz_n")
SHOWCASE_MPS = 14.0  # the shifted speed: where the paper's tracking claims are made
ESTIMATION_WINDOW_S = 20.0


def showcase(runs: list[Run], speed_mps: float = SHOWCASE_MPS, stage: str = "I") -> Run:
    """The run at ``speed_mps`` and ``stage`` (else the fastest run of any stage)."""
    match = [
        r
        for r in runs
        if abs(setup_speed_mps(r) - speed_mps) < 0.05 and str(r.meta.get("stage")) == stage
    ]
    return match[0] if match else max(runs, key=setup_speed_mps)


def _label(name: str) -> str:
    return "Oracle (tunnel's own A, B)" if name == "oracle" else label(name)


def estimation_figure(val_runs: list[Run], model_files: dict, path: Path) -> Path:
    """Fig. 6, estimation: measured Fz and the seed-0 models' estimates on one validation run."""
    from ..learning import load_model

    run = showcase(val_runs)
    models = {label(n): load_model(files[0]) for n, files in model_files.items()}
    first = next(iter(models.values()))
    o = first.observation(run, invalid="nan")
    t = run[TIME]
    keep = np.isfinite(o).all(axis=1) & (t - t[0] <= ESTIMATION_WINDOW_S)
    u = run.matrix(CONTROLS)[keep]
    estimates = {lab: m.predict(o[keep], u)[:, FZ] for lab, m in models.items()}
    stage = run.meta.get("stage", "?")
    return plot_fz_estimation(
        t[keep],
        run["Fz_n"][keep],
        estimates,
        path,
        title=f"Fz estimation, validation run {run.name} ({setup_speed_mps(run):g} m/s, "
        f"Stage {stage}; models of seed 0)",
    )


def tracking_figure(tracking_runs: dict[str, list[Run]], path: Path) -> Path:
    """Fig. 6, tracking: target and measured Fz per model on one set-up (round 0)."""
    traces = {}
    name = None
    for model, runs in tracking_runs.items():
        run = showcase(runs)
        name = run.meta.get("setup", run.name)
        traces[_label(model)] = {
            "t_s": run[TIME],
            "target_fz": run[TARGETS[FZ]],
            "fz": run["Fz_n"],
            "u_la": run[CONTROLS[0]],
            "u_ra": run[CONTROLS[1]],
        }
    run = showcase(next(iter(tracking_runs.values())))
    return plot_fz_tracking(
        traces,
        path,
        title=f"Fz tracking, set-up {name} ({setup_speed_mps(run):g} m/s, "
        f"Stage {run.meta.get('stage', '?')}; round 0)",
    )


def make_figures(
    out: Path,
    results: dict,
    *,
    val_runs: list[Run],
    tracking_runs: dict[str, list[Run]],
    model_files: dict,
) -> dict[str, Path]:
    """Every figure of the report but the calibration ones; returns name -> path."""
    from ..learning.figures import plot_b_heatmaps, plot_rmse_by_speed

    comparison, tracking = results["comparison"]["models"], results["tracking"]["models"]
    figs = {}
    b = {
        label(n): {
            "B_mean": r["summary"]["b_10"]["B_mean"]["mean"],
            "ratio_fz": r["summary"]["b_10"]["ratio_fz"]["mean"],
        }
        for n, r in comparison.items()
        if r["summary"]["b_10"] is not None
    }
    if b:
        figs["b_heatmaps"] = plot_b_heatmaps(b, out / "b_heatmaps.png")
    figs["rmse_by_speed"] = plot_rmse_by_speed(
        {label(n): r["summary"] for n, r in comparison.items()}, out / "rmse_by_speed.png"
    )
    figs["fz_estimation"] = estimation_figure(val_runs, model_files, out / "fz_estimation.png")
    figs["fz_tracking"] = tracking_figure(tracking_runs, out / "fz_tracking.png")
    figs["tracking_rmse"] = plot_tracking_rmse(
        {_label(n): m["summary"] for n, m in tracking.items()}, out / "tracking_rmse.png"
    )
    figs["rmssd"] = plot_rmssd(
        {_label(n): m["summary"]["overall"] for n, m in tracking.items()},
        out / "rmssd.png",
        title="Smoothness of the commands in tracking (all set-ups; mean ± std over rounds)",
    )
    return figs

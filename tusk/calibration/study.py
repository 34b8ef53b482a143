"""Accuracy study on real probe files: fit on each PCF file's calibration points, score on its
held-out test points, for the neural calibrator and the polynomial baseline; medians per Mach.

The whole procedure (features, hyperparameters, the polynomial's degree) is decided from the
calibration points alone, so it applies unchanged to probe files that were not studied.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .calibrator import MIN_CALIBRATION_POINTS, ProbeCalibrator
from .metrics import flow_errors
from .pcf import PcfFile, PcfFormatError, read_pcf

METRICS = ("alpha_rms_deg", "beta_rms_deg", "q_rms_pct")
REPORTED = (
    "alpha_rms_deg",
    "alpha_max_deg",
    "beta_rms_deg",
    "beta_max_deg",
    "q_rms_pct",
    "q_max_pct",
)


def read_scorable(path) -> PcfFile:
    """:func:`read_pcf`, refusing a file with too few calibration points or no test points
    (the study fits on the one and scores on the other)."""
    pcf = read_pcf(path)
    if len(pcf.calibration) < MIN_CALIBRATION_POINTS:
        raise PcfFormatError(
            path,
            f"CalPts={len(pcf.calibration)}: a calibration needs at least "
            f"{MIN_CALIBRATION_POINTS} points",
            field="CalPts",
        )
    if len(pcf.test) == 0:
        raise PcfFormatError(
            path,
            "no test points (TstPts=0): the study scores each calibration on them",
            field="TstPts",
            fix="give a file with test points, or calibrate from tunnel runs",
        )
    return pcf


def score_pcf(
    path, method: str, *, seed: int = 0, quiet: bool = True, **options
) -> tuple[ProbeCalibrator, dict]:
    """Fit ``method`` on one file's calibration points; errors on its test points."""
    pcf = read_scorable(path)
    cal, test = pcf.calibration, pcf.test
    start = time.perf_counter()
    calibrator = ProbeCalibrator(method, quiet=quiet, **options).fit(
        cal.pressures_pa, cal.alpha_deg, cal.beta_deg, cal.q_pa, seed=seed
    )
    fit_s = time.perf_counter() - start
    est = calibrator.predict(test.pressures_pa)
    errors = flow_errors(
        est.alpha_deg,
        est.beta_deg,
        test.alpha_deg,
        test.beta_deg,
        q_pa=est.q_pa,
        q_true_pa=test.q_pa,
    )
    errors["fit_s"] = fit_s
    if method == "polynomial":
        errors["degree"] = dict(calibrator.degree_)
    return calibrator, errors


DEFAULT_VARIANTS = {"nn": ("nn", {}), "polynomial": ("polynomial", {})}


def _file_row(args) -> dict:
    path, variants, seed, keep, out_path = args
    pcf = read_scorable(path)
    row = {
        "file": Path(path).name,
        "serial": pcf.serial,
        "mach": pcf.mach,
        "n_calibration": len(pcf.calibration),
        "n_test": len(pcf.test),
        "missing_test_rows": pcf.missing_test_rows,
    }
    for label, (method, options) in variants.items():
        calibrator, row[label] = score_pcf(path, method, seed=seed, **options)
        if label == keep:
            est = calibrator.predict(pcf.test.pressures_pa)
            row["_estimate"] = {
                "alpha_deg": est.alpha_deg,
                "beta_deg": est.beta_deg,
                "q_pa": est.q_pa,
            }
            if out_path is not None:
                row["calibration_file"] = str(calibrator.save(out_path))
    return row


def summarize(rows: list[dict], labels) -> dict:
    """Medians per Mach and variant; with ``nn`` and ``polynomial``, whether the nn median is no
    worse on each of alpha, beta and q rms, and the files where nn is worse."""
    out = {}
    for mach in sorted({r["mach"] for r in rows}):
        group = [r for r in rows if r["mach"] == mach]
        entry = {"n_files": len(group), "medians": {}}
        for label in labels:
            entry["medians"][label] = {
                k: float(np.median([r[label][k] for r in group])) for k in REPORTED
            }
        if {"nn", "polynomial"} <= set(labels):
            med = entry["medians"]
            entry["target_met"] = {k: med["nn"][k] <= med["polynomial"][k] for k in METRICS}
            entry["files_nn_worse"] = {
                k: [r["file"] for r in group if r["nn"][k] > r["polynomial"][k]] for k in METRICS
            }
        out[f"{mach:g}"] = entry
    return out


def pcf_study(
    paths,
    *,
    variants: dict | None = None,
    seed: int = 0,
    jobs: int = 1,
    keep: str | None = None,
    out_paths: dict | None = None,
    progress=None,
    executor=None,
) -> dict:
    """Run the study on PCF files ``paths``.

    Parameters
    ----------
    variants : label -> (method, ProbeCalibrator options); default ``nn`` and ``polynomial``
        (the degree chosen by cross-validation on the calibration points).
    seed : fit seed (the same for every file).
    jobs : worker processes (each fit runs on one core).
    keep : label of a variant whose test-point estimates each row keeps (``row["_estimate"]``,
        arrays, for figures) and whose calibration is saved to ``out_paths[path]`` when given.
    progress : a :class:`tusk.progress.Progress` (or None), advanced once per file.
    executor : a :class:`tusk.executor.Executor` to run the files on instead (left open).

    Returns
    -------
    ``{"files": [per-file rows], "summary": per-Mach medians and target checks}``.
    """
    variants = dict(variants or DEFAULT_VARIANTS)
    out_paths = {str(k): v for k, v in (out_paths or {}).items()}
    tasks = [(str(p), variants, seed, keep, out_paths.get(str(p))) for p in paths]
    rows = []
    from ..executor import using

    with using(executor, min(jobs, max(1, len(tasks)))) as pool:
        for row in pool.map(_file_row, tasks):
            rows.append(row)
            if progress is not None:
                progress.update(1, row["file"])
    return {"files": rows, "summary": summarize(rows, list(variants))}

"""The paper's model comparisons on one campaign, over several seeds.

(I) the models at 10 m/s with and without wing taps; (II) every model at each validation speed
and the degradation from 10 to 14 m/s; (III) the B analysis (flaperon balance, symmetry
residuals). Each model is trained once per seed on the same observations (one probe calibration
for all) and evaluated on the validation runs; every figure is reported as mean and standard
deviation over the seeds. ``tusk demo`` (through :func:`compare_arrays`) and
``benchmarks/paper_comparison.py`` call :func:`paper_comparison` and :func:`comparison_markdown`.

The models use the training options given (by default the dynamic-pressure scaling,
:mod:`tusk.learning.scaling`). The **ablation** trains :data:`ABLATION_MODELS` again, over the
same seeds, in the paper's literal dimensional parameterization (scaling ``"none"``), so the
speed table shows what the scaling changes; it is under ``result["ablation"]``, laid out like
``result["models"]``, and skipped when the options already say ``"none"``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..executor import using
from ..progress import Progress
from ..runs import WRENCH, Campaign
from .banalysis import b_analysis
from .dataset import RunArrays, campaign_arrays
from .evaluate import evaluate_arrays, speed_key
from .specs import MODEL_NAMES, MODELS, TrainConfig
from .train import default_calibration, fit_arrays

TAP_PAIRS = (("affine", "affine-nows"), ("unstructured", "unstructured-nows"))
IN_DISTRIBUTION_MPS = 10.0
# The dimensional ablation: the paper's three models of Table II, in scaling "none".
ABLATION_MODELS = ("affine-sym", "affine", "unstructured")
ABLATION_SCALING = "none"
ABLATION_SUFFIX = " (dimensional)"
ABLATION_DIR = f"scaling-{ABLATION_SCALING}"  # the ablation's model files, under model_dir


def _fit_one(args):
    """One (model, seed) fit; a top-level function so a process pool can run it."""
    train_runs, name, seed, config, device = args
    model = fit_arrays(train_runs, name, config=config, seed=seed, device=device, quiet=True)
    return (name, seed, config.scaling), model


def _stats(values) -> dict:
    a = np.asarray(values, dtype=float)
    return {
        "mean": np.mean(a, axis=0).tolist(),
        "std": np.std(a, axis=0).tolist(),
        "values": a.tolist(),
    }


def _b_at(model, runs, speed: float | None) -> dict:
    sel = [r for r in runs if speed is None or abs(r.speed_mps - speed) < 0.05]
    return b_analysis(model, np.concatenate([r.o for r in sel])) if sel else None


def _summary(per_seed: list[dict]) -> dict:
    """Mean and std over seeds of the figures the tables show."""
    speeds = list(per_seed[0]["evaluation"]["per_speed"])
    out = {"per_speed": {}}
    for v in speeds:
        groups = [s["evaluation"]["per_speed"][v] for s in per_seed]
        out["per_speed"][v] = {
            k: _stats([g[k] for g in groups])
            for k in ("rmse", "rmse_per_channel", "nrmse_per_channel")
        }
        stages = sorted(set.intersection(*(set(g["per_stage"]) for g in groups)))
        out["per_speed"][v]["per_stage"] = {
            st: {"rmse": _stats([g["per_stage"][st]["rmse"] for g in groups])} for st in stages
        }
    deg = [s["evaluation"]["degradation_pct"] for s in per_seed]
    out["degradation_pct"] = (
        None
        if None in deg
        else {
            "rmse": _stats([d["rmse"] for d in deg]),
            "rmse_per_channel": _stats([d["rmse_per_channel"] for d in deg]),
        }
    )
    for where in ("b_10", "b_all"):
        bs = [s[where] for s in per_seed]
        out[where] = (
            None
            if None in bs
            else {
                k: _stats([b[k] for b in bs])
                for k in (
                    "ratio_fz",
                    "flaperon_ratio",
                    "symmetry_residual",
                    "symmetry_residual_rel",
                    "B_mean",
                )
            }
        )
    out["train_time_s"] = _stats([s["train_time_s"] for s in per_seed])
    return out


def _tap_claims(results: dict) -> dict:
    """Per seed, the reduction of the 10 m/s RMSE that the taps bring, in percent."""
    key = speed_key(IN_DISTRIBUTION_MPS)
    claims = {}
    for with_taps, without in TAP_PAIRS:
        if with_taps not in results or without not in results:
            continue
        pairs = zip(results[with_taps]["per_seed"], results[without]["per_seed"], strict=True)
        red = [
            [
                100
                * (
                    1
                    - a["evaluation"]["per_speed"][key]["rmse"]
                    / b["evaluation"]["per_speed"][key]["rmse"]
                ),
                *(
                    100
                    * (
                        1
                        - np.array(a["evaluation"]["per_speed"][key]["rmse_per_channel"])
                        / np.array(b["evaluation"]["per_speed"][key]["rmse_per_channel"])
                    )
                ),
            ]
            for a, b in pairs
        ]
        red = np.array(red)
        claims[f"{with_taps}_vs_{without}"] = {
            "rmse": _stats(red[:, 0]),
            "rmse_per_channel": _stats(red[:, 1:]),
        }
    return claims


def paper_comparison(
    campaign: Campaign,
    *,
    seeds=(0, 1, 2),
    models=MODEL_NAMES,
    calibration=None,
    config: TrainConfig | None = None,
    device: str | None = None,
    jobs: int = 1,
    model_dir: str | Path | None = None,
    quiet: bool = False,
    ablation=ABLATION_MODELS,
    executor=None,
) -> dict:
    """Train every model for every seed on ``campaign`` and gather the paper's comparisons.

    Parameters
    ----------
    campaign : a campaign with training and validation runs (and calibration runs unless
        ``calibration`` is given).
    seeds : training seeds (at least 3 for the paper's mean and std).
    models : model names.
    calibration : the probe calibration; default :func:`default_calibration` with seed 0.
    config : training hyperparameters (defaults otherwise).
    device : torch device (None: CUDA when available).
    jobs : fits run in parallel processes (each on one torch thread; the results equal the
        serial ones). Where torch is already imported, the workers are spawned, and a calling
        script must guard its entry with ``if __name__ == "__main__":``.
    model_dir : if given, every trained model is saved there as ``{name}_seed{seed}.safetensors``
        (the ablation's in the subfolder ``scaling-none``).
    quiet : no progress display.
    ablation : models trained again in the dimensional parameterization (scaling ``"none"``),
        same seeds (those of them in ``models``); ``()`` for none. Skipped when
        ``config.scaling`` is already ``"none"``.
    executor : a :class:`tusk.executor.Executor` to run the fits on instead of ``jobs``
        processes (left open).

    Returns
    -------
    A JSON-ready dict: ``models`` -> name -> ``per_seed`` (evaluation, B analyses at 10 m/s and
    over all validation data, training time) and ``summary`` (mean/std); ``tap_reduction_pct``;
    ``ablation`` (None, or ``scaling``, ``config`` and ``models`` laid out as ``models``);
    ``scaling`` (the models'); ``seeds``; ``calibration``; ``wall_time_s``.
    """
    start = time.perf_counter()
    if calibration is None:
        calibration = default_calibration(campaign, seed=0, quiet=quiet)
    train, val = (
        campaign_arrays(
            campaign, calibration, role=role, taps=True, purpose="the paper comparison"
        )
        for role in ("training", "validation")
    )
    result = compare_arrays(
        train,
        val,
        seeds=seeds,
        models=models,
        config=config,
        device=device,
        jobs=jobs,
        model_dir=model_dir,
        calibration=calibration,
        quiet=quiet,
        ablation=ablation,
        executor=executor,
    )
    result["campaign"] = campaign.name
    result["calibration"] = type(calibration).__name__
    result["wall_time_s"] = time.perf_counter() - start
    return result


def _fit_all(tasks: list, jobs: int, quiet: bool, executor=None) -> dict:
    fitted = {}
    with Progress(len(tasks), "paper comparison: fits", quiet=quiet) as bar:
        with using(executor, jobs) as pool:
            for key, model in pool.map(_fit_one, tasks):
                fitted[key] = model
                bar.update(1, "{} seed {} ({})".format(*key))
    return fitted


def _model_results(fitted, names, seeds, scaling, val, calibration, model_dir) -> dict:
    """Per model name: label, per-seed evaluation and B analyses, and their summary; the models
    are saved to ``model_dir`` (if given) as ``{name}_seed{seed}.safetensors``."""
    results = {}
    for name in names:
        per_seed = []
        for seed in seeds:
            model = fitted[name, seed, scaling]
            model.calibration = calibration
            if model_dir is not None:
                model.save(Path(model_dir) / f"{name}_seed{seed}.safetensors")
            per_seed.append(
                {
                    "seed": seed,
                    "evaluation": evaluate_arrays(model, val),
                    "b_10": _b_at(model, val, IN_DISTRIBUTION_MPS),
                    "b_all": _b_at(model, val, None),
                    "train_time_s": model.info["training"]["time_s"],
                    "epochs": model.info["training"]["epochs"],
                }
            )
        results[name] = {
            "label": MODELS[name].label,
            "scaling": scaling,
            "per_seed": per_seed,
            "summary": _summary(per_seed),
        }
    return results


def compare_arrays(
    train: list[RunArrays],
    val: list[RunArrays],
    *,
    seeds=(0, 1, 2),
    models=MODEL_NAMES,
    config: TrainConfig | None = None,
    device: str | None = None,
    jobs: int = 1,
    model_dir: str | Path | None = None,
    calibration=None,
    quiet: bool = False,
    ablation=ABLATION_MODELS,
    executor=None,
) -> dict:
    """:func:`paper_comparison` on runs already turned into arrays (13 observation columns),
    for experiments that change the data (other observations, other training runs)."""
    config = config or TrainConfig()
    ablation = () if config.scaling == ABLATION_SCALING else [n for n in ablation if n in models]
    abl_config = dataclasses.replace(config, scaling=ABLATION_SCALING)
    tasks = [(train, n, s, config, device) for n in models for s in seeds]
    tasks += [(train, n, s, abl_config, device) for n in ablation for s in seeds]
    fitted = _fit_all(tasks, jobs, quiet, executor)
    results = _model_results(fitted, models, seeds, config.scaling, val, calibration, model_dir)
    abl = None
    if ablation:
        sub = None if model_dir is None else Path(model_dir) / ABLATION_DIR
        abl = {
            "scaling": ABLATION_SCALING,
            "config": abl_config.to_dict(),
            "models": _model_results(
                fitted, ablation, seeds, ABLATION_SCALING, val, calibration, sub
            ),
        }
    return {
        "campaign": "arrays",
        "seeds": list(seeds),
        "channels": list(WRENCH),
        "config": config.to_dict(),
        "scaling": config.scaling,
        "models": results,
        "tap_reduction_pct": _tap_claims(results),
        "ablation": abl,
    }


def _ms(stat: dict, i: int | None = None, fmt: str = ".3f") -> str:
    m, s = (stat["mean"], stat["std"]) if i is None else (stat["mean"][i], stat["std"][i])
    return f"{m:{fmt}} ± {s:{fmt.lstrip('+')}}"


def labelled_models(result: dict, *, ablation: bool = True) -> list[tuple[str, dict]]:
    """(label, model result) of the compared models, then (with ``ablation``) of the dimensional
    ablation's, labelled with :data:`ABLATION_SUFFIX`."""
    out = [(r["label"], r) for r in result["models"].values()]
    abl = result.get("ablation") if ablation else None
    if abl:
        out += [(r["label"] + ABLATION_SUFFIX, r) for r in abl["models"].values()]
    return out


def scaling_note(result: dict) -> str:
    """One sentence on the parameterization of the rows (for the tables' captions)."""
    main = result.get("scaling", "none")
    text = (
        "Models in the dynamic-pressure scaling (y / V_r^2 from speed-free observations, "
        "V_r = max(V0, V1))"
        if main == "dynamic-pressure"
        else "Models in the dimensional parameterization y = A(o) + B(o) u"
    )
    if result.get("ablation"):
        text += (
            f"; rows marked{ABLATION_SUFFIX} are the same models trained in the paper's "
            "literal dimensional parameterization (scaling none), same seeds"
        )
    return text + "."


def comparison_markdown(result: dict) -> str:
    """The comparison tables as markdown (mean ± std over the seeds); the ablation's rows in
    (II) and (III)."""
    models = result["models"]
    key = speed_key(IN_DISTRIBUTION_MPS)
    n = len(result["seeds"])
    lines = [
        f"Mean ± std over {n} seeds (campaign `{result['campaign']}`). RMSE in N and N m; "
        "the 6-D aggregate mixes the two, as in the paper. " + scaling_note(result),
        "",
    ]
    lines += [
        f"**(I) At {key} m/s, with and without wing taps**",
        "",
        "| model | RMSE (6-D) | " + " | ".join(WRENCH) + " |",
        "|---|---|" + "---|" * len(WRENCH),
    ]
    for label, r in labelled_models(result, ablation=False):
        g = r["summary"]["per_speed"].get(key)
        if g is not None:
            cells = [_ms(g["rmse_per_channel"], i) for i in range(len(WRENCH))]
            lines.append(f"| {label} | {_ms(g['rmse'])} | " + " | ".join(cells) + " |")
    for pair, c in result["tap_reduction_pct"].items():
        lines.append(f"\nTaps cut the {key} m/s RMSE ({pair}): {_ms(c['rmse'], fmt='.1f')} %")
    speeds = list(next(iter(models.values()))["summary"]["per_speed"])
    lines += [
        "",
        "**(II) RMSE (6-D) per validation speed, and the change from 10 to 14 m/s**",
        "",
        "| model | " + " | ".join(f"{v} m/s" for v in speeds) + " | 10 -> 14 m/s |",
        "|---|" + "---|" * (len(speeds) + 1),
    ]
    for label, r in labelled_models(result):
        s = r["summary"]
        d = s["degradation_pct"]
        cells = [_ms(s["per_speed"][v]["rmse"]) for v in speeds]
        lines.append(
            f"| {label} | "
            + " | ".join(cells)
            + f" | {_ms(d['rmse'], fmt='+.1f') + ' %' if d else 'n/a'} |"
        )
    lines += [
        "",
        "**(III) B over the validation data at 10 m/s**",
        "",
        "| model | abs(B_Fz,la) / abs(B_Fz,ra) | rel. symmetry residual, per channel |",
        "|---|---|---|",
    ]
    for label, r in labelled_models(result):
        b = r["summary"]["b_10"]
        if b is not None:
            rel = ", ".join(_ms(b["symmetry_residual_rel"], i, ".2f") for i in range(len(WRENCH)))
            lines.append(f"| {label} | {_ms(b['ratio_fz'], fmt='.2f')} | {rel} |")
    return "\n".join(lines) + "\n"


def write_comparison(result: dict, out_dir: str | Path) -> dict[str, Path]:
    """Write ``comparison.json``, ``comparison.md``, ``b_heatmaps.png`` (B at 10 m/s, mean over
    seeds, the compared models) and ``rmse_by_speed.png`` (the ablation's lines dashed) to
    ``out_dir``; returns the paths by name."""
    from ..runs import write_json
    from .figures import plot_b_heatmaps, plot_rmse_by_speed

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "comparison.json", "markdown": out / "comparison.md"}
    write_json(paths["json"], result)
    paths["markdown"].write_text(comparison_markdown(result), encoding="utf-8")
    b = {
        label: {
            "B_mean": r["summary"]["b_10"]["B_mean"]["mean"],
            "ratio_fz": r["summary"]["b_10"]["ratio_fz"]["mean"],
        }
        for label, r in labelled_models(result, ablation=False)
        if r["summary"]["b_10"] is not None
    }
    if b:
        paths["b_heatmaps"] = plot_b_heatmaps(b, out / "b_heatmaps.png")
    rows = labelled_models(result)
    paths["rmse_by_speed"] = plot_rmse_by_speed(
        {label: r["summary"] for label, r in rows},
        out / "rmse_by_speed.png",
        dashed=[label for label, _ in rows if label.endswith(ABLATION_SUFFIX)],
    )
    return paths

"""The paper-comparison driver and the figures, on a small synthetic campaign."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.learning import TrainConfig, campaign_arrays, load_model
from tusk.learning.comparison import (
    ABLATION_MODELS,
    compare_arrays,
    comparison_markdown,
    paper_comparison,
    write_comparison,
)
from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign

pytest.importorskip("torch")

MODELS = ("affine-sym", "affine", "affine-nows")
CFG = TrainConfig(width=8, max_epochs=4, patience=4)
DIM = TrainConfig(width=8, max_epochs=4, patience=4, scaling="none")


@pytest.fixture(scope="module")
def result():
    camp = synthetic_campaign(seed=2, n_training=3, duration_s=6.0, rate_hz=25.0)
    return paper_comparison(
        camp,
        seeds=(0, 1),
        models=MODELS,
        calibration=LinearProbeCalibration(),
        config=CFG,
        quiet=True,
    )


def test_summary_is_mean_and_std_over_seeds(result):
    r = result["models"]["affine"]
    per = [s["evaluation"]["per_speed"]["14"]["rmse"] for s in r["per_seed"]]
    stat = r["summary"]["per_speed"]["14"]["rmse"]
    assert stat["mean"] == pytest.approx(np.mean(per)) and stat["std"] == pytest.approx(
        np.std(per)
    )
    ratios = [s["b_10"]["ratio_fz"] for s in r["per_seed"]]
    assert r["summary"]["b_10"]["ratio_fz"]["mean"] == pytest.approx(np.mean(ratios))
    assert r["summary"]["degradation_pct"]["rmse"]["values"] == pytest.approx(
        [s["evaluation"]["degradation_pct"]["rmse"] for s in r["per_seed"]]
    )


def test_tap_reduction_compares_the_pair_seed_by_seed(result):
    red = result["tap_reduction_pct"]["affine_vs_affine-nows"]["rmse"]["values"]
    with_taps, without = (result["models"][n]["per_seed"] for n in ("affine", "affine-nows"))
    expected = [
        100
        * (
            1
            - a["evaluation"]["per_speed"]["10"]["rmse"]
            / b["evaluation"]["per_speed"]["10"]["rmse"]
        )
        for a, b in zip(with_taps, without, strict=True)
    ]
    assert red == pytest.approx(expected)
    assert "unstructured_vs_unstructured-nows" not in result["tap_reduction_pct"]


def test_ablation_trains_the_dimensional_models_on_the_same_seeds(result, tmp_path):
    assert result["scaling"] == "dynamic-pressure"
    abl = result["ablation"]
    assert abl["scaling"] == "none" and abl["config"]["scaling"] == "none"
    # the ablation's models that are compared (unstructured is not, here)
    assert tuple(abl["models"]) == tuple(n for n in ABLATION_MODELS if n in MODELS)
    for name in ("affine-sym", "affine"):
        main, dim = result["models"][name], abl["models"][name]
        assert main["scaling"] == "dynamic-pressure" and dim["scaling"] == "none"
        assert [s["seed"] for s in dim["per_seed"]] == [0, 1]
        # other models: the ablation's numbers are not the compared models' again
        assert dim["summary"]["per_speed"]["14"]["rmse"]["values"] != pytest.approx(
            main["summary"]["per_speed"]["14"]["rmse"]["values"]
        )
    # already dimensional: no ablation; the model files are named apart
    camp = synthetic_campaign(seed=2, n_training=3, duration_s=6.0, rate_hz=25.0)
    cal = LinearProbeCalibration()
    train, val = (
        campaign_arrays(camp, cal, role=role, taps=True, purpose="test")
        for role in ("training", "validation")
    )
    none = compare_arrays(
        train, val, seeds=(0,), models=("affine",), config=DIM, calibration=cal, quiet=True
    )
    assert none["ablation"] is None and none["scaling"] == "none"
    compare_arrays(
        train,
        val,
        seeds=(0,),
        models=("affine",),
        ablation=("affine",),
        config=CFG,
        model_dir=tmp_path,
        quiet=True,
    )
    files = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.safetensors"))
    assert files == ["affine_seed0.safetensors", "scaling-none/affine_seed0.safetensors"]
    assert load_model(tmp_path / files[0]).scaling == "dynamic-pressure"
    assert load_model(tmp_path / files[1]).scaling == "none"


@pytest.mark.slow  # spawns two workers that import torch again (about 10 s)
def test_parallel_fits_equal_serial_ones(result):
    camp = synthetic_campaign(seed=2, n_training=3, duration_s=6.0, rate_hz=25.0)
    par = paper_comparison(
        camp,
        seeds=(0, 1),
        models=("affine",),
        calibration=LinearProbeCalibration(),
        config=CFG,
        jobs=2,
        quiet=True,
        ablation=("affine",),
    )
    for where in ("models", "ablation"):
        a = (par if where == "models" else par["ablation"])["models"]["affine"]["per_seed"]
        b = (result if where == "models" else result["ablation"])["models"]["affine"]["per_seed"]
        assert [s["evaluation"]["per_speed"]["7"]["rmse"] for s in a] == [
            s["evaluation"]["per_speed"]["7"]["rmse"] for s in b
        ]


def test_markdown_and_files(result, tmp_path):
    md = comparison_markdown(result)
    assert "**(I) At 10 m/s" in md and "| Affine Sym |" in md and "10 -> 14 m/s" in md
    assert "Taps cut the 10 m/s RMSE (affine_vs_affine-nows)" in md
    table2 = md.split("**(II)")[1].split("**(III)")[0]
    table1 = md.split("**(I)")[1].split("**(II)")[0]
    assert "| Affine Sym (dimensional) |" in table2 and "| Affine (dimensional) |" in table2
    assert "(dimensional)" not in table1
    assert "dynamic-pressure scaling" in md
    assert "nan" not in md
    paths = write_comparison(result, tmp_path)
    for key in ("json", "markdown", "b_heatmaps", "rmse_by_speed"):
        assert paths[key].is_file() and paths[key].stat().st_size > 1000
    assert paths["b_heatmaps"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""`tusk allocate bench --model FILE --data RUNS`: problems from a trained model along runs."""

from __future__ import annotations

import json

import pytest

from tusk.cli import main
from tusk.learning import TrainConfig, fit
from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign
from tusk.runs import write_campaign


@pytest.fixture(scope="module")
def model_and_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench_model")
    campaign = synthetic_campaign(seed=3, n_training=2, duration_s=4.0, rate_hz=25.0)
    write_campaign(campaign, root / "data")
    model = fit(
        campaign,
        "affine",
        calibration=LinearProbeCalibration(),
        seed=0,
        quiet=True,
        config=TrainConfig(width=8, max_epochs=2, patience=2),
    )
    return model.save(root / "model.safetensors"), root / "data"


def test_bench_uses_the_model_terms_and_checks_backends_against_box(model_and_data, tmp_path):
    model_path, data = model_and_data
    out = tmp_path / "bench.json"
    status = main(
        [
            "allocate",
            "bench",
            "--model",
            str(model_path),
            "--data",
            str(data),
            "--problems",
            "60",
            "--backends",
            "box,closed-form",
            "--quiet",
            "--json",
            str(out),
        ]
    )
    assert status == 0
    report = json.loads(out.read_text())
    rows = {r["backend"]: r for r in report["results"]}
    assert rows["box"]["max_abs_diff_box"] == 0.0 and rows["box"]["failures"] == 0
    # the unconstrained closed form leaves the box on the position-bound third of the problems
    assert rows["closed-form"]["max_bound_violation"] > 1.0
    # where no bound is active both are the closed form: the distance to it beside the one to box
    assert report["problems"]["no_bound_active"] > 0
    assert rows["closed-form"]["max_abs_diff_closed_form"] < 1e-12
    assert rows["box"]["max_abs_diff_closed_form"] < 1e-9
    assert str(model_path) in json.dumps(report["problems"])


def test_model_file_without_data_is_a_clear_error(model_and_data, capsys):
    model_path, _ = model_and_data
    assert main(["allocate", "bench", "--model", str(model_path), "--quiet"]) == 2
    assert "needs --data" in capsys.readouterr().err


def test_unknown_model_spec_is_named(capsys):
    assert main(["allocate", "bench", "--model", "no_such_file.safetensors", "--quiet"]) == 2
    assert "no_such_file.safetensors" in capsys.readouterr().err

"""``tusk diagnose`` end to end on runs written to disk: the JSON that outside checks rely on,
the report, the augmented model file, and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import runs
from tusk.cli import main
from tusk.residuals import FAMILIES, load_augmented

from .independent_plant import effect, simulate_campaign


@pytest.fixture(scope="module")
def delayed_campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("delayed")
    runs.write_campaign(simulate_campaign(effect("measurement-delay", seed=3), seed=3), root)
    return root


def test_diagnose_writes_json_report_and_augmented_model(delayed_campaign, tmp_path, capsys):
    out_json, report, aug = tmp_path / "d.json", tmp_path / "report", tmp_path / "aug.safetensors"
    code = main(
        [
            "diagnose",
            "linear",
            str(delayed_campaign),
            "--json",
            str(out_json),
            "--report",
            str(report),
            "--augment",
            str(aug),
            "--null",
            "300",
            "--quiet",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "verdict: measurement-delay" in text and "held-out RMSE" in text
    assert "decided by:" in text and "material: at least 10 %" in text
    payload = json.loads(out_json.read_text())
    assert payload["verdict"] == "measurement-delay"
    assert payload["verdict"] in (*FAMILIES, "none")
    e = payload["effects"][0]
    assert {"family", "channels", "parameters", "explained_share", "p_value"} <= set(e)
    assert e["family"] == "measurement-delay" and 0 < e["explained_share"] <= 1
    assert 0 < e["p_value"] <= 0.05 / len(FAMILIES)
    assert set(e["channels"]) <= set(runs.WRENCH)
    for key in ("rmse_before", "rmse_after"):
        assert len(payload[key]["per_channel"]) == 6
        assert np.isfinite(payload[key]["aggregate"])
    assert payload["rmse_after"]["aggregate"] < payload["rmse_before"]["aggregate"]
    assert payload["data"]["runs"] == [r for r in payload["data"]["runs"] if r.startswith("valid")]
    assert payload["data"]["name"] == delayed_campaign.name  # the folder's, not the generator's
    assert any("alpha / (2 m)" in rule for rule in payload["rules"])
    assert payload["servo"] is None  # a clock offset, no servo estimate
    for name in (
        "report.md",
        "residuals.png",
        "spectra.png",
        "correlation.png",
        "scans.png",
        "before_after.png",
    ):
        assert (report / name).stat().st_size > 0
    assert "measurement-delay" in (report / "report.md").read_text()
    model = load_augmented(aug)
    assert model.wrench_shift_s == pytest.approx(e["parameters"]["delay_s"])
    text = (report / "report.md").read_text()
    assert f"data: {delayed_campaign.name}" in text
    assert all(f"- {rule}" in text for rule in payload["rules"])  # the rules, stated
    run = runs.read_campaign(delayed_campaign).runs[-1]
    assert model.predict_run(run).shape == (len(run), 6)


def test_diagnose_says_what_is_missing(tmp_path, capsys):
    camp = simulate_campaign(effect("none"), seed=0, n_train=2, n_diag=0, duration_s=4)
    runs.write_campaign(camp, tmp_path)
    assert main(["diagnose", "linear", str(tmp_path), "--quiet"]) == 2
    assert (
        "no run with a measured wrench outside the model's training data"
        in capsys.readouterr().err
    )


def test_too_few_null_draws_are_refused(delayed_campaign, capsys):
    assert main(["diagnose", "linear", str(delayed_campaign), "--null", "50", "--quiet"]) == 2
    assert "n_null" in capsys.readouterr().err


def test_the_diagnosis_prints_short(delayed_campaign):
    from tusk.residuals import LinearAffineModel, diagnose

    camp = runs.read_campaign(delayed_campaign)
    model = LinearAffineModel().fit(camp.by_role("training"))
    d = diagnose(model, camp.by_role("validation"))
    text = repr(d)
    assert len(text) < 400 and "measurement-delay" in text and "samples=" in text

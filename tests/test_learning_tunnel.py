"""End to end on the virtual tunnel: tusk train without a calibration file calibrates on the
campaign's calibration runs, the model file carries the real AircraftCalibration, and tusk
evaluate needs nothing else."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import cli
from tusk.runs import Campaign, write_campaign

pytest.importorskip("torch")
tunnel = pytest.importorskip("tusk.tunnel")


@pytest.fixture(scope="module")
def small_paper(tmp_path_factory):
    """The quick paper campaign's calibration runs, two training runs and two validation runs."""
    from tusk.tunnel.campaign import paper_specs, simulate_run

    cfg = tunnel.TunnelConfig.coerce(None)
    keep = [
        s
        for s in paper_specs(quick=True)
        if s.role in ("calibration", "training") or s.name in ("val_v10_stage1", "val_v14_stage1")
    ]
    campaign = Campaign("paper-small", [simulate_run(s, cfg, 3) for s in keep], {})
    return write_campaign(campaign, tmp_path_factory.mktemp("paper") / "camp")


@pytest.mark.slow
def test_train_calibrates_and_model_carries_the_calibration(small_paper, tmp_path, capsys):
    from tusk.calibration import AircraftCalibration
    from tusk.learning import load_model
    from tusk.runs import read_campaign

    (tmp_path / "cfg.json").write_text(json.dumps({"width": 16, "max_epochs": 5}))
    model_file = tmp_path / "m.safetensors"
    rc = cli.main(
        [
            "train",
            str(small_paper),
            "--model",
            "affine-sym",
            "--out",
            str(model_file),
            "--config",
            str(tmp_path / "cfg.json"),
            "--quiet",
        ]
    )
    assert rc == 0
    model = load_model(model_file)
    assert isinstance(model.calibration, AircraftCalibration)
    run = read_campaign(small_paper).by_role("validation")[0]
    assert model.observation(run, invalid="nan").shape == (len(run), 13)
    rc = cli.main(
        ["evaluate", str(model_file), str(small_paper), "--json", str(tmp_path / "e.json")]
    )
    assert rc == 0
    result = json.loads((tmp_path / "e.json").read_text())
    assert set(result["per_speed"]) == {"10", "14"}
    assert np.isfinite(result["degradation_pct"]["rmse"])


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::tusk.errors.TuskWarning")  # samples without a flow estimate
def test_embedded_calibration_is_restored_exactly(small_paper, tmp_path):
    from tusk.calibration import calibrate_campaign
    from tusk.learning import TrainConfig, fit, load_model, observation
    from tusk.runs import read_campaign

    campaign = read_campaign(small_paper)
    cal = calibrate_campaign(campaign, method="polynomial", seed=0)
    model = fit(
        campaign,
        "affine-nows",
        calibration=cal,
        config=TrainConfig(width=8, max_epochs=2),
        quiet=True,
    )
    loaded = load_model(model.save(tmp_path / "m.safetensors"))
    run = campaign.by_role("validation")[1]
    np.testing.assert_array_equal(
        loaded.observation(run, invalid="nan"), observation(run, cal, taps=False, invalid="nan")
    )

"""`tusk train --inputs +COLUMN`: a logged channel the model reads after the taps, recorded in
the model file; runs without it are refused with the file and the column named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import runs
from tusk.cli import main
from tusk.learning import TrainConfig, load_model
from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign

pytest.importorskip("torch")

K_N = 0.8  # Fx [N] per (rpm / 1000)^2: the motor's thrust, which no pressure sees


def with_rpm(campaign: runs.Campaign, seed: int) -> runs.Campaign:
    rng = np.random.default_rng(seed)
    out = []
    for run in campaign.runs:
        n = len(run)
        rpm = 3000 + 1500 * np.sin(np.linspace(0, rng.uniform(4, 9), n) + rng.uniform(0, 6))
        fx = run["Fx_n"] + K_N * (rpm / 1000) ** 2
        out.append(run.with_columns(motor_rpm=rpm, Fx_n=fx))
    return runs.Campaign(campaign.name, out, campaign.meta)


@pytest.fixture(scope="module")
def rpm_campaign(tmp_path_factory):
    root = tmp_path_factory.mktemp("rpm")
    camp = with_rpm(synthetic_campaign(seed=5, n_training=3, duration_s=8.0, rate_hz=25.0), 5)
    runs.write_campaign(camp, root / "data")
    LinearProbeCalibration().save(root / "cal.safetensors")
    (root / "cfg.json").write_text(json.dumps({"width": 16, "max_epochs": 40, "patience": 8}))
    return root


def train(root, out, *extra):
    args = ["train", str(root / "data"), "--model", "affine", "--out", str(out), "--quiet"]
    args += ["--calibration", str(root / "cal.safetensors"), "--config", str(root / "cfg.json")]
    return main([*args, *extra])


def test_the_retrained_model_reads_the_channel_and_its_error_falls(rpm_campaign, tmp_path):
    plain, with_ = tmp_path / "plain.safetensors", tmp_path / "rpm.safetensors"
    assert train(rpm_campaign, plain) == 0
    assert train(rpm_campaign, with_, "--inputs", "+motor_rpm") == 0
    model = load_model(with_)
    assert model.extra_inputs == ("motor_rpm",) and model.n_obs == 14
    assert model.obs_names[-1] == "motor_rpm"
    assert model.info["training"]["config"]["extra_inputs"] == ["motor_rpm"]
    errors = {}
    for name, path in (("plain", plain), ("rpm", with_)):
        out = tmp_path / f"{name}.json"
        assert main(["evaluate", str(path), str(rpm_campaign / "data"), "--json", str(out)]) == 0
        errors[name] = json.loads(out.read_text())["overall"]["rmse_per_channel"][0]
    assert errors["rpm"] < 0.7 * errors["plain"]
    with pytest.raises(Exception, match="motor_rpm"):
        model.observation_frame(np.zeros(10), np.zeros(7), 1.2)
    o = model.observation_frame(np.full(10, 50.0), np.zeros(7), 1.2, extra={"motor_rpm": 3e3})
    assert o.shape == (14,) and o[-1] == 3e3


def test_a_column_the_runs_lack_is_named(rpm_campaign, tmp_path, capsys):
    assert train(rpm_campaign, tmp_path / "x.safetensors", "--inputs", "+fan_rpm") == 2
    err = capsys.readouterr().err
    assert "fan_rpm" in err and ".csv" in err and "--inputs" in err
    assert train(rpm_campaign, tmp_path / "x.safetensors", "--inputs", "motor_rpm") == 2
    assert "leading +" in capsys.readouterr().err


def test_data_without_the_models_column_is_refused(rpm_campaign, tmp_path, capsys):
    path = tmp_path / "rpm.safetensors"
    cfg = TrainConfig(width=8, max_epochs=2, patience=2, extra_inputs=("motor_rpm",))
    from tusk.learning import fit

    camp = runs.read_campaign(rpm_campaign / "data")
    fit(camp, "affine", calibration=LinearProbeCalibration(), config=cfg, quiet=True).save(path)
    bare = runs.Campaign("bare", [r.with_columns() for r in camp.runs], camp.meta)
    for r in bare.runs:
        r.data.pop("motor_rpm")
    runs.write_campaign(bare, tmp_path / "bare")
    assert main(["evaluate", str(path), str(tmp_path / "bare")]) == 2
    err = capsys.readouterr().err
    assert "motor_rpm" in err and ".csv" in err and "without it" in err

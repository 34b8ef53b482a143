"""Training, persistence, evaluation, B analysis and the CLI on a synthetic campaign.

The campaign comes from tusk.learning.synthetic: an analytic control-affine plant written with
tusk.runs, independent of the virtual tunnel.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import cli
from tusk.errors import CalibrationError, DimensionError, RunFormatError, TuskWarning
from tusk.learning import (
    TrainConfig,
    b_analysis,
    b_analysis_campaign,
    evaluate,
    fit,
    load_model,
    observation,
    observation_frame,
)
from tusk.learning.synthetic import LinearProbeCalibration, plant, synthetic_campaign
from tusk.runs import CONTROLS, DENSITY, PROBE_PORTS, TAPS, Campaign, Run, write_campaign

pytest.importorskip("torch")

SMALL = TrainConfig(width=16, max_epochs=12, patience=5, batch_size=128)
CAL = LinearProbeCalibration()


@pytest.fixture(scope="module")
def campaign() -> Campaign:
    return synthetic_campaign(seed=5, n_training=5, duration_s=8.0, rate_hz=50.0)


@pytest.fixture(scope="module")
def trained(campaign):
    return fit(campaign, "affine-sym", calibration=CAL, seed=3, config=SMALL, quiet=True)


def _without(campaign: Campaign, role: str | None = None, column: str | None = None) -> Campaign:
    runs = []
    for r in campaign.runs:
        if role is not None and r.role == role:
            continue
        data = {k: v for k, v in r.data.items() if k != column}
        runs.append(Run(data, dict(r.meta), r.path))
    return Campaign(campaign.name, runs, dict(campaign.meta))


# -- observation -----------------------------------------------------------------------
def test_observation_of_run_and_of_one_frame(campaign):
    run = campaign.runs[0]
    o = observation(run, CAL)
    assert o.shape == (len(run), 13)
    np.testing.assert_array_equal(o[:, 6:], run.matrix(TAPS))
    assert np.all(np.abs(o[:, [0, 3]] - 10.0) < 1.0)  # V0, V1 near the 10 m/s of the run
    assert observation(run, CAL, taps=False).shape == (len(run), 6)
    k = 17
    frame = observation_frame(
        run.matrix(PROBE_PORTS)[k], run.matrix(TAPS)[k], run[DENSITY][k], CAL
    )
    np.testing.assert_allclose(frame, o[k], rtol=1e-14)


class _HolesIn(LinearProbeCalibration):
    """A calibration without an estimate (NaN) for every ``every``-th sample."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every

    def flow(self, p, rho):
        out = super().flow(p, rho)
        out[:: self.every, 0] = np.nan
        return out


def test_samples_without_flow_estimate_are_left_out_with_a_warning(campaign):
    from tusk.learning import campaign_arrays

    with pytest.warns(
        TuskWarning, match=r"left out 40 of 2000 training samples .2.00 %. in 5 run"
    ):
        arrays = campaign_arrays(
            campaign, _HolesIn(50), role="training", taps=True, purpose="test"
        )
    assert [len(a.o) for a in arrays] == [392] * 5 and all(a.n_dropped == 8 for a in arrays)
    assert np.isfinite(arrays[0].o).all()
    with pytest.raises(
        CalibrationError, match=r"no flow in 40 of 400 samples .10.0 %, more than 5 %"
    ):
        campaign_arrays(campaign, _HolesIn(10), role="training", taps=True, purpose="test")


def test_onboard_frame_without_flow_estimate_gives_nan(campaign):
    run = campaign.runs[0]
    p, t, rho = run.matrix(PROBE_PORTS)[0], run.matrix(TAPS)[0], run[DENSITY][0]
    o = observation_frame(p, t, rho, _HolesIn(1))
    assert np.isnan(o[0]) and np.isfinite(o[1:]).all()
    with pytest.raises(
        CalibrationError, match="onboard frame: the probe calibration gives non-finite"
    ):
        observation_frame(p, t, rho, _HolesIn(1), invalid="raise")


def test_frame_uses_the_calibrations_single_sample_path(campaign):
    run = campaign.runs[0]
    calls = []

    class WithFlowOne(LinearProbeCalibration):
        def flow_one(self, p, rho):
            calls.append(p.shape)
            return self.flow(p[None, :], np.array([rho]))[0]

    p, t, rho = run.matrix(PROBE_PORTS)[3], run.matrix(TAPS)[3], run[DENSITY][3]
    np.testing.assert_allclose(
        observation_frame(p, t, rho, WithFlowOne()), observation(run, CAL)[3]
    )
    assert calls == [(10,)]


def test_observation_errors_are_clear(campaign):
    run = campaign.runs[0]
    with pytest.raises(CalibrationError, match="no probe calibration"):
        observation(run, None)

    class Broken:
        def flow(self, p, rho):
            return np.zeros((len(p), 5))

    with pytest.raises(DimensionError, match=r"returned shape \(400, 5\), expected \(400, 6\)"):
        observation(run, Broken())

    class NaNs:
        def flow(self, p, rho):
            out = CAL.flow(p, rho)
            out[7, 2] = np.nan
            return out

    with pytest.raises(
        CalibrationError, match="non-finite flow in 1 of 400 samples .first at row 8"
    ):
        observation(run, NaNs())
    with pytest.raises(DimensionError, match="pressures_pa must hold 10"):
        observation_frame(np.zeros(9), np.zeros(7), 1.2, CAL)


# -- training --------------------------------------------------------------------------
def test_training_is_deterministic_for_a_seed(campaign, trained):
    again = fit(campaign, "affine-sym", calibration=CAL, seed=3, config=SMALL, quiet=True)
    for k, v in trained.weights.items():
        np.testing.assert_array_equal(again.weights[k], v)
    other = fit(campaign, "affine-sym", calibration=CAL, seed=4, config=SMALL, quiet=True)
    assert not np.array_equal(other.weights["head_b.weight"], trained.weights["head_b.weight"])


def test_split_is_by_run_and_uses_training_runs_only(campaign, trained):
    t = trained.info["training"]
    names = {r.name for r in campaign.by_role("training")}
    assert set(t["runs_train"]).isdisjoint(t["runs_holdout"])
    assert set(t["runs_train"]) | set(t["runs_holdout"]) == names
    assert len(t["runs_holdout"]) == 1  # 20 % of 5 runs
    assert t["rows_train"] == 4 * 400 and t["rows_holdout"] == 400
    assert 1 <= t["epochs"] <= SMALL.max_epochs and t["best_epoch"] < t["epochs"]


def test_single_training_run_is_split_in_time(campaign):
    one = Campaign("one", [campaign.by_role("training")[0]], {})
    model = fit(one, "affine", calibration=CAL, seed=0, config=SMALL, quiet=True)
    t = model.info["training"]
    assert t["rows_train"] == 320 and t["rows_holdout"] == 80


def test_stride_caps_the_training_rows(campaign):
    cfg = TrainConfig(width=8, max_epochs=2, max_rows=700)
    t = fit(campaign, "affine", calibration=CAL, config=cfg, quiet=True).info["training"]
    assert t["stride"] == 3 and t["rows_train"] + t["rows_holdout"] <= 700


def test_training_learns_the_plant_and_the_prior_balances_B():
    # The taps respond to the right flaperon: without the prior, the affine model explains part
    # of its effect through them and B_Fz,ra shrinks; the true B is a mirror (ratio 1).
    camp = synthetic_campaign(seed=11, n_training=6, duration_s=20.0, rate_hz=25.0)
    cfg = TrainConfig(width=32, max_epochs=60, patience=15)
    models = {
        n: fit(camp, n, calibration=CAL, seed=0, config=cfg, quiet=True)
        for n in ("affine-sym", "affine")
    }
    for m in models.values():
        at10 = evaluate(m, camp)["per_speed"]["10"]
        assert max(at10["nrmse_per_channel"]) < 0.5  # far better than the channel means
    sym, free = (
        b_analysis_campaign(models[n], camp, speed_mps=10) for n in ("affine-sym", "affine")
    )
    fz = 2
    assert sym["symmetry_residual_rel"][fz] < 0.5 * free["symmetry_residual_rel"][fz]
    assert abs(np.log(sym["ratio_fz"])) < 0.5 * abs(np.log(free["ratio_fz"]))


def test_progress_is_shown_unless_quiet(campaign, capsys):
    fit(campaign, "affine-nows", calibration=CAL, config=TrainConfig(width=8, max_epochs=2))
    assert "train affine-nows (seed 0)" in capsys.readouterr().err
    fit(
        campaign,
        "affine-nows",
        calibration=CAL,
        config=TrainConfig(width=8, max_epochs=2),
        quiet=True,
    )
    assert capsys.readouterr().err == ""


def test_constant_control_warns(campaign):
    runs = [r.with_columns(**{CONTROLS[3]: np.zeros(len(r))}) for r in campaign.runs]
    with pytest.warns(TuskWarning, match="u_ru_deg is zero in every training row"):
        fit(
            Campaign("c", runs, {}),
            "affine",
            calibration=CAL,
            config=TrainConfig(width=8, max_epochs=1),
            quiet=True,
        )


# -- bad campaigns ---------------------------------------------------------------------
def test_no_training_runs_fails_clearly(campaign):
    with pytest.raises(RunFormatError, match="no runs with role 'training'.*role.s. validation"):
        fit(_without(campaign, role="training"), "affine", calibration=CAL, quiet=True)


@pytest.mark.parametrize("column", ["Fz_n", "u_ra_deg", "probe1_p3_pa", "ps4_pa"])
def test_missing_column_fails_naming_it(campaign, column):
    with pytest.raises(RunFormatError, match=f"missing required column.s. {column}"):
        fit(_without(campaign, column=column), "affine-sym", calibration=CAL, quiet=True)


def test_model_without_taps_needs_no_tap_columns(campaign):
    camp = campaign
    for tap in TAPS:
        camp = _without(camp, column=tap)
    model = fit(
        camp,
        "unstructured-nows",
        calibration=CAL,
        config=TrainConfig(width=8, max_epochs=2),
        quiet=True,
    )
    assert evaluate(model, camp)["per_speed"]["14"]["rmse"] > 0


def test_unknown_model_and_option_fail_clearly(campaign):
    from tusk.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown model 'afine'.*affine-sym"):
        fit(campaign, "afine", calibration=CAL)
    with pytest.raises(ConfigError, match="'epochs'.*unknown training option"):
        TrainConfig.from_dict({"epochs": 3})
    with pytest.raises(ConfigError, match="sym_delta"):
        TrainConfig(sym_delta=(0.1, 0.1))


# -- persistence -----------------------------------------------------------------------
def test_save_load_reproduces_predictions_and_carries_calibration(campaign, trained, tmp_path):
    path = trained.save(tmp_path / "m.safetensors")
    loaded = load_model(path)
    run = campaign.by_role("validation")[0]
    o = loaded.observation(run)  # through the embedded calibration
    np.testing.assert_array_equal(o, observation(run, CAL))
    u = run.matrix(CONTROLS)
    np.testing.assert_array_equal(loaded.predict(o, u), trained.predict(o, u))
    for a, b in zip(loaded.affine_terms(o), trained.affine_terms(o), strict=True):
        np.testing.assert_array_equal(a, b)
    from tusk.persist import load_arrays

    _, header = load_arrays(path, kind="tusk.wrench-model")
    assert header["conventions"] == "tusk-1"
    assert header["architecture"] == {"width": 16, "depth": 3, "activation": "tanh"}
    assert len(header["normalization"]["o_scale"]) == 13
    assert header["data"]["fingerprint"] == trained.info["data"]["fingerprint"]
    assert header["calibration"]["kind"] == "tusk.synthetic-probe-calibration"
    assert header["scaling"] == "dynamic-pressure" == loaded.scaling  # the default


def test_loading_a_foreign_file_fails_clearly(tmp_path):
    from tusk.errors import ModelFileError

    path = CAL.save(tmp_path / "cal.safetensors")
    with pytest.raises(ModelFileError, match="holds a 'tusk.synthetic-probe-calibration'"):
        load_model(path)
    (tmp_path / "junk.safetensors").write_bytes(b"not a file")
    with pytest.raises(ModelFileError, match="not a tusk safetensors file"):
        load_model(tmp_path / "junk.safetensors")


# -- evaluation and B analysis -----------------------------------------------------------
def test_evaluation_groups_by_speed_and_stage(campaign, trained):
    result = evaluate(trained, campaign)
    assert list(result["per_speed"]) == ["7", "9", "10", "14"]
    g = result["per_speed"]["14"]
    assert set(g["per_stage"]) == {"I", "II"} and len(g["rmse_per_channel"]) == 6
    runs = [r for r in campaign.by_role("validation") if r.meta["tunnel_speed_mps"] == 14]
    o = np.concatenate([observation(r, CAL) for r in runs])
    u = np.concatenate([r.matrix(CONTROLS) for r in runs])
    y = np.concatenate(
        [r.matrix(["Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm"]) for r in runs]
    )
    e = trained.predict(o, u) - y
    assert g["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    np.testing.assert_allclose(g["rmse_per_channel"], np.sqrt(np.mean(e**2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(
        g["nrmse_per_channel"], np.sqrt(np.mean(e**2, axis=0)) / y.std(axis=0)
    )
    r10, r14 = result["per_speed"]["10"]["rmse"], g["rmse"]
    assert result["degradation_pct"]["rmse"] == pytest.approx(100 * (r14 - r10) / r10)


class _PlantModel:
    """The synthetic plant's exact B as a model, for the B analysis."""

    name = "plant"

    def __init__(self, gust_deg: float) -> None:
        self.gust_deg = gust_deg

    def affine_terms(self, o):
        n = len(o)
        alpha = np.linspace(-5, 8, n)
        _, _, A, B = plant(
            np.full(n, 10.0), alpha, np.zeros(n), np.full(n, self.gust_deg), np.zeros((n, 4))
        )
        return A, B


def test_b_analysis_of_a_mirror_symmetric_and_an_asymmetric_plant():
    o = np.zeros((50, 13))
    clean = b_analysis(_PlantModel(0.0), o)
    assert clean["ratio_fz"] == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(clean["symmetry_residual"], 0.0, atol=1e-12)
    gusty = b_analysis(_PlantModel(6.0), o)  # local alpha of the right wing raised by 6 deg
    assert gusty["ratio_fz"] != pytest.approx(1.0, rel=1e-3)
    assert max(gusty["symmetry_residual_rel"]) > 1e-3
    assert np.array(gusty["B_mean"]).shape == (6, 4)


# -- CLI -------------------------------------------------------------------------------
def test_cli_train_and_evaluate(campaign, tmp_path, capsys):
    root = write_campaign(campaign, tmp_path / "camp")
    cal = CAL.save(tmp_path / "cal.safetensors")
    (tmp_path / "cfg.json").write_text(json.dumps({"width": 8, "max_epochs": 3}))
    model_file = tmp_path / "m.safetensors"
    rc = cli.main(
        [
            "train",
            str(root),
            "--model",
            "affine",
            "--out",
            str(model_file),
            "--seed",
            "2",
            "--calibration",
            str(cal),
            "--config",
            str(tmp_path / "cfg.json"),
            "--scaling",
            "none",
            "--json",
            str(tmp_path / "train.json"),
            "--quiet",
        ]
    )
    assert rc == 0 and model_file.is_file()
    train_info = json.loads((tmp_path / "train.json").read_text())
    assert train_info["training"]["seed"] == 2 and train_info["training"]["config"]["width"] == 8
    assert train_info["scaling"] == "none" == load_model(model_file).scaling
    rc = cli.main(["evaluate", str(model_file), str(root), "--json", str(tmp_path / "eval.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "RMSE change 10 -> 14 m/s" in out
    result = json.loads((tmp_path / "eval.json").read_text())
    for speed in ("7", "9", "10", "14"):
        assert np.isfinite(result["per_speed"][speed]["rmse"])
        assert len(result["per_speed"][speed]["rmse_per_channel"]) == 6


def test_evaluate_without_validation_runs_fails_clearly(campaign, trained):
    with pytest.raises(RunFormatError, match="no runs with role 'validation'.*evaluating model"):
        evaluate(trained, _without(campaign, role="validation"))


def test_cli_bad_campaign_exits_with_message(campaign, tmp_path, capsys):
    root = write_campaign(_without(campaign, role="training"), tmp_path / "camp")
    cal = CAL.save(tmp_path / "cal.safetensors")
    rc = cli.main(
        ["train", str(root), "--out", str(tmp_path / "m.safetensors"), "--calibration", str(cal)]
    )
    assert rc == 2
    assert "no runs with role 'training'" in capsys.readouterr().err

"""The tracking experiment: paired rounds, per-model rounds, workers, recorded runs, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.test_tracking import STEADY, fixed_setup, wrench_at
from tusk.cli import main
from tusk.runs import read_campaign, validate_run
from tusk.tracking import ORACLE, tracking_experiment, write_tracking_runs


@pytest.fixture(scope="module")
def setups():
    a = fixed_setup(np.tile(wrench_at(np.array([2.0, -2.0, 0.0, 0.0])), (40, 1)))
    b = fixed_setup(np.tile(wrench_at(np.array([-3.0, 3.0, 1.0, 0.0])), (40, 1)), speed_mps=12.0)
    b.meta["name"], b.meta["stage"] = "fixed12", "I"
    return [a, b]


def test_models_of_one_round_meet_the_same_tunnel_and_rounds_differ(setups):
    res = tracking_experiment(
        {"a": ORACLE, "b": ORACLE}, setups, rounds=2, config=STEADY, quiet=True
    )
    a, b = res["models"]["a"]["per_round"], res["models"]["b"]["per_round"]
    for ra, rb in zip(a, b, strict=True):  # paired: same seeds, same runs
        assert ra["overall"]["rmse"] == rb["overall"]["rmse"]
    assert a[0]["overall"]["rmse"] != a[1]["overall"]["rmse"]  # other noise in another round
    s = res["models"]["a"]["summary"]["overall"]["rmse"]
    assert s["mean"] == pytest.approx(np.mean([r["overall"]["rmse"] for r in a]))
    assert list(a[0]["per_speed"]) == ["10", "12"]
    assert res["rounds"] == 2 and [x["name"] for x in res["setups"]] == ["fixed", "fixed12"]
    assert "runs" not in res


def test_a_list_of_sources_gives_the_model_its_own_rounds(setups):
    res = tracking_experiment(
        {"many": ORACLE, "one": [ORACLE]},
        setups[:1],
        rounds=3,
        config=STEADY,
        quiet=True,
        keep_runs=lambda label, r, run: r == 0,
    )
    assert len(res["models"]["many"]["per_round"]) == 3
    assert len(res["models"]["one"]["per_round"]) == 1
    assert [r.name for r in res["runs"]["many"]] == ["fixed_many_r0"]
    assert res["runs"]["one"][0].meta["tracking"]["round"] == 0


def test_results_do_not_depend_on_the_number_of_workers(setups):
    one = tracking_experiment({"a": ORACLE}, setups, rounds=2, config=STEADY, quiet=True)
    two = tracking_experiment(
        {"a": ORACLE}, setups, rounds=2, config=STEADY, quiet=True, workers=2
    )
    assert one["models"] == two["models"]


def test_recorded_runs_are_a_campaign(tmp_path, setups):
    res = tracking_experiment(
        {"a": ORACLE}, setups, rounds=1, config=STEADY, quiet=True, keep_runs=True
    )
    write_tracking_runs(res["runs"], tmp_path / "runs")
    campaign = read_campaign(tmp_path / "runs")
    assert [r.name for r in campaign.runs] == ["fixed_a_r0", "fixed12_a_r0"]
    for run in campaign.runs:
        validate_run(run)
        assert run.role == "tracking" and run.meta["tunnel_speed_mps"] in (10.0, 12.0)


def test_track_command(tmp_path, capsys):
    out = tmp_path / "track.json"
    rc = main(
        [
            "track",
            "oracle",
            "--speed",
            "10",
            "--stage",
            "II",
            "--quick",
            "--seeds",
            "1",
            "--workers",
            "1",
            "--rate-limit",
            "100",
            "--json",
            str(out),
            "--record",
            str(tmp_path / "runs"),
            "--quiet",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "force tracking, 1 round(s)" in text and "oracle" in text
    res = json.loads(out.read_text())
    assert res["controller"]["limits"]["rate_dps"] == 100.0
    g = res["models"]["oracle"]["summary"]["per_speed"]["10"]["per_stage"]["II"]
    assert 0.0 <= g["saturated_share"]["mean"] <= 1.0 and g["failed_share"]["mean"] == 0.0
    assert read_campaign(tmp_path / "runs").runs[0].name == "track_v10_stage2_oracle_r0"


def test_track_command_errors_name_the_problem(tmp_path, capsys):
    assert main(["track", str(tmp_path / "none.safetensors"), "--speed", "10"]) == 2
    assert "none.safetensors: no such model file" in capsys.readouterr().err
    assert main(["track", "oracle", "--speed", "10", "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err

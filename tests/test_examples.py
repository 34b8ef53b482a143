"""Every example in examples/ and the tutorial run, in their fast mode, and do what they say.

The examples share one small campaign and model (built once here, passed as --data/--model);
each runs in process through its ``main(argv)``. The tutorial runs as a script, as a user would.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def data_and_model(tmp_path_factory):
    from tusk.errors import TuskWarning
    from tusk.learning import TrainConfig, fit
    from tusk.runs import write_campaign
    from tusk.tunnel import simulate_campaign

    root = tmp_path_factory.mktemp("examples")
    campaign = simulate_campaign("paper", quick=True, seed=0, quiet=True)
    write_campaign(campaign, root / "campaign")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TuskWarning)
        model = fit(
            campaign,
            "affine-sym",
            seed=0,
            quiet=True,
            config=TrainConfig(width=16, max_epochs=15, patience=5),
        )
    return root / "campaign", model.save(root / "model.safetensors")


def run_example(name: str, data_and_model, *extra: str, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    data, model = data_and_model
    return module.main(["--quick", "--data", str(data), "--model", str(model), *extra])


def test_allocate_basic():
    subprocess.run([sys.executable, str(EXAMPLES / "allocate_basic.py")], check=True, env=_env())


def test_allocate_model_agrees_across_backends(data_and_model, monkeypatch):
    results = run_example("allocate_model", data_and_model, monkeypatch=monkeypatch)
    assert "box" in results and len(results) >= 3  # the example asserts the agreement itself


def test_compare_backends(data_and_model, monkeypatch):
    table = run_example("compare_backends", data_and_model, monkeypatch=monkeypatch)
    assert table["box"][0] > 0


def test_fly_onboard_writes_a_log_and_its_figure(data_and_model, monkeypatch, tmp_path):
    pytest.importorskip("serial")
    out = run_example(
        "fly_onboard", data_and_model, "--out", str(tmp_path), monkeypatch=monkeypatch
    )
    assert out["stats"].ticks > 50 and len(out["log"]) == out["stats"].ticks
    if out["figure"]:
        assert (tmp_path / "onboard.png").is_file()


def test_fly_onboard_flies_the_controller_file(data_and_model, monkeypatch, tmp_path):
    """--controller FILE is the set-up flown (cut to the device's limits, as tusk onboard
    does), the log's sidecar records it, and the figure draws its limits."""
    pytest.importorskip("serial")
    from tusk.controller import ControllerSetup

    path = tmp_path / "controller.toml"
    ControllerSetup(weights_rule="fixed", lower_deg=-30, upper_deg=20, rate_dps=100).to_toml(path)
    out = run_example(
        "fly_onboard",
        data_and_model,
        "--out",
        str(tmp_path),
        "--controller",
        str(path),
        monkeypatch=monkeypatch,
    )
    flown = out["controller"]
    assert flown.weights_rule == "fixed" and flown.rate_dps == (100.0,) * 4
    assert flown.lower_deg == (-25.0,) * 4 and flown.upper_deg == (20.0,) * 4  # the device's cut
    assert out["log"].meta["controller"] == flown.to_dict()
    log = out["log"]
    from tusk.io.protocol import Status

    live = (log["status"].astype(int) & int(Status.ARMED | Status.FAILSAFE)) == int(Status.ARMED)
    both = live[1:] & live[:-1]  # a failsafe sends trim, which the rate limit does not bound
    dt_s = np.diff(log["seq"]) / log.meta["sample_rate_hz"]  # the allocator's dt
    rate_dps = np.abs(np.diff(log.matrix(["u_la_deg", "u_el_deg"]), axis=0)) / dt_s[:, None]
    assert both.sum() > 50 and rate_dps[both].max() <= 100.0 + 1e-3
    if out["figure"]:
        assert out["figure"]["limits"]["rate_dps"] == [100.0] * 4
        assert out["figure"]["limits"]["upper_deg"] == [20.0] * 4


def test_diagnose_and_fix(data_and_model, monkeypatch):
    out = run_example("diagnose_and_fix", data_and_model, monkeypatch=monkeypatch)
    ba = out["before_after"]
    assert ba.rmse_after["aggregate"] <= ba.rmse_before["aggregate"]
    from tusk.residuals import FAMILIES

    assert out["verdict"] in ("none", *FAMILIES)
    assert (out["tracking"] is None) == (out["actuator"] is None)


def test_import_and_diagnose_reads_the_bag_back(data_and_model, monkeypatch, tmp_path):
    pytest.importorskip("rosbags")
    out = run_example(
        "import_and_diagnose", data_and_model, "--out", str(tmp_path), monkeypatch=monkeypatch
    )
    (result,) = out["results"]
    rates = {c.name: c.rate_hz for c in result.channels}
    assert rates["probe0_p1_pa"] == pytest.approx(100) and rates[
        "air_density_kgm3"
    ] == pytest.approx(10)
    assert np.isfinite(result.run.matrix(["Fz_n", "u_la_deg"])).all()


def _env() -> dict:
    root = str(EXAMPLES.parent)
    path = os.environ.get("PYTHONPATH", "")
    return {
        **os.environ,
        "PYTHONPATH": root + (os.pathsep + path if path else ""),
        "TUSK_EXAMPLES_QUICK": "1",
        "MPLBACKEND": "Agg",
    }


@pytest.mark.slow
def test_tutorial_runs_as_a_script():
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "tutorial.py")],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "verdict:" in done.stdout and "tracking RMSE at 10 m/s" in done.stdout

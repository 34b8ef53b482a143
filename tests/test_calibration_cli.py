"""`tusk calibrate` on a campaign folder and PCF files: table, JSON, calibration, figures."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from tusk import runs
from tusk.calibration import AircraftCalibration, ProbeCalibrator, load_calibration
from tusk.calibration.sphere import synthetic_calibration_runs
from tusk.cli import main

from .test_calibration_pcf import row, write_pcf


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_campaign")
    camp = synthetic_calibration_runs(seed=3, noise_pa=0.5, speeds_mps=(8.0, 12.0))
    camp += synthetic_calibration_runs(seed=4, noise_pa=0.5, speeds_mps=(10.0,), gust=True)
    runs.write_campaign(runs.Campaign("cli", camp), root)
    return root


def test_campaign_mode_writes_calibration_json_and_figures(tmp_path, campaign_dir, capsys):
    pytest.importorskip("matplotlib")
    out, js, figs = tmp_path / "cal.safetensors", tmp_path / "cal.json", tmp_path / "figs"
    argv = [
        "calibrate",
        str(campaign_dir),
        "--out",
        str(out),
        "--method",
        "polynomial",
        "--json",
        str(js),
        "--figures",
        str(figs),
        "--quiet",
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "a rms deg" in text and "V rms %" in text and "gust" in text
    payload = json.loads(js.read_text())
    assert payload["mode"] == "campaign" and payload["method"] == "polynomial"
    clean = payload["evaluation"]["clean"]["probe0"]["points"]
    assert clean["speed_rms_pct"] < 1.0 and clean["alpha_rms_deg"] < 0.3
    assert isinstance(load_calibration(out), AircraftCalibration)
    assert sorted(p.name for p in figs.iterdir()) == [
        "calibration_clean.png",
        "calibration_gust.png",
    ]


def test_run_files_mode(tmp_path, campaign_dir, capsys):
    files = sorted(str(p) for p in campaign_dir.glob("*clean.csv"))
    js = tmp_path / "runs.json"
    argv = ["calibrate", *files, "--method", "polynomial", "--degree", "3", "--json", str(js)]
    assert main([*argv, "--quiet"]) == 0
    assert "clean" in capsys.readouterr().out
    # holds last 1 s: asking for 2 s of steadiness leaves none, and says how to fix it
    assert main([*argv, "--settle-s", "2", "--tol-deg", "0.1", "--quiet"]) == 2
    assert "no steady holds" in capsys.readouterr().err


def test_pcf_mode(tmp_path, capsys):
    rng = np.random.default_rng(0)
    # a synthetic PCF file of a sphere probe: 60 calibration and 10 test points
    from tusk.atmosphere import TORR_PA
    from tusk.calibration.sphere import sphere_pressures_pa

    theta = rng.uniform(0, 15, 70)
    phi = rng.uniform(-180, 180, 70)
    a = np.degrees(np.arctan(np.tan(np.radians(theta)) * np.cos(np.radians(phi))))
    b = np.degrees(np.arctan(np.tan(np.radians(theta)) * np.sin(np.radians(phi))))
    p = sphere_pressures_pa(a, b, 0.68 * TORR_PA) / TORR_PA + rng.normal(0, 1e-4, (70, 5))
    rows = []
    for i in range(70):
        rows.append(
            f"{theta[i]:7.3f}\t{phi[i]:8.3f}\t"
            + "\t".join(f"{x:9.5f}" for x in p[i])
            + f"\t{0.05:9.5f}\t{0.68:9.5f}\t{711.0:9.5f}\t{23.0:6.2f}\t"
        )
    pcf = write_pcf(tmp_path / "S-1_M050.pcf", rows=rows, cal=60, tst=10)
    js = tmp_path / "pcf.json"
    argv = [
        "calibrate",
        str(pcf),
        "--method",
        "polynomial",
        "--out",
        str(tmp_path / "p.st"),
        "--json",
        str(js),
        "--quiet",
    ]
    if importlib.util.find_spec("matplotlib") is not None:
        argv += ["--figures", str(tmp_path / "figs")]
    assert main(argv) == 0
    text = capsys.readouterr().out
    if "--figures" in argv:
        assert (tmp_path / "figs" / "S-1_M050_polynomial.png").is_file()
    assert "S-1_M050.pcf" in text and "q rms %" in text and "medians over files" in text
    payload = json.loads(js.read_text())
    (row_,) = payload["files"]
    assert row_["n_calibration"] == 60 and row_["n_test"] == 10
    assert row_["polynomial"]["alpha_rms_deg"] < 0.1
    assert isinstance(load_calibration(tmp_path / "p.st"), ProbeCalibrator)


def test_bad_input_ends_with_a_clear_error(tmp_path, capsys):
    bad = write_pcf(tmp_path / "bad.pcf", rows=[row(1.0 * i, 0.0) for i in range(7)])
    bad.write_text(bad.read_text().replace("711.34000", "711.3q000", 1))
    assert main(["calibrate", str(bad), "--method", "polynomial", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "line 15" in err and "field 'Ps'" in err
    mixed = [str(bad), str(tmp_path / "run.csv")]
    assert main(["calibrate", *mixed, "--quiet"]) == 2
    assert "mixes .pcf files with other data" in capsys.readouterr().err


def test_help_imports_neither_torch_nor_matplotlib():
    code = (
        "import sys, tusk.cli as c, tusk.calibration\n"
        "try:\n    c.main(['calibrate', '--help'])\nexcept SystemExit:\n    pass\n"
        "print('torch' in sys.modules, 'matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False False"

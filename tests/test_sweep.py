"""``tusk sweep``: the spec is checked before anything runs, a cell is known by its inputs, an
interrupted sweep resumes with only the missing cells, and the executor does not change a
number."""

from __future__ import annotations

import importlib.util
import json
import shutil

import pytest

from tusk.cli import main
from tusk.errors import ConfigError
from tusk.sweep import cell_key, load_spec, run_sweep

TINY = """
[sweep]
quick = true
[grid]
training = ["a", "b"]
seed = [0, 1]
[training.a]
max_epochs = 2
patience = 2
[training.b]
max_epochs = 2
patience = 2
width = 16
"""


def _spec(tmp_path, text: str, name: str = "spec.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("[sweeps]\n", "sweeps", "unknown key"),
        ("[grid]\nmodels = ['affine']\n", "grid.models", "unknown key"),
        ("[grid]\nseed = []\n", "grid.seed", "is empty"),
        ("[sweep]\nquick = true\n", "grid", "no cells"),
        ("[grid]\nmodel = ['affine-foo']\n", "model", "unknown model 'affine-foo'"),
        ("[grid]\ntraining = ['fast']\n", "training", "no [training.fast] table"),
        ("[training.default]\nepochs = 3\n[grid]\n", "training.default.epochs", "unknown key"),
        ("[training.default]\nwidth = -1\n[grid]\n", "training.default", "positive integer"),
        ("[grid]\ncontroller = ['c.toml']\n", "controller", "set sweep.track = true"),
        ("[sweep]\ntrack = true\n[grid]\ncontroller = ['c.toml']\n", "controller", "no such"),
        ("[grid]\nseed = [-1]\n", "grid.seed", "non-negative integer"),
        ("[grid\n", "file", "not valid TOML"),
    ],
)
def test_bad_spec_names_the_file_the_key_and_the_problem(tmp_path, capsys, text, key, problem):
    path = _spec(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_spec(path)
    assert info.value.key == f"{path}: {key}" and problem in info.value.problem
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tusk: error:") and str(path) in err and "\n" not in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_grid_and_listed_cells(tmp_path):
    spec = load_spec(
        _spec(
            tmp_path,
            TINY + "[[cell]]\nmodel = 'affine'\nseed = 5\n[[cell]]\ntraining = 'a'\nseed = 0\n",
        )
    )
    # 2 x 2 grid cells and one new listed cell (the second repeats a grid cell)
    assert len(spec.cells) == 5
    assert spec.swept == ["model", "training", "seed"]
    assert (spec.cells[-1].model, spec.cells[-1].training, spec.cells[-1].seed) == (
        "affine",
        "default",
        5,
    )


def test_a_cell_is_known_by_its_inputs(tmp_path):
    spec = load_spec(_spec(tmp_path, TINY))
    reordered = load_spec(
        _spec(tmp_path, TINY.replace('["a", "b"]', '["b", "a"]').replace("[0, 1]", "[1, 0]"), "r")
    )
    keys = {c: cell_key(spec, c) for c in spec.cells}
    assert len(set(keys.values())) == 4
    assert {c: cell_key(reordered, c) for c in reordered.cells} == keys
    wider = load_spec(_spec(tmp_path, TINY.replace("width = 16", "width = 17"), "w"))
    changed = {c for c in wider.cells if cell_key(wider, c) != keys[c]}
    assert {c.training for c in changed} == {"b"}


def _numbers(result):
    """The cells' and the groups' numbers (not their training times)."""
    groups = [{k: v for k, v in g.items() if k != "train_time_s"} for g in result["groups"]]
    return [(c["axes"], c["numbers"]) for c in result["cells"]], groups


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    spec = load_spec(_spec(root, TINY))
    return spec, root / "out", run_sweep(spec, root / "out", workers=2, quiet=True)


@pytest.mark.slow
def test_interrupted_sweep_resumes_with_the_missing_cells(tiny_sweep):
    spec, out, first = tiny_sweep
    assert first["computed"] == 4 and first["reused"] == 0
    assert {p.name for p in out.glob("sweep_*.png")} == {"sweep_training.png", "sweep_seed.png"}
    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["model", "training", "tunnel", "controller", "n_seeds"]
    assert "val_rmse_10_mean" in header and "val_rmse_10_std" in header
    row = first["groups"][0]
    assert row["n_seeds"] == 2 and len(row["numbers"]["val_rmse_10"]["values"]) == 2
    # a sweep stopped after three cells: the fourth cell's files were never written
    lost = first["cells"][3]["key"]
    (out / "cells" / f"{lost}.json").unlink()
    (out / "models" / f"{lost}.safetensors").unlink()
    again = run_sweep(spec, out, workers=1, quiet=True)
    assert (again["computed"], again["reused"]) == (1, 3)
    assert _numbers(again) == _numbers(first)
    assert (out / "models" / f"{lost}.safetensors").is_file()


@pytest.mark.slow
@pytest.mark.ray
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_sweep_on_ray_gives_the_local_numbers(tiny_sweep, tmp_path, monkeypatch):
    from tusk.executor import make_executor

    spec, out, local = tiny_sweep
    shutil.copytree(out / "data", tmp_path / "data")  # the calibration: computed once
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with make_executor("ray", workers=2) as ray:
        on_ray = run_sweep(spec, tmp_path, executor=ray, quiet=True)
    assert on_ray["executor"]["executor"] == "ray" and on_ray["computed"] == 4
    assert _numbers(on_ray) == _numbers(local)
    assert _numbers(json.loads((tmp_path / "sweep.json").read_text())) == _numbers(local)


def _controllers(tmp_path):
    """Two controller set-up files: the default, and the fixed weights rule."""

    from tusk.controller import ControllerSetup

    ControllerSetup().to_toml(tmp_path / "coefficients.toml")
    ControllerSetup(weights_rule="fixed").to_toml(tmp_path / "fixed.toml")
    return "[sweep]\ntrack = true\n[grid]\ncontroller = ['coefficients.toml', 'fixed.toml']\n"


def test_a_controller_set_up_is_part_of_the_cell(tmp_path, capsys):
    spec = load_spec(_spec(tmp_path, _controllers(tmp_path)))
    assert spec.swept == ["controller"]
    a, b = (cell_key(spec, c) for c in spec.cells)
    assert a != b
    with (tmp_path / "fixed.toml").open("a") as f:
        f.write("# a comment changes no command\n")
    assert cell_key(load_spec(spec.path), spec.cells[1]) == b
    text = (tmp_path / "fixed.toml").read_text().replace('rule = "fixed"', 'rule = "fixd"')
    (tmp_path / "fixed.toml").write_text(text)
    assert main(["sweep", str(spec.path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "fixed.toml" in err and "fixd" in err


@pytest.mark.slow
def test_each_cell_tracks_with_its_controller_set_up(tmp_path):
    text = _controllers(tmp_path).replace("track = true", "track = true\ntrack_s = 2.0")
    text += "[training.default]\nmax_epochs = 2\npatience = 2\n"
    result = run_sweep(load_spec(_spec(tmp_path, text)), tmp_path / "out", workers=2, quiet=True)
    coefficients, fixed = (c["numbers"] for c in result["cells"])
    assert coefficients["val_rmse_10"] == fixed["val_rmse_10"]  # the same model
    assert coefficients["track_rmse"] != fixed["track_rmse"]  # flown by another allocator
    weights = [c["inputs"]["track"]["controller"]["weights"]["rule"] for c in result["cells"]]
    assert weights == ["coefficients", "fixed"]

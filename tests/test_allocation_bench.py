"""The benchmark runner, its problem family and ``tusk allocate bench`` (no timing asserts)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk.allocation.bench import bench_backends, format_report
from tusk.allocation.family import airframe_B, problem_set_from_terms, random_family
from tusk.cli import main
from tusk.errors import AllocationError


def test_family_is_deterministic_and_mixes_active_and_inactive_bounds():
    a, b = random_family(90, seed=3), random_family(90, seed=3)
    assert np.array_equal(a.B, b.B) and np.array_equal(a.y_des, b.y_des)
    from tusk.allocation import allocate_batch

    out = allocate_batch(**a.batch_kwargs())
    assert (out.status[a.kind == "inside"] == "optimal").mean() > 0.9
    assert (out.status[a.kind != "inside"] == "saturated").mean() > 0.9


def test_airframe_B_signs_follow_the_conventions():
    Bm = airframe_B(60.0)
    assert Bm[3, 0] > 0 and Bm[3, 1] > 0  # either flaperon positive: right wing down
    assert Bm[2, 0] < 0 < Bm[2, 1]  # left TE down lifts (Fz < 0), right TE up unloads
    assert Bm[4, 2] < 0 and Bm[5, 3] < 0  # elevator TE down: nose down; rudder TE left: nose left


def test_bench_report_checks_backends_against_box():
    ps = random_family(30, seed=1)
    report = bench_backends(ps, ["box", "closed-form-clip", "nope"])
    rows = {r["backend"]: r for r in report["results"]}
    assert rows["box"]["max_abs_diff_box"] == 0.0 and rows["box"]["failures"] == 0
    assert rows["box"]["batched_per_s"] > 0 and rows["box"]["median_us"] > 0
    assert rows["closed-form-clip"]["max_abs_diff_box"] > 1e-3  # clipping is not optimal
    assert rows["nope"]["error"].startswith("BackendNotFound")
    text = format_report(report)
    assert "box" in text and "error: BackendNotFound" in text


def test_problem_set_from_terms_rejects_bad_terms():
    with pytest.raises(AllocationError, match="terms"):
        problem_set_from_terms(np.zeros((3, 6)), np.zeros((2, 6, 4)))


def test_cli_bench_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(
        [
            "allocate",
            "bench",
            "--problems",
            "20",
            "--backends",
            "box,closed-form",
            "--json",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    report = json.loads(out.read_text())
    assert [r["backend"] for r in report["results"]] == ["box", "closed-form"]
    assert report["problems"]["n"] == 20 and report["problems"]["family"] == "tusk-random-1"
    assert "median us" in capsys.readouterr().out


def test_cli_bench_model_object_path(tmp_path):
    out = tmp_path / "bench.json"
    rc = main(
        [
            "allocate",
            "bench",
            "--model",
            "tests.allocation_problems:tracking_terms",
            "--backends",
            "box",
            "--json",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["problems"]["n"] == 12
    assert report["problems"]["family"] == "tests.allocation_problems:tracking_terms"


def test_cli_bench_errors(capsys):
    assert main(["allocate", "bench", "--backends", "box,nope", "--quiet"]) == 2
    assert "not available here: ['nope']" in capsys.readouterr().err
    assert main(["allocate", "bench", "--model", "model.safetensors", "--quiet"]) == 2
    assert "object path" in capsys.readouterr().err

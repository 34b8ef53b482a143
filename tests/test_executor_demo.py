"""The quick demo on a local Ray of 2 workers writes the numbers of the local pool: every value
of results.json but the timings and the executor's own record."""

from __future__ import annotations

import importlib.util
import json

import pytest

from tusk.cli import main

pytestmark = [
    pytest.mark.slow,  # the quick demo twice: a few minutes of CPU
    pytest.mark.ray,
    pytest.mark.skipif(
        importlib.util.find_spec("ray") is None,
        reason="ray is not installed (pip install 'tusk-control[ray]')",
    ),
]

# Where and how fast it ran: the only entries allowed to differ.
RUN_RECORD = {"executor", "timing_s", "load_average", "wall_time_s", "train_time_s", "cpu_count"}


def numbers(value):
    """``value`` without the run record, anywhere in it."""
    if isinstance(value, dict):
        return {k: numbers(v) for k, v in value.items() if k not in RUN_RECORD}
    if isinstance(value, list):
        return [numbers(v) for v in value]
    return value


def test_quick_demo_results_equal_on_local_and_on_ray(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    results = {}
    for executor in ("local", "ray"):
        out = tmp_path / executor
        argv = ["demo", "--quick", "--out", str(out), "--quiet", "--workers", "2"]
        assert main([*argv, "--executor", executor]) == 0
        results[executor] = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert results["local"]["executor"] == {"executor": "local", "workers": 2}
    assert results["ray"]["executor"] == {"executor": "ray", "workers": 2, "address": "local"}
    assert results["local"]["comparison"]["models"]  # the numbers are there to compare
    assert numbers(results["ray"]) == numbers(results["local"])

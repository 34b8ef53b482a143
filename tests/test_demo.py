"""``tusk demo --quick``: the report's structure, its files, and that every number is finite."""

from __future__ import annotations

import json
import math
import re

import pytest

from tusk.cli import main
from tusk.runs import read_campaign

pytestmark = pytest.mark.slow  # the whole pipeline: about a minute of CPU

SECTIONS = (
    "## The paper's claims in the virtual tunnel",
    "## 1. Probe calibration",
    "## 2. Wrench estimation",
    "**Table I.",
    "**Table II.",
    "**B ratios.",
    "## 3. Force tracking in the virtual tunnel",
    "**Table III.",
    "**Table III-a.",
    "**Table III-b.",
    "**Table IV.",
    "## 4. Residual diagnosis",
    "## 5. Run notes",
)
FIGURES = (
    "calibration_clean",
    "calibration_gust",
    "b_heatmaps",
    "rmse_by_speed",
    "fz_estimation",
    "fz_tracking",
    "tracking_rmse",
    "rmssd",
)
CLAIMS = (
    "taps-affine",
    "taps-unstructured",
    "speed-shift",
    "b-balance",
    "tracking-affine",
    "tracking-unstructured",
    "rmssd-affine",
    "rmssd-unstructured",
)
VERDICTS = {"holds", "holds in direction only", "reversed", "mixed"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    rc = main(["demo", "--quick", "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def _numbers(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)
    elif isinstance(value, list):
        for v in value:
            yield from _numbers(v)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield value


def test_report_has_every_section_table_and_figure(demo):
    text = (demo / "report.md").read_text(encoding="utf-8")
    positions = [text.index(s) for s in SECTIONS]
    assert positions == sorted(positions)  # in this order
    results = json.loads((demo / "results.json").read_text())
    for name in FIGURES:
        png = demo / results["figures"][name]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        assert f"]({png.name})" in text
    for model in ("Affine Sym", "Affine", "Unstructured", "Oracle"):
        assert f"| {model} | 14 |" in text  # a tracking row at the shifted speed
    assert results["timing_s"]["total"] > 0 and "load_average" in results


def test_claims_are_computed_for_each_paper_claim(demo):
    results = json.loads((demo / "results.json").read_text())
    claims = {c["id"]: c for c in results["claims"]}
    assert set(claims) == set(CLAIMS)
    text = (demo / "report.md").read_text(encoding="utf-8")
    for c in claims.values():
        assert c["verdict"] in VERDICTS
        assert f"| {c['claim']} | {c['paper']} | {c['tunnel']} | **{c['verdict']}** |" in text


def test_every_number_is_finite(demo):
    results = json.loads((demo / "results.json").read_text())
    numbers = list(_numbers(results))
    assert len(numbers) > 1000 and all(math.isfinite(x) for x in numbers)
    text = (demo / "report.md").read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("|") and "---" not in line]
    cells = " ".join(rows)
    assert not re.search(r"\b(nan|inf|None)\b", cells, flags=re.IGNORECASE)
    assert len(re.findall(r"-?\d+\.\d+", cells)) > 300


def test_outputs_can_be_read_back(demo):
    campaign = read_campaign(demo / "campaign")
    assert len(campaign.by_role("tracking")) == 8
    runs = read_campaign(demo / "tracking_runs")
    assert len(runs.runs) == 4 * 8  # three models and the oracle, every set-up, round 0
    assert all(r.role == "tracking" and "pred_Fz_n" in r for r in runs.runs)
    assert len(list((demo / "models").glob("*_seed0.safetensors"))) == 5


def test_the_controller_file_it_flew_is_in_the_folder_and_named_by_the_report(demo):
    from tusk.controller import ControllerSetup

    flown = ControllerSetup.from_toml(demo / "controller.toml")
    results = json.loads((demo / "results.json").read_text())
    assert flown.to_dict() == results["tracking"]["controller"] == results["plan"]["controller"]
    assert "the controller set-up `controller.toml`" in (demo / "report.md").read_text()

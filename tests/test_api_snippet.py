"""README's Python API snippet runs as written: it is docs/api_snippet.py, run here verbatim
(README.md carries the same text between the fences under "The Python API")."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = ROOT / "docs" / "api_snippet.py"

pytest.importorskip("torch")


@pytest.mark.slow
def test_the_api_snippet_runs_verbatim_and_writes_only_into_its_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the snippet must not write into the current folder
    ns = runpy.run_path(str(SNIPPET), run_name="__main__")
    assert list(tmp_path.iterdir()) == []
    work = ns["work"]
    assert (work / "campaign" / "campaign.json").is_file() and (work / "controller.toml").is_file()
    assert np.isfinite(ns["rmse"]) and ns["sol"].u.shape == (4,)
    step = ns["step"]
    assert step.u_deg.shape == (4,) and step.status in ("optimal", "saturated")
    assert len(ns["tracked"]) > 0 and np.isfinite(ns["rmse_before"]["aggregate"])


def test_readme_shows_the_snippet_once_it_carries_it():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    marker = "# The Python API end to end"
    assert marker in readme, "README.md's Python API section must be docs/api_snippet.py"
    block = readme[readme.index(marker) :].split("```", 1)[0]
    assert block.strip() == SNIPPET.read_text(encoding="utf-8").strip()

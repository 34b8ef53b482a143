"""Shared fixtures. Tests are deterministic: every random draw takes an explicit seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tusk import runs

SHARED = Path(__file__).resolve().parents[2] / "shared"
AEROPROBE_DIR = SHARED / "data" / "aeroprobe"


def make_run(
    n: int = 20, *, seed: int = 0, role: str | None = "training", extra: dict | None = None
) -> runs.Run:
    """A small valid run with every model column, random values, for format tests."""
    rng = np.random.default_rng(seed)
    data = {runs.TIME: np.arange(n) * 0.01}
    for name in (*runs.PROBE_PORTS, *runs.TAPS, *runs.CONTROLS, *runs.WRENCH):
        data[name] = rng.normal(size=n)
    data.update(extra or {})
    meta = {"role": role} if role else {}
    return runs.Run(data, meta)


@pytest.fixture
def small_run() -> runs.Run:
    return make_run()


@pytest.fixture
def aeroprobe_dir() -> Path:
    if not AEROPROBE_DIR.is_dir():
        pytest.skip(f"real probe files not present at {AEROPROBE_DIR} (../shared is absent)")
    return AEROPROBE_DIR

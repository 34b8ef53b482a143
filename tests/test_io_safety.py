"""The Python safety logic against the shared, hand-written scenarios (the C logic runs the same
ones in test_firmware.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tusk.errors import ConfigError
from tusk.io.device.safety import Safety, SafetyConfig

VECTOR_DIR = Path(__file__).resolve().parents[1] / "firmware" / "vectors"
SCENARIOS = json.loads((VECTOR_DIR / "safety.json").read_text())


def scenario_config() -> SafetyConfig:
    c = SCENARIOS["config"]
    return SafetyConfig(
        tuple(c["lower_deg"]), tuple(c["upper_deg"]), tuple(c["trim_deg"]), c["watchdog_us"]
    )


def state(s: Safety, rc: int) -> list:
    return [rc, s.status, int(s.have_seq), s.last_seq, s.cmd_rejected, *s.output_deg.tolist()]


def run_python(steps) -> list[list]:
    s = Safety(scenario_config())
    out = []
    for event, _ in steps:
        rc = 0
        if event[0] == "cmd":
            code = s.command(
                event[2], [float(v) for v in event[5:9]], event[3], event[1], event[4]
            )
            rc = 0 if code is None else int(code)
        elif event[0] == "poll":
            s.poll(event[1])
        else:
            s.reset_session()
        out.append(state(s, rc))
    return out


def assert_states_equal(got: list[list], expected: list[list]) -> None:
    for i, (g, e) in enumerate(zip(got, expected, strict=True)):
        assert g[:5] == e[:5], f"step {i}: {g} != {e}"
        assert np.array_equal(np.float32(g[5:]), np.float32(e[5:])), f"step {i}: {g} != {e}"


def test_boot_state():
    s = Safety(scenario_config())
    assert_states_equal([state(s, 0)], [SCENARIOS["boot_state"]])


@pytest.mark.parametrize("scenario", SCENARIOS["scenarios"], ids=lambda s: s["name"])
def test_python_safety_follows_the_scenarios(scenario):
    assert_states_equal(run_python(scenario["steps"]), [e for _, e in scenario["steps"]])


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"watchdog_us": 0}, "watchdog_us"),
        ({"trim_deg": (0.0, 0.0, 30.0, 0.0)}, "trim_deg[2]"),
        ({"lower_deg": (1.0, -25.0, -25.0, -25.0)}, "trim_deg[0]"),
        ({"upper_deg": (25.0, 25.0)}, "upper_deg"),
    ],
)
def test_bad_config_is_rejected(kwargs, key):
    with pytest.raises(ConfigError) as info:
        Safety(SafetyConfig(**kwargs))
    assert info.value.key == key

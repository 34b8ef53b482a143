"""The servo model from a diagnosis: the JSON of `tusk diagnose --json` or an augmented model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tusk.allocation.servo import servo_from_file
from tusk.errors import ConfigError

ESTIMATE = {"delay_s": 0.02, "lag_s": 0.031, "rate_dps": 138.0, "backlash_deg": 0.9}


def _diagnosis(tmp_path, effects):
    p = tmp_path / "diag.json"
    p.write_text(json.dumps({"verdict": "effects found", "effects": effects}))
    return p


def test_reads_the_actuator_dynamics_estimate_of_a_diagnosis(tmp_path):
    effects = [
        {"family": "measurement-delay", "parameters": {"delay_s": 0.03}},
        {"family": "actuator-dynamics", "parameters": {**ESTIMATE, "gain_per_channel": [1.0]}},
    ]
    servo = servo_from_file(_diagnosis(tmp_path, effects))
    assert (servo.delay_s, servo.lag_s, servo.rate_dps, servo.backlash_deg) == (
        0.02,
        0.031,
        138.0,
        0.9,
    )
    assert servo.source == "diagnosis: diag.json"


def test_an_unlimited_rate_reads_as_inf(tmp_path):
    effects = [{"family": "actuator-dynamics", "parameters": {**ESTIMATE, "rate_dps": None}}]
    assert math.isinf(servo_from_file(_diagnosis(tmp_path, effects)).rate_dps)


def test_reads_the_term_of_an_augmented_model(tmp_path):
    from tusk.persist import save_arrays

    p = tmp_path / "aug.safetensors"
    terms = [{"family": "actuator-dynamics", "term": {"actuator": ESTIMATE}, "shared": False}]
    save_arrays(p, {"scale": np.ones(6)}, {"terms": terms}, kind="tusk-augmented-model")
    assert servo_from_file(p).lag_s == 0.031


@pytest.mark.parametrize(
    "content, match",
    [
        ({"verdict": "clean", "effects": []}, "no actuator-dynamics estimate.*\\[servo\\]"),
        ({"something": 1}, "no 'effects' list"),
    ],
)
def test_a_diagnosis_without_an_estimate_names_the_file_and_the_fix(tmp_path, content, match):
    p = tmp_path / "d.json"
    p.write_text(json.dumps(content))
    with pytest.raises(ConfigError, match=match) as err:
        servo_from_file(p)
    assert "d.json" in str(err.value) and err.value.key == "servo-from"


def test_a_missing_or_foreign_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        servo_from_file(tmp_path / "absent.json")
    other = tmp_path / "x.safetensors"
    other.write_bytes(b"not a model")
    with pytest.raises(ConfigError, match="neither diagnosis JSON"):
        servo_from_file(other)

"""The paper's claims: verdicts computed from per-seed numbers, and the table formatting."""

from __future__ import annotations

import pytest

from tusk.report.claims import estimation_claims, tracking_claims, verdict
from tusk.report.tables import md_table, ms


@pytest.mark.parametrize(
    "values, paper, expected",
    [
        ([28.0, 26.0, 31.0], (25.0, 30.0), "holds"),
        ([14.0, 13.0], (25.0, 30.0), "holds"),  # within [0.5 x 25, 1.5 x 30]
        ([5.0, 6.0], (25.0, 30.0), "holds in direction only"),
        ([80.0, 90.0], (25.0, 30.0), "holds in direction only"),
        ([-3.0, -1.0], (25.0, 30.0), "reversed"),
        ([4.0, -1.0], (25.0, 30.0), "mixed"),
        ([0.1], None, "holds"),  # no number in the paper: the sign alone
        ([0.0, 1.0], None, "mixed"),
    ],
)
def test_verdicts(values, paper, expected):
    assert verdict(values, paper) == expected


def _seed(rmse10, rmse14, ratio):
    return {
        "evaluation": {"degradation_pct": {"rmse": 100 * (rmse14 / rmse10 - 1)}},
        "b_10": {"ratio_fz": ratio},
    }


def test_estimation_claims_from_a_comparison():
    comparison = {
        "models": {
            "affine-sym": {"per_seed": [_seed(1.0, 1.1, 1.1), _seed(1.0, 1.15, 0.9)]},
            "affine": {"per_seed": [_seed(1.0, 1.2, 3.0), _seed(1.0, 1.3, 4.0)]},
            "unstructured": {"per_seed": [_seed(1.0, 1.5, 2.0), _seed(1.0, 1.4, 2.0)]},
        },
        "tap_reduction_pct": {"affine_vs_affine-nows": {"rmse": {"values": [27.0, 29.0]}}},
    }
    claims = {c["id"]: c for c in estimation_claims(comparison)}
    assert claims["taps-affine"]["verdict"] == "holds"
    assert claims["taps-affine"]["mean"] == pytest.approx(28.0)
    shift = claims["speed-shift"]
    assert shift["values"] == pytest.approx([50.0 - 10.0, 40.0 - 15.0])  # points, per seed
    assert shift["verdict"] == "holds" and shift["sym"] == pytest.approx(12.5)
    assert claims["b-balance"]["verdict"] == "holds"
    assert "taps-unstructured" not in claims  # not in the comparison: not claimed


def _round(fz14, rmssd):
    group = {"rmse_per_channel": [0, 0, fz14, 0, 0, 0], "rmssd_mean_deg": rmssd}
    return {"overall": group, "per_speed": {"14": group}}


def test_tracking_claims_pair_the_rounds():
    tracking = {
        "models": {
            "affine-sym": {"per_round": [_round(0.73, 1.0), _round(0.70, 1.0)]},
            "affine": {"per_round": [_round(1.0, 0.9), _round(1.0, 0.95)]},
        }
    }
    claims = {c["id"]: c for c in tracking_claims(tracking)}
    assert claims["tracking-affine"]["values"] == pytest.approx([27.0, 30.0])
    assert claims["tracking-affine"]["verdict"] == "holds"
    assert claims["rmssd-affine"]["verdict"] == "reversed"  # rougher than Affine
    assert "tracking-unstructured" not in claims


def test_tables_show_the_spread_only_with_several_seeds():
    assert ms({"mean": 1.23456, "std": 0.1, "values": [1.0, 1.4]}) == "1.235 ± 0.100"
    assert ms({"mean": [1.0, 2.0], "std": [0.0, 0.0], "values": [[1.0, 2.0]]}, 1) == "2.000"
    assert md_table(["a", "b"], [["1", "2"]]) == "| a | b |\n|---|---|\n| 1 | 2 |\n"

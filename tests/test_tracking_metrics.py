"""Tracking metrics against hand-computed values, and the set-up helpers."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.errors import RunFormatError
from tusk.runs import CONTROLS, TARGETS, TIME, WRENCH, Campaign, Run
from tusk.tracking import (
    balance_noise_floor,
    campaign_setups,
    group_metrics,
    is_setup,
    paired_reduction,
    summarize_rounds,
    tracking_metrics,
    tunnel_setups,
)
from tusk.tracking.metrics import TRUE


def recorded(
    u, err, *, speed=10.0, stage="I", saturated=None, failed=None, name="r", true_offset=None
) -> Run:
    """A recorded tracking run: commands ``u`` (n, 4), wrench error ``err`` (n, 6)."""
    u, err = np.asarray(u, float), np.asarray(err, float)
    n = len(u)
    target = np.tile(np.arange(1.0, 7.0), (n, 1))
    data = {
        TIME: np.arange(1, n + 1) * 0.01,
        **dict(zip(CONTROLS, u.T, strict=True)),
        **dict(zip(WRENCH, (target + err).T, strict=True)),
        **dict(zip(TARGETS, target.T, strict=True)),
        "alloc_saturated": np.zeros(n) if saturated is None else np.asarray(saturated, float),
        "alloc_failed": np.zeros(n) if failed is None else np.asarray(failed, float),
    }
    if true_offset is not None:
        data.update(zip(TRUE, (target + err - true_offset).T, strict=True))
    return Run(data, {"role": "tracking", "tunnel_speed_mps": speed, "stage": stage, "name": name})


def test_group_metrics_by_hand():
    e1 = np.zeros((3, 6))
    e1[:, 2] = [1.0, -1.0, 2.0]
    e2 = np.zeros((2, 6))
    e2[:, 2] = [0.0, 3.0]
    u1 = np.column_stack([[0.0, 1.0, 2.0], np.zeros(3), np.zeros(3), [0.0, 0.0, 4.0]])
    u2 = np.full((2, 4), 10.0)  # a jump between runs is no successive difference
    m = group_metrics([recorded(u1, e1, saturated=[1, 0, 0]), recorded(u2, e2, failed=[0, 1])])
    fz = np.array([1.0, -1.0, 2.0, 0.0, 3.0])
    assert m["rmse_per_channel"][2] == pytest.approx(np.sqrt(np.mean(fz**2)))
    assert m["rmse_per_channel"][0] == 0.0
    assert m["rmse"] == pytest.approx(np.sqrt(np.sum(fz**2) / (5 * 6)))
    # pooled over the 3 differences within runs: la 1, 1, 0; ru 0, 4, 0
    np.testing.assert_allclose(m["rmssd_deg"], [np.sqrt(2 / 3), 0.0, 0.0, np.sqrt(16 / 3)])
    assert m["rmssd_mean_deg"] == pytest.approx(np.mean(m["rmssd_deg"]))
    assert m["saturated_share"] == pytest.approx(1 / 5)
    assert m["failed_share"] == pytest.approx(1 / 5)
    assert m["n_samples"] == 5 and "floor_rmse" not in m


def test_floor_is_measured_minus_true_where_the_run_has_truth():
    err = np.zeros((4, 6))
    m = group_metrics([recorded(np.zeros((4, 4)), err, true_offset=np.full(6, 0.5))])
    assert m["floor_rmse"] == pytest.approx(0.5)
    np.testing.assert_allclose(m["floor_per_channel"], 0.5)


def test_tracking_metrics_groups_by_speed_and_stage():
    runs = [
        recorded(np.zeros((3, 4)), np.full((3, 6), e), speed=v, stage=s, name=f"{v}{s}")
        for v, s, e in ((10.0, "I", 1.0), (10.0, "II", 3.0), (14.0, "I", 2.0))
    ]
    m = tracking_metrics(runs)
    assert list(m["per_speed"]) == ["10", "14"]
    assert m["per_speed"]["10"]["per_stage"]["II"]["rmse"] == pytest.approx(3.0)
    assert m["per_speed"]["10"]["rmse"] == pytest.approx(np.sqrt(5.0))
    assert m["per_speed"]["14"]["runs"] == ["14.0I"]
    assert m["overall"]["n_samples"] == 9


def test_summaries_and_paired_reductions():
    a = [tracking_metrics([recorded(np.zeros((2, 4)), np.full((2, 6), e))]) for e in (1.0, 2.0)]
    b = [tracking_metrics([recorded(np.zeros((2, 4)), np.full((2, 6), e))]) for e in (2.0, 2.0)]
    s = summarize_rounds(a)
    assert s["overall"]["rmse"]["mean"] == pytest.approx(1.5)
    assert s["overall"]["rmse"]["std"] == pytest.approx(0.5)
    assert s["per_speed"]["10"]["per_stage"]["I"]["rmse"]["values"] == [1.0, 2.0]
    red = paired_reduction(a, b, "rmse_per_channel", index=2, speed="10")
    assert red["values"] == pytest.approx([50.0, 0.0])  # 100 (1 - a / b) per round
    assert red["mean"] == pytest.approx(25.0)


def test_balance_noise_floor_follows_the_config():
    sigma, floor = balance_noise_floor("paper")
    assert sigma[2] == pytest.approx(0.04) and floor == pytest.approx(np.sqrt(np.mean(sigma**2)))
    sigma, floor = balance_noise_floor("ideal")  # no balance noise
    assert floor == 0.0 and not sigma.any()


def test_tunnel_setups_at_paper_and_other_speeds():
    setups = tunnel_setups([14.0, 12.0], stages=("II",), quick=True)
    assert [s.name for s in setups] == ["track_v14_stage2", "track_v12_stage2"]
    assert [s.meta["tunnel_speed_mps"] for s in setups] == [14.0, 12.0]
    assert all(is_setup(s) for s in setups)
    # the target: trim plus lift steps, Fz only
    t = setups[0].matrix(TARGETS)
    assert np.ptp(t[:, 2]) > 1.0 and np.ptp(t[:, [0, 1, 3, 4, 5]], axis=0).max() < 1e-9
    with pytest.raises(RunFormatError, match="no tracking set-up at stage"):
        campaign_setups(Campaign("c", setups), stages=("I",))
    assert not is_setup(recorded(np.zeros((2, 4)), np.zeros((2, 6))))


def test_direction_flips_count_reversals_not_holds():
    from tusk.tracking.metrics import direction_flips_per_s

    u = np.zeros((11, 4))
    u[:, 0] = [0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0]  # bang-bang: 9 reversals in 10 ticks
    u[:, 1] = [0, 1, 2, 2, 2, 3, 4, 5, 6, 7, 8]  # a ramp with holds: none
    u[:, 2] = [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1]  # up, hold, down, hold, up: 2
    flips = direction_flips_per_s(u, rate_hz=10.0)  # 1 s of moves
    assert flips == [9.0, 0.0, 2.0, 0.0]

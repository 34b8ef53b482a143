"""In-vivo calibration of the probe pair on synthetic sphere-probe calibration runs."""

from __future__ import annotations

import numpy as np
import pytest

from tusk import runs
from tusk.calibration import (
    AircraftCalibration,
    calibrate_campaign,
    evaluate_campaign,
    load_calibration,
    steady,
)
from tusk.calibration.sphere import synthetic_calibration_runs
from tusk.errors import CalibrationError, NotFittedError

QUICK_NN = {"max_steps": 8, "width": 8}


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    """A small campaign on disk: clean and gust calibration grids at 8, 10, 12 m/s."""
    root = tmp_path_factory.mktemp("campaign")
    clean = synthetic_calibration_runs(seed=1, noise_pa=0.5)
    gust = synthetic_calibration_runs(seed=2, noise_pa=0.5, gust=True)
    runs.write_campaign(runs.Campaign("synthetic", clean + gust), root)
    return root


@pytest.fixture(scope="module")
def campaign(campaign_dir):
    return runs.read_campaign(campaign_dir)


@pytest.fixture(scope="module")
def poly_cal(campaign):
    return calibrate_campaign(campaign, method="polynomial", seed=0)


def test_holds_are_the_grid_points_after_settling(campaign):
    run = campaign.runs[0]
    holds = steady.find_holds(run)
    assert len(holds) == 25  # the 5 x 5 grid
    t = run["t_s"]
    for h in holds:
        assert np.ptp(run["rig_alpha_deg"][h.start : h.stop]) == 0.0
        # the rig stopped at least settle_s before the hold's first sample
        moving = np.flatnonzero(
            np.abs(np.diff(run["rig_alpha_deg"][: h.start + 1]))
            + np.abs(np.diff(run["rig_beta_deg"][: h.start + 1]))
            > 0
        )
        if moving.size:
            assert t[h.start] - t[moving[-1] + 1] >= steady.SETTLE_S - 1e-9
    grid = {(round(h.alpha_deg), round(h.beta_deg)) for h in holds}
    assert grid == {(a, b) for a in (-10, -5, 0, 5, 10) for b in (-10, -5, 0, 5, 10)}


def test_settling_time_and_tolerance_are_configurable(campaign):
    run = campaign.runs[0]
    assert len(steady.find_holds(run, settle_s=2.0)) == 0  # holds last 1 s
    many = steady.steady_mask(run, settle_s=0.0, tol_deg=0.0).sum()
    fewer = steady.steady_mask(run, settle_s=0.5).sum()
    assert fewer < many
    with pytest.raises(CalibrationError, match="no steady holds"):
        steady.steady_points([run], settle_s=2.0)


def test_heldout_attitudes_are_interior_and_excluded_from_the_fit(campaign, poly_cal):
    held = poly_cal.heldout_attitudes_deg_
    assert len(held) == 5  # 20 % of 25 grid attitudes
    assert np.all(np.abs(held) < 10.0)
    # 3 speeds x 20 remaining attitudes, one point per hold
    assert poly_cal.n_points_ == 60


def test_polynomial_meets_the_targets_on_heldout_points(campaign, poly_cal):
    ev = evaluate_campaign(poly_cal, campaign)
    assert set(ev) == {"clean", "gust"} and not ev["clean"].in_sample
    for probe in ("probe0", "probe1"):
        pts = ev["clean"].stats[probe]["points"]
        assert pts["speed_rms_pct"] < 1.0
        assert pts["alpha_rms_deg"] < 0.3 and pts["beta_rms_deg"] < 0.3
    # the gust disturbs probe 0 (near the vane) more than probe 1, and more than clean air
    g0, g1 = ev["gust"].stats["probe0"]["samples"], ev["gust"].stats["probe1"]["samples"]
    c0 = ev["clean"].stats["probe0"]["samples"]
    assert g0["alpha_rms_deg"] > 2 * g1["alpha_rms_deg"]
    assert g0["alpha_rms_deg"] > 2 * c0["alpha_rms_deg"]


def test_flow_columns_fast_path_and_save_load(tmp_path, campaign):
    cal = calibrate_campaign(campaign, method="nn", seed=0, probe_options=QUICK_NN)
    run = campaign.runs[1]
    p = run.matrix(runs.PROBE_PORTS)[:200]
    rho = runs.air_density(run)[:200]
    flow = cal.flow(p, rho)
    assert flow.shape == (200, 6)
    # V of both probes near the tunnel speed, angles near the rig's
    assert np.allclose(flow[:, [0, 3]], run["tunnel_speed_mps"][:200, None], rtol=0.1)
    for i in (0, 57, 199):
        np.testing.assert_allclose(cal.flow_one(p[i], rho[i]), flow[i], rtol=1e-12, atol=1e-12)
    path = cal.save(tmp_path / "aircraft.safetensors")
    back = load_calibration(path)
    assert isinstance(back, AircraftCalibration)
    np.testing.assert_array_equal(back.flow(p, rho), flow)
    np.testing.assert_array_equal(back.heldout_attitudes_deg_, cal.heldout_attitudes_deg_)


def test_flow_gives_nan_for_a_probe_with_no_spread(poly_cal):
    p = np.tile(sphere_row(), (3, 1))
    p[1, :5] = 2.0  # probe 0 blocked
    flow = poly_cal.flow(p, 1.2)
    assert (
        np.isnan(flow[1, :3]).all()
        and np.isfinite(flow[1, 3:]).all()
        and np.isfinite(flow[0]).all()
    )
    with pytest.raises(CalibrationError, match="below"):
        poly_cal.flow(p, 1.2, on_low_dp="raise")


def sphere_row():
    from tusk.calibration.sphere import sphere_pressures_pa

    return np.concatenate(
        [sphere_pressures_pa(2.0, 1.0, 60.0)[0], sphere_pressures_pa(2.0, 1.0, 60.0)[0]]
    )


def test_campaign_problems_are_explained(campaign):
    with pytest.raises(NotFittedError):
        AircraftCalibration().flow(np.zeros((1, 10)), 1.2)
    training_only = runs.Campaign(
        "t", [runs.Run(dict(campaign.runs[0].data), {"role": "training"})]
    )
    with pytest.raises(CalibrationError, match="no runs with role 'calibration'"):
        calibrate_campaign(training_only, method="polynomial")
    gust_only = runs.Campaign("g", [r for r in campaign.runs if r.meta.get("gust")])
    with pytest.raises(CalibrationError, match="gust active"):
        calibrate_campaign(gust_only, method="polynomial")


def test_campaign_without_holdout_is_scored_in_sample(campaign):
    cal = calibrate_campaign(campaign, method="polynomial", holdout_fraction=0.0)
    assert cal.n_points_ == 75
    ev = evaluate_campaign(cal, campaign)
    assert ev["clean"].in_sample and len(np.unique(ev["clean"].points.hold)) == 75

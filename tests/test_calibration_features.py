"""Probe features against hand-computed values, the dp guard, flow angles and the density law."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.atmosphere import R_DRY_AIR_JKGK, TORR_PA, air_density_kgm3
from tusk.calibration import features
from tusk.errors import CalibrationError, DimensionError


def test_features_match_hand_computed_values():
    # p = [100, 60, 40, 70, 50] Pa: p_max 100, p_min 40, dp 60
    p = np.array([[100.0, 60.0, 40.0, 70.0, 50.0]])
    f = features.probe_features(p)
    assert f.p_max_pa[0] == 100.0 and f.p_min_pa[0] == 40.0 and f.dp_pa[0] == 60.0
    np.testing.assert_allclose(f.cp[0], [0.0, 40 / 60, 1.0, 30 / 60, 50 / 60], rtol=0, atol=1e-15)
    assert f.valid.all()
    # q = 0.5 rho V^2 = 0.5 * 1.2 * 10^2 = 60 Pa -> Cd = 60 / 60 = 1;
    # back V = sqrt(2 * 60 * 1 / 1.2) = 10
    cd = features.cd_from_q(60.0, f.dp_pa)
    assert cd[0] == pytest.approx(1.0)
    assert features.speed_from_cd(cd, f.dp_pa, 1.2)[0] == pytest.approx(10.0)


def test_features_are_invariant_to_scale_and_offset():
    rng = np.random.default_rng(3)
    p = rng.uniform(-20, 120, size=(50, 5))
    base = features.probe_features(p).cp
    np.testing.assert_allclose(features.probe_features(3.7 * p + 11.0).cp, base, atol=1e-12)


def test_treaster_yocum_coefficients_by_hand():
    p = np.array([[100.0, 60.0, 40.0, 70.0, 50.0]])
    c_alpha, c_beta, c_s, d = features.treaster_yocum(p)
    # pbar = (60 + 40 + 70 + 50) / 4 = 55; D = 45
    assert d[0] == pytest.approx(45.0)
    assert c_alpha[0] == pytest.approx((40 - 60) / 45)
    assert c_beta[0] == pytest.approx((50 - 70) / 45)
    assert c_s[0] == pytest.approx(100 / 45)


def test_dp_near_zero_raises_with_rows_named():
    p = np.array([[100.0, 60.0, 40.0, 70.0, 50.0], [5.0, 5.0, 5.2, 5.1, 5.0]])
    with pytest.raises(CalibrationError, match=r"below 1 Pa.*1 of 2 samples \(rows 1") as info:
        features.probe_features(p)
    assert "tunnel is off or a port is blocked" in str(info.value)


def test_dp_near_zero_gives_flagged_nan_never_inf():
    p = np.array([[100.0, 60.0, 40.0, 70.0, 50.0], [5.0, 5.0, 5.0, 5.0, 5.0]])
    f = features.probe_features(p, on_low_dp="nan")
    assert f.valid.tolist() == [True, False]
    assert np.isnan(f.cp[1]).all() and np.isfinite(f.cp[0]).all()
    assert not np.isinf(f.cp).any()


def test_bad_shapes_and_options_are_rejected():
    with pytest.raises(DimensionError, match=r"\(N, 5\)"):
        features.probe_features(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="on_low_dp"):
        features.probe_features(np.ones((1, 5)), on_low_dp="ignore")


def test_flow_angles_from_cone_and_roll():
    alpha, beta = features.flow_angles_deg([10.0, 10.0, 10.0, 0.0], [0.0, 90.0, 180.0, 45.0])
    np.testing.assert_allclose(alpha, [10.0, 0.0, -10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(beta, [0.0, 10.0, 0.0, 0.0], atol=1e-12)
    # theta 20, phi 45: tan(alpha) = tan(20) cos(45)
    a, b = features.flow_angles_deg(20.0, 45.0)
    assert np.tan(np.radians(a)) == pytest.approx(np.tan(np.radians(20.0)) * np.sqrt(0.5))
    assert a == pytest.approx(b)


def test_density_law():
    # ISA sea level: 101325 Pa, 15 C -> 1.2250 kg/m^3 (ICAO Doc 7488)
    assert air_density_kgm3(101325.0, 15.0) == pytest.approx(1.2250, abs=5e-5)
    # a PCF-like state: 711.34 Torr, 23 C
    ps = 711.34 * TORR_PA
    assert air_density_kgm3(ps, 23.0) == pytest.approx(ps / (R_DRY_AIR_JKGK * 296.15))


def test_speed_of_negative_q_is_nan_and_density_checked():
    assert np.isnan(features.speed_from_q(-1.0, 1.2))
    with pytest.raises(CalibrationError, match="density"):
        features.speed_from_q(10.0, 0.0)

"""Airframe physics of the virtual tunnel, measured on the tunnel itself by finite differences.

Clean air (vane removed), no noise, 10 m/s, alpha 2 deg, beta 0; steady states after every lag
has settled. Targets are the UMN Ultra Stick 25e derivatives (REFERENCES.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from tusk import runs
from tusk.tunnel import TunnelConfig, VirtualTunnel
from tusk.tunnel import params as P

V, ALPHA = 10.0, 2.0
CLEAN_AIR = TunnelConfig.preset("ideal").updated({"gust.enabled": False, "air.temp_wander_c": 0.0})


def steady(tunnel: VirtualTunnel, u=(0, 0, 0, 0), alpha=ALPHA, beta=0.0, seconds=3.0) -> dict:
    """Every column at the end of a hold at constant inputs, started at rest there."""
    u = np.asarray(u, dtype=float)
    tunnel.reset(u_deg=u, rig_alpha_deg=alpha, rig_beta_deg=beta)
    n = int(seconds * tunnel.sample_rate_hz)
    out = tunnel.advance(np.tile(u, (n, 1)), alpha, beta)
    return {k: v[-1] for k, v in out.items()}


def wrench(sample: dict) -> np.ndarray:
    return np.array([sample[c] for c in runs.WRENCH])


def coefficients(w: np.ndarray, alpha_deg: float, rho: float) -> dict:
    q_s = 0.5 * rho * V * V * P.WING_AREA_M2
    a = np.radians(alpha_deg)
    lift = -w[2] * np.cos(a) + w[0] * np.sin(a)
    return {
        "CL": lift / q_s,
        "Cl": w[3] / (q_s * P.SPAN_M),
        "Cm": w[4] / (q_s * P.CHORD_M),
        "Cn": w[5] / (q_s * P.SPAN_M),
    }


@pytest.fixture(scope="module")
def tunnel():
    return VirtualTunnel(CLEAN_AIR, speed_mps=V)


@pytest.fixture(scope="module")
def rho(tunnel):
    return steady(tunnel)[runs.DENSITY]


def derivative(tunnel, rho, *, surface=None, h=1.0):
    """Central difference per radian of each coefficient in alpha (surface None) or a surface."""
    if surface is None:
        plus = coefficients(wrench(steady(tunnel, alpha=ALPHA + h)), ALPHA + h, rho)
        minus = coefficients(wrench(steady(tunnel, alpha=ALPHA - h)), ALPHA - h, rho)
    else:
        du = np.zeros(4)
        du[surface] = h
        plus = coefficients(wrench(steady(tunnel, u=du)), ALPHA, rho)
        minus = coefficients(wrench(steady(tunnel, u=-du)), ALPHA, rho)
    return {k: (plus[k] - minus[k]) / np.radians(2 * h) for k in plus}


def test_lift_curve_slope_within_10_percent(tunnel, rho):
    d = derivative(tunnel, rho)
    assert d["CL"] == pytest.approx(4.58, rel=0.10)


@pytest.mark.parametrize("surface", [0, 1])
def test_flaperon_lift_and_roll_power_within_15_percent(tunnel, rho, surface):
    d = derivative(tunnel, rho, surface=surface)
    assert abs(d["CL"]) == pytest.approx(0.608, rel=0.15)
    assert abs(d["Cl"]) == pytest.approx(0.117, rel=0.15)


def test_elevator_and_rudder_power_within_15_percent(tunnel, rho):
    assert derivative(tunnel, rho, surface=2)["Cm"] == pytest.approx(-0.849, rel=0.15)
    assert derivative(tunnel, rho, surface=3)["Cn"] == pytest.approx(-0.181, rel=0.15)


def test_signs_follow_the_conventions(tunnel):
    base = wrench(steady(tunnel))
    step = {i: wrench(steady(tunnel, u=np.eye(4)[i] * 3.0)) - base for i in range(4)}
    assert step[0][3] > 0 and step[1][3] > 0  # +d_la (left TE down), +d_ra (right TE up): Tx > 0
    assert step[0][2] < 0 < step[1][2]  # the left one adds lift, the right one removes it
    assert step[2][4] < 0  # +d_el trailing edge down: nose down
    assert step[3][5] < 0  # +d_ru trailing edge left: nose left
    assert wrench(steady(tunnel, alpha=6.0))[2] < wrench(steady(tunnel, alpha=2.0))[2] < 0


def test_flaperon_columns_mirror(tunnel, rho):
    left, right = (derivative(tunnel, rho, surface=s) for s in (0, 1))
    assert left["CL"] == pytest.approx(-right["CL"], rel=1e-6)
    assert left["Cl"] == pytest.approx(right["Cl"], rel=1e-6)


def test_stall_peak_and_plateau(tunnel, rho):
    alphas = np.arange(0.0, 24.5, 1.0)
    cl = np.array(
        [coefficients(wrench(steady(tunnel, alpha=a, seconds=2.0)), a, rho)["CL"] for a in alphas]
    )
    peak = int(np.argmax(cl))
    assert 0.9 <= cl[peak] <= 1.15
    assert 12.0 <= alphas[peak] <= 16.0
    post = cl[alphas >= 18]
    assert post.max() < cl[peak] and post.min() > 0.85 * cl[peak]  # flat plateau, no collapse
    linear = TunnelConfig.preset("ideal").updated({"gust.enabled": False, "airframe.stall": False})
    no_stall = VirtualTunnel(linear, speed_mps=V)
    cl_lin = coefficients(wrench(steady(no_stall, alpha=20.0)), 20.0, rho)["CL"]
    assert cl_lin > 1.4  # the switch removes the stall


def test_drag_polar_and_surface_drag(tunnel, rho):
    q_s = 0.5 * rho * V * V * P.WING_AREA_M2
    drags = []
    for a in (0.0, 4.0, 8.0):
        w = wrench(steady(tunnel, alpha=a))
        ar = np.radians(a)
        cl = (-w[2] * np.cos(ar) + w[0] * np.sin(ar)) / q_s
        cd = (-w[0] * np.cos(ar) - w[2] * np.sin(ar)) / q_s
        drags.append(cd)
        assert cd == pytest.approx(P.CD0 + P.POLAR_K * (cl - P.POLAR_CL_MIN_DRAG) ** 2, rel=0.08)
    assert drags[0] < drags[2]
    base = wrench(steady(tunnel))
    for i in range(4):  # any deflection adds drag: Fx more negative, either sign
        for sign in (1, -1):
            assert wrench(steady(tunnel, u=sign * 15.0 * np.eye(4)[i]))[0] < base[0] - 1e-3


def test_control_power_fades_at_large_deflection(tunnel):
    base = wrench(steady(tunnel))[4]
    small = (wrench(steady(tunnel, u=(0, 0, 5, 0)))[4] - base) / 5
    large = (wrench(steady(tunnel, u=(0, 0, 25, 0)))[4] - base) / 25
    assert 0.75 < large / small < 0.95


def test_right_taps_respond_to_the_right_flaperon_only_on_their_wing(tunnel):
    base = steady(tunnel)
    right = steady(tunnel, u=(0, 10, 0, 0))  # right trailing edge up
    left = steady(tunnel, u=(10, 0, 0, 0))
    taps = list(runs.TAPS)
    d_right = np.array([right[c] - base[c] for c in taps])
    d_left = np.array([left[c] - base[c] for c in taps])
    assert np.abs(d_right).min() > 1.0  # every tap moves by more than a pascal
    assert np.abs(d_left).max() < 0.5 * np.abs(d_right).min()
    # trailing edge up unloads the section: more pressure on the upper taps, less on the lower
    upper = [i for i, t in enumerate(P.TAPS) if t[2] > 0]
    lower = [i for i, t in enumerate(P.TAPS) if t[2] < 0]
    assert (d_right[upper] > 0).all() and (d_right[lower] < 0).all()


def test_probes_see_upwash_of_about_ten_percent(tunnel):
    sample = steady(tunnel, alpha=8.0)
    for p in (0, 1):
        excess = sample[f"true_probe{p}_alpha_deg"] - 8.0
        assert 0.05 * 8.0 < excess < 0.2 * 8.0
    off = VirtualTunnel(CLEAN_AIR.updated({"probes.upwash": False}), speed_mps=V)
    assert steady(off, alpha=8.0)["true_probe0_alpha_deg"] == pytest.approx(8.0, abs=1e-9)


def test_probe_ports_follow_the_flow_angles(tunnel):
    up = steady(tunnel, alpha=8.0)
    side = steady(tunnel, alpha=0.0, beta=6.0)
    for p in (0, 1):
        ports = [f"probe{p}_p{i}_pa" for i in range(1, 6)]
        assert up[ports[2]] > up[ports[1]]  # positive alpha: lower port above upper
        assert side[ports[4]] > side[ports[3]]  # positive beta (wind from the right): right port
        q = 0.5 * up[runs.DENSITY] * V * V
        assert up[ports[0]] == pytest.approx(q, rel=0.05)  # centre port near stagnation

"""The gust vane: where it disturbs, and its bluff-body shedding frequency."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from tusk import runs
from tusk.tunnel import TunnelConfig, VirtualTunnel
from tusk.tunnel import params as P

FS = 100.0


def run(config, *, yaw, stage=0.05, alpha=4.0, speed=10.0, seed=5):
    yaw = np.asarray(yaw, dtype=float)
    tunnel = VirtualTunnel(config, seed=seed, speed_mps=speed, sample_rate_hz=FS)
    tunnel.reset(rig_alpha_deg=alpha, gust_yaw_deg=yaw[0], gust_x_m=stage)
    return tunnel.advance(np.zeros((len(yaw), 4)), alpha, 0.0, yaw, stage)


def spread(out, columns, skip=300):
    return np.array([out[c][skip:].std() for c in columns])


@pytest.fixture(scope="module")
def oscillating():
    t = np.arange(int(30 * FS)) / FS
    return run("paper", yaw=20 * np.sin(2 * np.pi * 0.7 * t))


def test_vane_disturbs_probe_0_and_right_taps_more_than_probe_1(oscillating):
    right = spread(oscillating, runs.probe_ports(0))
    left = spread(oscillating, runs.probe_ports(1))
    taps = spread(oscillating, runs.TAPS)
    assert right.mean() > 4 * left.mean()
    assert taps[:4].mean() > 3 * left.mean()  # the near-tip taps
    assert np.median(taps) > 2 * left.mean()
    assert oscillating["Tx_nm"][300:].std() > 0.005  # the right wing's lift changes: roll


def test_parked_vane_leaves_both_probes_alike():
    out = run("paper", yaw=np.zeros(2000))
    right, left = spread(out, runs.probe_ports(0)), spread(out, runs.probe_ports(1))
    assert right.mean() < 1.5 * left.mean()


def test_switching_the_vane_off_removes_its_field():
    t = np.arange(1500) / FS
    out = run(
        TunnelConfig.preset("paper").updated({"gust.enabled": False}),
        yaw=20 * np.sin(2 * np.pi * 0.7 * t),
    )
    right, left = spread(out, runs.probe_ports(0)), spread(out, runs.probe_ports(1))
    assert right.mean() < 1.3 * left.mean()
    assert out["probe0_p1_pa"].mean() == pytest.approx(out["probe1_p1_pa"].mean(), abs=1.5)


@pytest.mark.parametrize(("psi", "speed"), [(35.0, 10.0), (50.0, 10.0), (-40.0, 12.0)])
def test_bluff_shedding_peak_at_strouhal_015(psi, speed):
    out = run("paper", yaw=np.full(4000, psi), speed=speed)
    expected = 0.15 * speed / (P.VANE_CHORD_M * np.sin(np.radians(abs(psi))))
    for column in ("probe0_p4_pa", "ps0_pa"):
        x = out[column][500:] - out[column][500:].mean()
        f, power = welch(x, fs=FS, nperseg=1024)
        band = f > 1.0  # above the slow wander of the wake
        peak = f[band][np.argmax(power[band])]
        assert peak == pytest.approx(expected, rel=0.15), column


def test_no_shedding_below_onset():
    out = run("paper", yaw=np.full(3000, 12.0))
    x = out["probe0_p4_pa"][500:]
    quiet = run(
        TunnelConfig.preset("paper").updated({"gust.shedding": False}), yaw=np.full(3000, 12.0)
    )
    assert x.std() == pytest.approx(quiet["probe0_p4_pa"][500:].std(), rel=0.05)
    shedding = run("paper", yaw=np.full(3000, 35.0))
    assert shedding["probe0_p4_pa"][500:].std() > 3 * x.std()

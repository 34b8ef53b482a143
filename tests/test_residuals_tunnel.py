"""Representative cases in the virtual tunnel (its own physics: unsteady lift, fading control
power, gust vane, sting mode of the balance), with the least-squares base model on raw
pressures so that no probe calibration or network training is needed. The full study (every
family, two strengths, a trained affine-sym model) is benchmarks/diagnose_study.py."""

from __future__ import annotations

import dataclasses

import pytest

tunnel = pytest.importorskip("tusk.tunnel")

from tusk.residuals import LinearAffineModel, Settings, before_after, diagnose  # noqa: E402

pytestmark = pytest.mark.slow


def tunnel_runs(family: str | None, seed: int = 0):
    cfg = tunnel.TunnelConfig.preset("clean")
    if family:
        cfg = cfg.with_effect(family, 1.0)
    specs = tunnel.paper_specs()
    train = [dataclasses.replace(s, duration_s=30.0) for s in specs if s.role == "training"][:2]
    val = [dataclasses.replace(s, duration_s=15.0) for s in specs if s.role == "validation"][:6]
    made = [tunnel.simulate_run(s, cfg, seed) for s in train + val]
    return made[:2], made[2:], cfg


def diagnosis(family):
    train, val, cfg = tunnel_runs(family)
    model = LinearAffineModel().fit(train)
    d = diagnose(model, val, settings=Settings(max_effects=1, n_null=300))
    return d, before_after(d), cfg


def test_clean_tunnel_gives_none():
    # the clean tunnel still has unsteady lift, fading control power and a 40 Hz balance: real
    # but small, or not servo dynamics; none of them may be reported
    d, ba, _ = diagnosis(None)
    assert d.verdict == "none"


def test_clock_offset_in_the_tunnel():
    d, ba, cfg = diagnosis("measurement-delay")
    assert d.verdict == "measurement-delay"
    truth = cfg.measurement_delay.delay_s * cfg.measurement_delay.strength
    assert d.effects[0].finding.parameters["delay_s"] == pytest.approx(truth, abs=0.005)
    assert ba.rmse_after["aggregate"] < ba.rmse_before["aggregate"]


def test_servo_dynamics_in_the_tunnel():
    d, ba, cfg = diagnosis("actuator-dynamics")
    assert d.verdict == "actuator-dynamics"
    p = d.effects[0].finding.parameters
    a = cfg.actuator_dynamics
    # the tunnel's servo (20 ms delay, 30 ms lag, 150 deg/s, 1 deg backlash, 0.2 deg deadband)
    # is seen through the flaperons' unsteady lift, which adds lag of its own
    assert a.delay_s <= p["delay_s"] + p["lag_s"] <= 2.5 * (a.delay_s + a.lag_s)
    assert ba.rmse_after["aggregate"] < ba.rmse_before["aggregate"]

"""The diagnosis on data tusk did not make: the independent plant (tests/independent_plant.py),
its own aerodynamics, one undeclared effect at a time, a least-squares base model trained on the
same kind of data."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.residuals import LinearAffineModel, Settings, before_after, diagnose
from tusk.residuals.candidates.periodic import SENSOR_LINE_DB
from tusk.runs import Run

from .independent_plant import Effects, effect, simulate_campaign

SEED = 1


def run(effects: Effects, *, seed: int = SEED, max_effects: int = 1):
    camp = simulate_campaign(effects, seed=seed)
    model = LinearAffineModel().fit(camp.by_role("training"))
    d = diagnose(
        model,
        camp.by_role("validation"),
        settings=Settings(seed=seed, max_effects=max_effects, n_null=300),
    )
    return d, before_after(d)


def first(d):
    tested = [(f.family, round(f.share, 3), f.p_value) for f in d.steps[0].values()]
    assert d.effects, f"verdict none; step 0: {tested}"
    return d.effects[0].finding.parameters


@pytest.mark.parametrize("seed", [1, 2])
def test_clean_plant_gives_none(seed):
    d, ba = run(effect("none"), seed=seed)
    assert d.verdict == "none" and d.effects == []
    np.testing.assert_allclose(
        ba.rmse_after["per_channel"], ba.rmse_before["per_channel"], rtol=1e-12
    )  # nothing added


def found(name: str, family: str, klass: str = "model-term"):
    """Diagnose the plant with effect ``name``; the verdict must be ``family`` of ``klass``."""
    e = effect(name, seed=SEED)
    d, ba = run(e)
    assert d.verdict == family
    assert d.effects[0].finding.klass == klass
    return e, first(d), d, ba


def check_rmse(d, ba):
    before, after = ba.rmse_before, ba.rmse_after
    assert after["aggregate"] < before["aggregate"]
    for name in d.effects[0].channels:
        c = before["channels"].index(name)
        assert after["per_channel"][c] < before["per_channel"][c], name


def test_servo_delay_and_lag():
    e, p, d, ba = found("actuator-dynamics", "actuator-dynamics")
    assert p["delay_s"] == pytest.approx(e.servo_delay_s, abs=0.004)
    assert p["lag_s"] == pytest.approx(e.servo_lag_s, rel=0.15)
    check_rmse(d, ba)


@pytest.mark.parametrize(
    "name, key, truth",
    [
        ("actuator-rate", "rate_dps", "servo_rate_dps"),
        ("actuator-backlash", "backlash_deg", "servo_backlash_deg"),
    ],
)
def test_servo_rate_limit_and_backlash(name, key, truth):
    e, p, d, ba = found(name, "actuator-dynamics")
    assert p[key] == pytest.approx(getattr(e, truth), rel=0.1)
    check_rmse(d, ba)


def test_tubing_lag():
    e, p, d, ba = found("sensor-dynamics", "sensor-dynamics")
    # per-port lags 0.7-1.3 x the nominal; the model, trained on the lagged probes, leans on
    # the taps, and noise in dp/dt biases the estimate low (errors in variables)
    assert 0.5 * e.tubing_lag_s < p["lag_s"] < 1.2 * e.tubing_lag_s
    check_rmse(d, ba)


def test_clock_offset_is_not_taken_for_servo_lag():
    e, p, d, ba = found("measurement-delay", "measurement-delay", "measurement-artefact")
    assert p["delay_s"] == pytest.approx(e.wrench_delay_s, abs=0.003)
    # the trap was there: servo dynamics alone explain much of it too
    assert d.steps[0]["actuator-dynamics"].share > 0.3
    # nor for tubing lag: a wrench that lags the pressures gives a negative lag, not reported
    sensor = d.steps[0]["sensor-dynamics"]
    assert sensor.parameters["lag_s"] < 0 and "negative" in sensor.unresolved
    check_rmse(d, ba)


def test_control_nonlinearity():
    e, p, d, ba = found("control-nonlinearity", "control-nonlinearity")
    eff = p["effectiveness"]
    for surface in ("la", "el", "ru"):  # d_ra also drives the taps, which the model leans on
        assert eff[surface]["at_plus_20deg"] == pytest.approx(1 - e.softening, abs=0.08)
    check_rmse(d, ba)


def test_ordinary_fading_is_not_reported():
    # 10 % of the control power lost at 20 deg, alike up and down: what every surface does (the
    # tunnel's tanh fading, 0.90); it explains a material share, the estimate says what it is
    d, _ = run(Effects(softening=0.10))
    f = d.steps[0]["control-nonlinearity"]
    assert f.parameters["odd_effectiveness_at_20deg"] == pytest.approx(0.90, abs=0.03)
    assert f.parameters["set_aside_share"] > 0.1  # the odd part was material by its share
    assert f.parameters["part"] == "even"  # tested on its own: the plant has no even part
    assert d.verdict == "none"
    assert any("ordinary fading" in n for n in d.notes)


def test_unused_channel_is_named():
    _, p, d, ba = found("unused-channel", "unused-channel")
    assert p["column"] == "motor_rpm"
    # references of the flow state (rig attitude, tunnel speed) are not candidates by default
    assert "rig_alpha_deg" not in p["columns_tested"]
    assert "Fx_n" in d.effects[0].channels
    check_rmse(d, ba)


def test_periodic_disturbance():
    e, p, d, ba = found("periodic", "periodic", "measurement-artefact")
    assert p["frequency_hz"] == pytest.approx(e.periodic_hz, abs=0.05)
    assert p["amplitude"]["Fz_n"] == pytest.approx(e.periodic_n, rel=0.2)
    check_rmse(d, ba)


def test_a_line_the_sensors_carry_is_flow_not_a_vibration():
    # the same periodic load, but now the probes see the flow oscillate at that frequency
    e = effect("periodic", seed=SEED)
    camp = simulate_campaign(e, seed=SEED)
    model = LinearAffineModel().fit(camp.by_role("training"))

    def flow_oscillates(run):
        data = dict(run.data)
        wave = np.sin(2 * np.pi * e.periodic_hz * data["t_s"])
        for c in (c for c in run.columns if c.startswith("probe")):
            data[c] = data[c] + 0.1 * np.std(data[c]) * wave
        return Run(data, dict(run.meta))

    settings = Settings(seed=SEED, max_effects=1)
    clean = diagnose(model, camp.by_role("validation"), settings=settings)
    seen = diagnose(
        model, [flow_oscillates(r) for r in camp.by_role("validation")], settings=settings
    )
    assert clean.verdict == "periodic"
    assert clean.effects[0].finding.parameters["observation_line_db"] < SENSOR_LINE_DB
    f = seen.steps[0]["periodic"]
    assert f.parameters["frequency_hz"] == pytest.approx(e.periodic_hz, abs=0.05)
    assert f.parameters["observation_line_db"] >= SENSOR_LINE_DB and f.line_db >= 10
    assert seen.verdict == "none"
    assert any("the flow oscillates" in n for n in seen.notes)


def test_drift_is_a_per_run_nuisance():
    e, p, d, ba = found("drift", "drift", "per-run-nuisance")
    # per run a random sign and 0.6-1.0 of the rate: the median |rate| is 0.8 of it
    assert p["rate_per_s"]["Fz_n"] == pytest.approx(0.8 * e.drift_n_per_s, rel=0.35)
    check_rmse(d, ba)


def test_two_effects_are_found_in_order_of_what_they_explain():
    e = Effects(servo_delay_s=0.012, servo_lag_s=0.045, periodic_hz=7.7, periodic_n=0.3)
    d, ba = run(e, max_effects=3)
    families = [x.family for x in d.effects]
    assert families[:2] == ["actuator-dynamics", "periodic"]
    shares = [x.finding.share for x in d.effects]
    assert shares == sorted(shares, reverse=True)
    assert [s["rmse"]["aggregate"] for s in ba.steps] == sorted(
        (s["rmse"]["aggregate"] for s in ba.steps), reverse=True
    )
    assert np.isfinite(ba.rmse_after["aggregate"])

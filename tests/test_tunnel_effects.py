"""Effect switches: each changes what it should and nothing else; the servo step response."""

from __future__ import annotations

import numpy as np
import pytest

from tusk import runs
from tusk.tunnel import COLUMNS, TunnelConfig, VirtualTunnel
from tusk.tunnel import schedules as sch

PRESSURES = (*runs.PROBE_PORTS, *runs.TAPS)
WRENCH = runs.WRENCH
LOGGED = (runs.AIR_TEMP, "motor_rpm", runs.DENSITY)


def inputs(n: int, fs: float, seed: int = 0) -> tuple:
    return sch.random_inputs(n, fs, seed)


def simulate(config, n=2000, fs=100.0, *, seed=11, schedule=None, speed=10.0):
    u, alpha, beta, yaw, stage = schedule if schedule is not None else inputs(n, fs)
    tunnel = VirtualTunnel(config, seed=seed, speed_mps=speed, sample_rate_hz=fs)
    tunnel.reset(
        u_deg=u[0],
        rig_alpha_deg=alpha[0],
        rig_beta_deg=beta[0],
        gust_yaw_deg=yaw[0],
        gust_x_m=stage[0],
    )
    return tunnel.advance(u, alpha, beta, yaw, stage)


def same(a: dict, b: dict, columns) -> bool:
    return all(np.array_equal(a[c], b[c]) for c in columns)


def changed(a: dict, b: dict, columns) -> bool:
    return all(not np.allclose(a[c], b[c], rtol=0, atol=1e-9) for c in columns)


def others(*groups) -> list[str]:
    excluded = {c for g in groups for c in g}
    return [c for c in COLUMNS if c not in excluded]


CLEAN = TunnelConfig.preset("clean")
IDEAL = TunnelConfig.preset("ideal")


def test_actuator_dynamics_is_a_filter_on_the_command_only():
    fs = 400.0
    sched = inputs(4000, fs)
    lagged = simulate(CLEAN.with_effect("actuator-dynamics"), fs=fs, schedule=sched)
    applied = np.column_stack(
        [
            lagged[c]
            for c in ("applied_la_deg", "applied_ra_deg", "applied_el_deg", "applied_ru_deg")
        ]
    )
    assert np.abs(applied - sched[0]).max() > 5.0  # the servo visibly lags the command
    # the same tunnel driven by the lagged deflections as ideal commands: everything else equal
    replay = simulate(CLEAN, fs=fs, schedule=(applied, *sched[1:]))
    rest = others(runs.CONTROLS)
    worst = max(np.abs(lagged[c] - replay[c]).max() for c in rest)
    assert worst < 1e-9


def slow_rig(n: int, fs: float) -> tuple:
    """Rig sweeps only (commands at trim, vane parked): pressure content well below 1 / tau."""
    rng = np.random.default_rng(2)
    alpha = sch.rig_response(sch.smooth_random(rng, n, 1 / fs, -6.0, 10.0, corner_hz=0.3), 1 / fs)
    return np.zeros((n, 4)), alpha, np.zeros(n), np.zeros(n), np.zeros(n)


def test_sensor_dynamics_lags_pressures_only():
    fs = 400.0
    sched = inputs(4000, fs)
    base = simulate(IDEAL, fs=fs, schedule=sched)
    tubes = simulate(IDEAL.with_effect("sensor-dynamics"), fs=fs, schedule=sched)
    assert changed(base, tubes, PRESSURES)
    assert same(base, tubes, others(PRESSURES))
    sched = slow_rig(4000, fs)
    base = simulate(IDEAL, fs=fs, schedule=sched)
    tubes = simulate(IDEAL.with_effect("sensor-dynamics"), fs=fs, schedule=sched)
    assert changed(base, tubes, PRESSURES)
    assert same(base, tubes, others(PRESSURES))
    cfg = IDEAL.sensor_dynamics
    for column, tau in (
        ("probe0_p5_pa", cfg.probe_tau_s[4]),
        ("probe1_p5_pa", cfg.probe_tau_s[9]),
    ):
        lag = estimate_delay(base[column], tubes[column], fs)
        assert lag == pytest.approx(tau + cfg.delay_s, rel=0.2), column


def estimate_delay(x: np.ndarray, y: np.ndarray, fs: float) -> float:
    """Delay of y behind x [s] by least squares on a fine shift grid (linear interpolation)."""
    t = np.arange(len(x)) / fs
    shifts = np.arange(0.0, 0.05, 0.0005)
    err = [np.mean((np.interp(t[200:] - s, t, x) - y[200:]) ** 2) for s in shifts]
    return float(shifts[int(np.argmin(err))])


def test_sensor_dynamics_strength_scales_the_lag():
    fs = 400.0
    sched = slow_rig(3000, fs)
    base = simulate(IDEAL, fs=fs, schedule=sched)
    lags = [
        estimate_delay(
            base["probe1_p5_pa"],
            simulate(IDEAL.with_effect("sensor-dynamics", s), fs=fs, schedule=sched)[
                "probe1_p5_pa"
            ],
            fs,
        )
        for s in (1.0, 2.0)
    ]
    assert lags[1] == pytest.approx(2 * lags[0], rel=0.15)


def test_measurement_delay_shifts_the_balance_stream_only():
    base = simulate(IDEAL)
    late = simulate(IDEAL.with_effect("measurement-delay", 1.0, delay_s=0.03))
    assert same(base, late, others(WRENCH))
    for c in WRENCH:
        np.testing.assert_allclose(late[c][3:], base[c][:-3], rtol=0, atol=1e-9)
        assert not np.allclose(late[c], base[c])


def test_control_nonlinearity_bends_the_control_law_only():
    cfg = IDEAL.updated({"gust.enabled": False})
    bent = cfg.with_effect("control-nonlinearity")

    def steady(config, u):
        tunnel = VirtualTunnel(config, seed=1)
        tunnel.reset(u_deg=u, rig_alpha_deg=2.0)
        out = tunnel.advance(np.tile(u, (300, 1)), 2.0, 0.0)
        return {k: v[-1] for k, v in out.items()}

    zero = np.zeros(4)
    assert same(
        {k: [v] for k, v in steady(cfg, zero).items()},
        {k: [v] for k, v in steady(bent, zero).items()},
        runs.WRENCH,
    )
    for config, lo, hi in ((cfg, 0.97, 1.03), (bent, 1.3, 3.0)):
        up, down, mid = (steady(config, s * np.array([15.0, 0, 0, 0])) for s in (1, -1, 0))
        ratio = (up["Tx_nm"] - mid["Tx_nm"]) / (mid["Tx_nm"] - down["Tx_nm"])
        assert lo < ratio < hi  # clean: odd in the deflection; bent: TE-down stronger
        assert up["applied_la_deg"] == 15.0


def test_unused_channel_loads_balance_from_logged_motor_and_temperature():
    base = simulate(IDEAL, n=4000)
    loaded = simulate(IDEAL.with_effect("unused-channel"), n=4000)
    assert same(base, loaded, others(WRENCH))  # rpm and temperature are logged either way
    assert base["motor_rpm"].max() > 3000
    krpm2 = (base["motor_rpm"] / 1000) ** 2
    thrust = np.polyfit(krpm2, loaded["Fx_n"] - base["Fx_n"], 1)[0]
    assert thrust == pytest.approx(IDEAL.unused_channel.thrust_n_per_krpm2, rel=0.05)
    temp = base[runs.AIR_TEMP] - base[runs.AIR_TEMP][0]
    dfz = loaded["Fz_n"] - base["Fz_n"]
    slope = np.polyfit(temp, dfz - dfz[0], 1)[0]
    assert slope == pytest.approx(IDEAL.unused_channel.temp_zero_per_c[2], rel=0.05)


def test_periodic_load_is_narrow_band_and_unseen_by_sensors():
    base = simulate(IDEAL, n=3000)
    shaken = simulate(IDEAL.with_effect("periodic", 2.0, frequency_hz=7.0), n=3000)
    assert same(base, shaken, others(WRENCH))
    d = shaken["Fz_n"] - base["Fz_n"]
    spectrum = np.abs(np.fft.rfft(d * np.hanning(len(d))))
    f = np.fft.rfftfreq(len(d), 0.01)
    assert f[np.argmax(spectrum)] == pytest.approx(7.0, abs=0.1)
    assert d.std() == pytest.approx(2.0 * IDEAL.periodic.amplitude[2] / np.sqrt(2), rel=0.15)


def test_drift_is_a_slow_linear_trend_scaled_by_strength():
    base = simulate(IDEAL)
    slopes = []
    for strength in (1.0, 3.0):
        drifted = simulate(IDEAL.with_effect("drift", strength))
        assert same(base, drifted, others(WRENCH))
        d = drifted["Fz_n"] - base["Fz_n"]
        fit = np.polyfit(base[runs.TIME], d, 1)
        assert np.abs(d - np.polyval(fit, base[runs.TIME])).max() < 1e-9
        slopes.append(fit[0])
    assert slopes[1] == pytest.approx(3 * slopes[0], rel=1e-6) and abs(slopes[0]) > 1e-4


def test_noise_and_quantization_switches():
    ideal = simulate(
        IDEAL.updated({"gust.enabled": False, "air.temp_wander_c": 0.0}), schedule=hold(1000)
    )
    noisy = simulate(
        CLEAN.updated({"gust.enabled": False, "freestream.turbulence": False}), schedule=hold(1000)
    )
    assert max(ideal[c][100:].std() for c in PRESSURES) < 1e-9
    std = np.array([noisy[c][100:].std() for c in PRESSURES])
    assert np.median(std) == pytest.approx(np.hypot(0.6, 0.3), rel=0.25)
    lsb = CLEAN.sensors.lsb_pa
    assert np.allclose(noisy["ps0_pa"] / lsb, np.round(noisy["ps0_pa"] / lsb), atol=1e-6)
    assert noisy["Fz_n"][100:].std() == pytest.approx(CLEAN.balance.noise_std[2], rel=0.3)


def hold(n, u=(0.0, 0.0, 0.0, 0.0), alpha=2.0):
    return np.tile(u, (n, 1)), np.full(n, alpha), np.zeros(n), np.zeros(n), np.zeros(n)


def test_unsteady_lift_follows_wagner_and_the_switch_removes_it():
    fs = 400.0
    cfg = IDEAL.updated({"gust.enabled": False, "balance.bandwidth": False})
    u = np.zeros((800, 4))
    u[400:, 0] = 10.0
    sched = (u, np.full(800, 2.0), np.zeros(800), np.zeros(800), np.zeros(800))
    for config, first in (
        (cfg, (0.45, 0.6)),
        (cfg.updated({"airframe.unsteady": False}), (0.99, 1.01)),
    ):
        fz = simulate(config, fs=fs, schedule=sched)["true_Fz_n"]
        jump = (fz[400] - fz[399]) / (fz[-1] - fz[399])
        assert first[0] < jump < first[1]


def test_balance_bandwidth_switch():
    fs = 400.0
    u = np.zeros((800, 4))
    u[400:, 2] = 10.0
    sched = (u, np.full(800, 2.0), np.zeros(800), np.zeros(800), np.zeros(800))
    # a 2 kHz balance clock ticks on every physics step; at 1 kHz half the samples are 0.5 ms old
    sharp = simulate(
        IDEAL.updated({"balance.bandwidth": False, "balance.sample_rate_hz": 2000.0}),
        fs=fs,
        schedule=sched,
    )
    np.testing.assert_allclose(sharp["Ty_nm"], sharp["true_Ty_nm"], rtol=0, atol=1e-12)
    soft = simulate(IDEAL, fs=fs, schedule=sched)
    assert np.abs(soft["Ty_nm"] - soft["true_Ty_nm"]).max() > 0.01
    assert soft["Ty_nm"][-1] == pytest.approx(soft["true_Ty_nm"][-1], rel=1e-4)  # unit DC gain


# ---------------------------------------------------------------------------- servo
def servo_step(config, fs=400.0, size=20.0):
    n = 400
    u = np.zeros((n, 4))
    u[100:, 0] = size
    out = simulate(
        config, fs=fs, schedule=(u, np.full(n, 2.0), np.zeros(n), np.zeros(n), np.zeros(n))
    )
    t = out[runs.TIME] - out[runs.TIME][100]  # 0 at the first sample under the new command
    return t, out["applied_la_deg"]


@pytest.mark.parametrize(("delay", "lag", "rate"), [(0.020, 0.030, 150.0), (0.050, 0.060, 60.0)])
def test_servo_step_shows_delay_rate_limit_and_lag(delay, lag, rate):
    cfg = CLEAN.updated(
        {
            "actuator_dynamics.enabled": True,
            "actuator_dynamics.delay_s": delay,
            "actuator_dynamics.lag_s": lag,
            "actuator_dynamics.rate_dps": rate,
            "actuator_dynamics.backlash_deg": 0.0,
            "actuator_dynamics.deadband_deg": 0.0,
        }
    )
    t, a = servo_step(cfg)
    dt = 1 / 400.0
    first_move = t[np.argmax(a > 1e-9)]
    assert delay - 1e-9 <= first_move <= delay + 2 * dt
    slope = np.diff(a) / dt
    assert slope.max() == pytest.approx(rate, rel=0.01)
    tail = (a < 19.9) & (a > 19.0) & (t > 0)  # exponential approach once below the rate limit
    fit = np.polyfit(t[tail], np.log(20.0 - a[tail]), 1)
    assert -1 / fit[0] == pytest.approx(lag, rel=0.1)
    assert a[-1] == pytest.approx(20.0, abs=0.01)


def test_servo_backlash_deadband_and_limit():
    cfg = CLEAN.updated({"actuator_dynamics.enabled": True})
    half_gap = 0.5 * cfg.actuator_dynamics.backlash_deg + 0.5 * cfg.actuator_dynamics.deadband_deg
    _, a = servo_step(cfg, size=30.0)  # clamped at the limit, then short of it by the gap
    assert cfg.servo.limit_deg - half_gap - 0.01 <= a[-1] <= cfg.servo.limit_deg - 0.4
    _, b = servo_step(cfg, size=10.0)
    assert 10.0 - half_gap - 0.01 <= b[-1] <= 10.0 - 0.4
    ideal = CLEAN  # actuator dynamics off: the command itself, clipped
    _, c = servo_step(ideal, size=30.0)
    assert c[100] == 25.0 and c[99] == 0.0


# ------------------------------------------------------------------ physical switches
TAPS, PROBES = runs.TAPS, runs.PROBE_PORTS
TRUTH_FLOW = tuple(c for c in COLUMNS if c.startswith("true_probe"))
TRUE_WRENCH = tuple(f"true_{c}" for c in WRENCH)
AERO = (*PRESSURES, *WRENCH, *TRUE_WRENCH, *TRUTH_FLOW)


@pytest.mark.parametrize(
    ("key", "changes"),
    [
        ("probes.asymmetry", PROBES),
        ("probes.upwash", (*PROBES, *TRUTH_FLOW)),
        ("sensors.quantization", PRESSURES),
        ("sensors.noise", PRESSURES),
        ("balance.noise", WRENCH),
        ("airframe.surface_drag", (*WRENCH, *TRUE_WRENCH)),
        ("airframe.fading", AERO),
        ("freestream.turbulence", AERO),
        ("gust.wake", AERO),
        ("gust.enabled", AERO),
    ],
)
def test_physical_switch_changes_only_its_channels(key, changes):
    sched = inputs(1500, 100.0)
    on = simulate(CLEAN, schedule=sched)
    off = simulate(CLEAN.updated({key: False}), schedule=sched)
    moved = [c for c in COLUMNS if not np.array_equal(on[c], off[c])]
    assert moved, key
    assert set(moved) <= set(changes), sorted(set(moved) - set(changes))
    assert len(moved) >= 0.5 * len(changes)

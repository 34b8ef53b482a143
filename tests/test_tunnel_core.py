"""The tunnel as an object: determinism, block vs step, affine terms, config, campaign, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import cli, runs
from tusk.errors import ConfigError, DimensionError
from tusk.tunnel import (
    COLUMNS,
    EFFECT_FAMILIES,
    TunnelConfig,
    VirtualTunnel,
    paper_specs,
    simulate_campaign,
    simulate_run,
)
from tusk.tunnel.schedules import random_inputs


def schedule(n, fs=100.0, seed=0):
    return random_inputs(n, fs, seed)


def every_family_on() -> TunnelConfig:
    cfg = TunnelConfig.preset("paper")
    for family in EFFECT_FAMILIES:
        cfg = cfg.with_effect(family)
    return cfg


@pytest.mark.parametrize("fs", [100.0, 400.0])
def test_block_and_sample_by_sample_agree(fs):
    n = 400
    u, alpha, beta, yaw, stage = schedule(n, fs)
    cfg = every_family_on()
    block = VirtualTunnel(cfg, seed=4, sample_rate_hz=fs)
    whole = block.advance(u, alpha, beta, yaw, stage)
    stepped = VirtualTunnel(cfg, seed=4, sample_rate_hz=fs)
    rows = [
        stepped.step(
            u[i],
            rig_alpha_deg=alpha[i],
            rig_beta_deg=beta[i],
            gust_yaw_deg=yaw[i],
            gust_x_m=stage[i],
        )
        for i in range(n)
    ]
    lsb = cfg.sensors.lsb_pa
    for c in COLUMNS:
        one_by_one = np.array([r[c] for r in rows])
        diff = np.abs(whole[c] - one_by_one)
        scale = max(1.0, np.abs(whole[c]).max())
        if c.endswith("_pa"):  # a rounding tie may flip one quantization step
            assert diff.max() <= lsb * 1.001 and np.mean(diff > 1e-9) < 0.01, c
        else:
            assert diff.max() <= 1e-9 * scale, c


def test_uneven_blocks_agree_with_one_block():
    n = 300
    u, alpha, beta, yaw, stage = schedule(n)
    one = VirtualTunnel("paper", seed=9).advance(u, alpha, beta, yaw, stage)
    parts = VirtualTunnel("paper", seed=9)
    cuts = [0, 1, 7, 64, 65, 200, n]
    pieces = [
        parts.advance(u[a:b], alpha[a:b], beta[a:b], yaw[a:b], stage[a:b])
        for a, b in zip(cuts[:-1], cuts[1:], strict=True)
    ]
    for c in ("Fz_n", "Tx_nm", "probe0_p4_pa", "ps2_pa", "applied_ra_deg", "true_probe0_beta_deg"):
        joined = np.concatenate([p[c] for p in pieces])
        np.testing.assert_allclose(
            joined, one[c], rtol=0, atol=0.151 if c.endswith("_pa") else 1e-9
        )


def test_same_seed_same_data_other_seed_other_noise():
    n = 300
    u, alpha, beta, yaw, stage = schedule(n)
    a = VirtualTunnel("paper", seed=1).advance(u, alpha, beta, yaw, stage)
    b = VirtualTunnel("paper", seed=1).advance(u, alpha, beta, yaw, stage)
    c = VirtualTunnel("paper", seed=2).advance(u, alpha, beta, yaw, stage)
    assert all(np.array_equal(a[k], b[k]) for k in COLUMNS)
    assert not np.allclose(a["Fz_n"], c["Fz_n"])
    assert not np.allclose(a["probe0_p1_pa"], c["probe0_p1_pa"])
    np.testing.assert_array_equal(a["applied_la_deg"], c["applied_la_deg"])  # no noise in it


def test_reset_restarts_the_same_run():
    n = 200
    u, alpha, beta, yaw, stage = schedule(n)
    tunnel = VirtualTunnel("paper", seed=3)
    first = tunnel.advance(u, alpha, beta, yaw, stage)
    tunnel.reset()
    again = tunnel.advance(u, alpha, beta, yaw, stage)
    assert all(np.array_equal(first[k], again[k]) for k in COLUMNS)
    assert tunnel.time_s == pytest.approx(n / 100.0)


def test_column_slots_match_the_column_names():
    from tusk.tunnel.columns import APPLIED, SLOTS, TRUE_PROBE_FLOW, TRUE_WRENCH

    names = {
        "t": (runs.TIME,),
        "pressures": (*runs.PROBE_PORTS, *runs.TAPS),
        "controls": runs.CONTROLS,
        "wrench": runs.WRENCH,
        "speed": (runs.TUNNEL_SPEED,),
        "slow": (*runs.RIG_ATTITUDE, *runs.GUST),
        "density": (runs.DENSITY,),
        "temp": (runs.AIR_TEMP,),
        "rpm": ("motor_rpm",),
        "applied": APPLIED,
        "true_wrench": TRUE_WRENCH,
        "probe_flow": TRUE_PROBE_FLOW,
    }
    covered = []
    for key, where in SLOTS.items():
        got = COLUMNS[where] if isinstance(where, slice) else (COLUMNS[where],)
        assert tuple(got) == tuple(names[key]), key
        covered += list(got)
    assert sorted(covered) == sorted(COLUMNS)


def test_step_returns_every_column_and_holds_unspecified_inputs():
    tunnel = VirtualTunnel("paper", seed=0, sample_rate_hz=400.0)
    sample = tunnel.step([0, 0, 0, 0], rig_alpha_deg=4.0, rig_beta_deg=1.0, gust_yaw_deg=10.0)
    assert list(sample) == list(COLUMNS) and all(isinstance(v, float) for v in sample.values())
    assert sample["t_s"] == pytest.approx(1 / 400.0)
    later = tunnel.step([1, 2, 3, 4])
    assert later["rig_alpha_deg"] == 4.0 and later["gust_yaw_deg"] == 10.0
    assert later["u_ru_deg"] == 4.0
    with pytest.raises(DimensionError):
        tunnel.step([0, 0, 0])
    with pytest.raises(DimensionError):
        tunnel.advance(np.full((2, 4), np.nan), 0.0, 0.0)


def test_true_affine_terms_match_finite_differences_of_the_tunnel():
    cfg = TunnelConfig.preset("ideal").updated({"gust.enabled": False, "air.temp_wander_c": 0.0})
    tunnel = VirtualTunnel(cfg, speed_mps=12.0)
    u0 = np.array([4.0, -3.0, 2.0, 1.0])

    def steady(u):
        tunnel.reset(u_deg=u, rig_alpha_deg=5.0, rig_beta_deg=2.0)
        out = tunnel.advance(np.tile(u, (300, 1)), 5.0, 2.0)
        return np.array([out[c][-1] for c in runs.WRENCH])

    w0 = steady(u0)
    A, B = tunnel.true_affine_terms()
    np.testing.assert_allclose(A + B @ u0, w0, rtol=1e-6, atol=1e-9)
    for i in range(4):
        du = np.eye(4)[i] * 0.5
        fd = (steady(u0 + du) - steady(u0 - du)) / 1.0
        np.testing.assert_allclose(B[:, i], fd, rtol=2e-3, atol=1e-6)


def test_true_affine_terms_include_undeclared_loads_unless_aero_only():
    cfg = TunnelConfig.preset("ideal").with_effect("drift", 5.0)
    tunnel = VirtualTunnel(cfg)
    tunnel.advance(np.zeros((500, 4)), 2.0, 0.0)
    A, _ = tunnel.true_affine_terms()
    A_aero, _ = tunnel.true_affine_terms(aero_only=True)
    assert np.abs(A - A_aero).max() > 1e-3
    np.testing.assert_allclose(A - A_aero, tunnel.env.drift_rate * tunnel.time_s, rtol=1e-9)


# ---------------------------------------------------------------------------- config
def test_config_round_trip_and_presets(tmp_path):
    cfg = TunnelConfig.preset("clean").with_effect("periodic", 2.5, frequency_hz=9.0)
    back = TunnelConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"preset": "clean", "drift": {"enabled": True}}))
    loaded = TunnelConfig.from_file(path)
    assert loaded.enabled_families() == ["drift"]
    assert TunnelConfig.preset("paper").enabled_families() == [
        "actuator-dynamics",
        "sensor-dynamics",
    ]
    assert TunnelConfig.preset("clean").enabled_families() == []
    ideal = TunnelConfig.preset("ideal")
    assert not ideal.sensors.noise and not ideal.balance.noise and ideal.servo.limit_deg == 25.0


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"servo": {"limit": 20}}, "servo.limit", "unknown key"),
        ({"gusts": {}}, "gusts", "unknown section"),
        ({"drift": {"enabled": "yes"}}, "drift.enabled", "true or false"),
        ({"actuator_dynamics": {"lag_s": "slow"}}, "actuator_dynamics.lag_s", "number"),
        ({"actuator_dynamics": {"lag_s": -0.1}}, "actuator_dynamics.lag_s", "out of range"),
        ({"sim": {"physics_dt_s": 0}}, "sim.physics_dt_s", "out of range"),
        ({"periodic": {"amplitude": [1, 2]}}, "periodic.amplitude", "list of 6"),
        ({"preset": "dirty"}, "preset", "unknown preset"),
        ({"servo": 3}, "servo", "object"),
    ],
)
def test_config_errors_name_the_dotted_key(data, key, words):
    with pytest.raises(ConfigError, match=words) as info:
        TunnelConfig.from_dict(data)
    assert info.value.key == key
    assert f"'{key}'" in str(info.value)


def test_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        TunnelConfig.from_file(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{nope")
    with pytest.raises(ConfigError, match="invalid JSON"):
        TunnelConfig.from_file(bad)
    with pytest.raises(ConfigError, match="sample_rate_hz"):
        VirtualTunnel(sample_rate_hz=0.0)
    with pytest.raises(ConfigError, match="family"):
        TunnelConfig().with_effect("gremlins")


# ---------------------------------------------------------------------------- campaign
@pytest.fixture(scope="module")
def quick():
    return simulate_campaign("paper", seed=7, quick=True, quiet=True, workers=2)


def test_quick_campaign_has_the_paper_design(quick):
    by_role = {r: quick.by_role(r) for r in runs.ROLES}
    cal = by_role["calibration"]
    assert sorted({(r.meta["tunnel_speed_mps"], r.meta["gust"]) for r in cal}) == [
        (v, g) for v in (8.0, 10.0, 12.0) for g in (False, True)
    ]
    for r in cal:
        settled = r["rig_settled"] > 0.5
        grid = {
            (round(a), round(b))
            for a, b in zip(r["rig_alpha_deg"][settled], r["rig_beta_deg"][settled], strict=True)
        }
        assert grid == {(a, b) for a in (-10, -5, 0, 5, 10) for b in (-10, -5, 0, 5, 10)}
        assert np.abs(r.matrix(runs.CONTROLS)).max() == 0.0
    assert {r.meta["tunnel_speed_mps"] for r in by_role["training"]} == {10.0}
    u = np.vstack([r.matrix(runs.CONTROLS) for r in by_role["training"]])
    assert (u.max(axis=0) > 15).all() and (u.min(axis=0) < -15).all()
    for role in ("validation", "tracking"):
        assert sorted((r.meta["tunnel_speed_mps"], r.meta["stage"]) for r in by_role[role]) == [
            (v, s) for v in (7.0, 9.0, 10.0, 14.0) for s in ("I", "II")
        ]
    stage2 = [r for r in by_role["validation"] if r.meta["stage"] == "II"]
    for r in stage2:
        assert np.ptp(r["rig_alpha_deg"][-50:]) < 0.05  # a held setpoint
        assert r["gust_yaw_deg"].std() > 2.0  # vane active
    for r in quick.runs:
        runs.validate_run(r)
        assert {
            "role",
            "tunnel_speed_mps",
            "sample_rate_hz",
            "effects",
            "seed",
            "description",
        } <= set(r.meta)
        assert TunnelConfig.from_dict(r.meta["effects"]) == TunnelConfig.preset("paper")


def test_tracking_setups_hold_a_target_about_trim(quick):
    for r in quick.by_role("tracking"):
        target = r.matrix(runs.TARGETS)
        assert np.ptp(target[:, 2]) > 0.05 * 0.5 * 1.2 * r.meta["tunnel_speed_mps"] ** 2 * 0.31
        assert np.ptp(target[:, [0, 1, 3, 4, 5]], axis=0).max() == 0.0
        assert target[:, 2].mean() < 0  # lift: Fz negative at positive alpha


def test_campaign_runs_regenerate_alone_in_this_process(quick):
    specs = paper_specs(quick=True)
    assert [s.name for s in specs] == [r.name for r in quick.runs]
    for i in (1, 7, 10, 20):  # calibration with gust, training, validation, tracking
        alone = simulate_run(specs[i], TunnelConfig.preset("paper"), 7)
        assert alone.columns == quick.runs[i].columns
        assert all(np.array_equal(alone[c], quick.runs[i][c]) for c in alone.columns), alone.name
        assert alone.meta == quick.runs[i].meta


def test_paper_campaign_sizes():
    specs = paper_specs()
    seconds = {role: sum(s.duration_s for s in specs if s.role == role) for role in runs.ROLES}
    assert 40_000 <= seconds["training"] * 100 <= 60_000
    assert seconds["calibration"] * 100 == 3 * 2 * 25 * 200


@pytest.mark.slow
def test_cli_simulate_writes_a_readable_campaign(tmp_path, capsys):
    out = tmp_path / "camp"
    status = cli.main(
        [
            "tunnel",
            "simulate",
            "--campaign",
            "paper",
            "--quick",
            "--out",
            str(out),
            "--seed",
            "1",
            "--config",
            "clean",
            "--quiet",
            "--json",
            str(tmp_path / "s.json"),
        ]
    )
    assert status == 0
    camp = runs.read_campaign(out)
    assert len(camp) == len(paper_specs(quick=True))
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["seed"] == 1 and summary["config"]["preset"] == "clean"
    assert camp.runs[0].meta["effects"]["actuator_dynamics"]["enabled"] is False
    assert "runs" in capsys.readouterr().out


def test_cli_reports_config_errors(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"drift": {"rate": 1}}))
    status = cli.main(["tunnel", "simulate", "--out", str(tmp_path / "x"), "--config", str(bad)])
    assert status == 2
    assert "drift.rate" in capsys.readouterr().err

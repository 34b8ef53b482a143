"""tusk import: maps, units, resampling, tables, bags (written with rosbags' own writer), ULog."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import SHARED, make_run
from tusk.cli import main
from tusk.errors import ImportMapError, SourceError
from tusk.interop import import_log, inspect, parse_map, read_map
from tusk.interop.resample import Series, sample
from tusk.interop.units import conversion
from tusk.runs import CONTROLS, PROBE_PORTS, TAPS, TIME, WRENCH, read_campaign

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "maps"
PX4_LOG = SHARED / "data" / "px4" / "sample_log_small.ulg"


# -- units --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "unit, column, x, expected",
    [
        ("psi", "ps0_pa", 1.0, 6894.757293168),
        ("inH2O", "ps0_pa", 1.0, 249.08891),
        ("Torr", "ps0_pa", 760.0, 101325.0),
        ("kPa", "ps0_pa", 1.5, 1500.0),
        ("lbf", "Fz_n", 1.0, 4.4482216152605),
        ("lbf ft", "Tx_nm", 1.0, 1.3558179483314),
        ("rad", "u_la_deg", math.pi, 180.0),
        ("rad/s", "p_dps", 1.0, 57.29577951308232),
        ("K", "air_temp_c", 273.15, 0.0),
    ],
)
def test_units_convert_to_tusk_units(unit, column, x, expected):
    factor, offset = conversion(unit, column)
    assert factor * x + offset == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_a_unit_of_another_quantity_is_refused_with_the_reason():
    assert "is a force" in conversion("lbf", "Tx_nm")
    assert "unknown unit" in conversion("furlong", "Fz_n")


# -- resampling ---------------------------------------------------------------------------
def test_resampling_methods_on_known_signals():
    s = Series(np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 40.0]))
    t = np.array([0.0, 0.4, 0.6, 1.0, 1.5, 2.0])
    assert sample(s, t, "linear").tolist() == [0.0, 4.0, 6.0, 10.0, 25.0, 40.0]
    assert sample(s, t, "zoh").tolist() == [0.0, 0.0, 0.0, 10.0, 10.0, 40.0]
    assert sample(s, t, "nearest").tolist() == [0.0, 0.0, 10.0, 10.0, 10.0, 40.0]


# -- CSV ----------------------------------------------------------------------------------
def _daq_csv(path: Path) -> Path:
    """A DAQ export: time in ms at 1 kHz, a 1 kHz force in lbf (z up), a 100 Hz pressure in
    inH2O (empty cells between its samples), a 50 Hz PWM servo command."""
    t_ms = np.arange(0, 1000, 1.0)
    lines = ["time,Fz_up_lbf,p_inh2o,servo_pwm"]
    for i, t in enumerate(t_ms):
        p = f"{0.1 + 0.001 * t:.6f}" if i % 10 == 0 else ""
        pwm = f"{1500 + (i // 20) % 5 * 100}" if i % 20 == 0 else ""
        lines.append(f"{t},{2.0 + 0.003 * t:.6f},{p},{pwm}")
    path.write_text("\n".join(lines) + "\n")
    return path


DAQ_MAP = {
    "source": {"time_column": "time", "time_unit": "ms"},
    "resample": {"rate_hz": 200},
    "run": {"role": "tracking", "tunnel_speed_mps": 12},
    "columns": {
        "Fz_n": {"column": "Fz_up_lbf", "unit": "lbf", "sign": -1},
        "ps0_pa": {"column": "p_inh2o", "unit": "inH2O"},
        "u_el_deg": {
            "column": "servo_pwm",
            "unit": "pwm",
            "pwm": [1000, 2000, -30, 30],
            "method": "zoh",
        },
        **{c: {"value": 0.0} for c in ("target_Fx_n", "target_Fy_n", "target_Fz_n")},
        **{c: {"value": 0.0} for c in ("target_Tx_nm", "target_Ty_nm", "target_Tz_nm")},
    },
}


def test_csv_with_channels_at_three_rates_is_converted_and_resampled(tmp_path):
    result = import_log(_daq_csv(tmp_path / "daq.csv"), parse_map(DAQ_MAP))
    run = result.run
    # the clock spans the overlap: the pressure's samples end at 990 ms, the servo's at 980 ms
    assert run[TIME][0] == 0.0 and run[TIME][-1] == pytest.approx(0.98)
    assert np.allclose(np.diff(run[TIME]), 0.005)
    t_ms = 1e3 * run[TIME]
    np.testing.assert_allclose(run["Fz_n"], -(2.0 + 0.003 * t_ms) * 4.4482216152605, rtol=1e-9)
    np.testing.assert_allclose(run["ps0_pa"], (0.1 + 0.001 * t_ms) * 249.08891, rtol=1e-9)
    # zero-order hold of the 50 Hz command: the value set at the last multiple of 20 ms
    held = 1500 + (np.floor(t_ms / 20 + 1e-9) % 5) * 100
    np.testing.assert_allclose(run["u_el_deg"], (held - 1500) / 1000 * 60, atol=1e-9)
    rates = {c.name: c.rate_hz for c in result.channels}
    assert rates == pytest.approx({"Fz_n": 1000.0, "ps0_pa": 100.0, "u_el_deg": 50.0})
    assert run.meta["tunnel_speed_mps"] == 12 and run.role == "tracking"
    assert run.meta["import"]["channels"]["u_el_deg"]["method"] == "zoh"


def test_parquet_reads_like_csv(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    t = np.arange(50) * 0.01
    pq.write_table(pa.table({"t": t, "Fx": np.sin(t), "mode": ["a"] * 50}), tmp_path / "r.parquet")
    imap = parse_map({"source": {"time_column": "t"}, "columns": {"Fx_n": "Fx"}})
    run = import_log(tmp_path / "r.parquet", imap).run
    np.testing.assert_array_equal(run["Fx_n"], np.sin(t))
    assert [s.name for s in inspect(tmp_path / "r.parquet")] == ["t", "Fx"]


# -- bad maps and bad files ---------------------------------------------------------------
@pytest.mark.parametrize(
    "change, key, words",
    [
        (
            {"columns": {"Fz_n": {"column": "x", "unit": "slug"}}},
            "columns.Fz_n.unit",
            "unknown unit",
        ),
        (
            {"columns": {"Fz_n": {"column": "x", "colour": 1}}},
            "columns.Fz_n.colour",
            "unknown key",
        ),
        ({"resample": {"method": "cubic"}}, "resample.method", "unknown resampling"),
        ({"columns": {"Tx_nm": {"column": "x", "unit": "lbf"}}}, "columns.Tx_nm.unit", "a force"),
        (
            {"columns": {"u_la_deg": {"column": "x", "unit": "pwm"}}},
            "columns.u_la_deg.pwm",
            "pwm =",
        ),
        ({"run": {"role": "flight"}}, "run.role", "unknown role"),
    ],
)
def test_a_bad_map_names_the_key_and_the_problem(change, key, words):
    with pytest.raises(ImportMapError) as err:
        parse_map({**DAQ_MAP, **change}, "my.toml")
    assert err.value.key == key and words in str(err.value) and "my.toml" in str(err.value)


def test_a_column_the_file_lacks_is_named_with_what_the_file_has(tmp_path):
    imap = parse_map({**DAQ_MAP, "columns": {"Fz_n": {"column": "Fz_lbf", "unit": "lbf"}}})
    with pytest.raises(SourceError) as err:
        import_log(_daq_csv(tmp_path / "daq.csv"), imap)
    text = str(err.value)
    assert "daq.csv" in text and "'Fz_lbf'" in text and "Fz_up_lbf" in text and "--inspect" in text


def test_channels_without_overlap_are_an_error_naming_both(tmp_path):
    path = tmp_path / "split.csv"
    rows = [f"{i},{i if i < 10 else ''},{i if i >= 20 else ''}" for i in range(30)]
    path.write_text("t_s,a,b\n" + "\n".join(rows) + "\n")
    imap = parse_map({"resample": {"rate_hz": 1}, "columns": {"Fx_n": "a", "Fy_n": "b"}})
    with pytest.raises(SourceError, match="no overlap between channels: 'Fx_n'.*'Fy_n'"):
        import_log(path, imap)


def test_a_role_whose_columns_the_map_lacks_is_an_error(tmp_path):
    imap = parse_map({**DAQ_MAP, "run": {"role": "training"}})
    with pytest.raises(ImportMapError, match="missing required column"):
        import_log(_daq_csv(tmp_path / "daq.csv"), imap)


def _cli(capsys, *argv) -> tuple[int, str, str]:
    status = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_imports_a_csv_into_a_campaign(tmp_path, capsys):
    (tmp_path / "daq.toml").write_text(
        '[source]\ntime_column = "time"\ntime_unit = "ms"\n[resample]\nrate_hz = 100\n'
        '[columns]\nFz_n = { column = "Fz_up_lbf", unit = "lbf", sign = -1 }\n'
    )
    status, out, _ = _cli(
        capsys,
        "import",
        _daq_csv(tmp_path / "daq.csv"),
        "--map",
        tmp_path / "daq.toml",
        "--out",
        tmp_path / "out",
    )
    assert status == 0 and "1000" in out and "Fz_up_lbf" in out
    assert len(read_campaign(tmp_path / "out").runs[0]) == 100
    streams = {
        s.name: s for s in inspect(tmp_path / "daq.csv", imap=read_map(tmp_path / "daq.toml"))
    }
    assert streams["p_inh2o"].rate_hz == pytest.approx(100) and streams["servo_pwm"].samples == 50
    assert "per row" in inspect(tmp_path / "daq.csv")[0].kind  # no t_s column, no map


def test_per_file_metadata_and_several_files_make_one_campaign(tmp_path, capsys):
    for name in ("lab_001", "lab_002"):
        _daq_csv(tmp_path / f"{name}.csv")
    (tmp_path / "m.toml").write_text(
        '[source]\ntime_column = "time"\ntime_unit = "ms"\n[resample]\nrate_hz = 100\n'
        "[run]\ntunnel_speed_mps = 10\n[runs.lab_002]\ntunnel_speed_mps = 14\n"
        '[columns]\nFz_n = { column = "Fz_up_lbf", unit = "lbf", sign = -1 }\n'
    )
    files = [tmp_path / "lab_001.csv", tmp_path / "lab_002.csv"]
    status, _, _ = _cli(
        capsys, "import", *files, "--map", tmp_path / "m.toml", "--out", tmp_path / "c"
    )
    runs = read_campaign(tmp_path / "c").runs
    assert status == 0 and [r.name for r in runs] == ["lab_001", "lab_002"]
    assert [r.meta["tunnel_speed_mps"] for r in runs] == [10, 14]
    assert runs[0].meta["import"]["channels"]["Fz_n"]["rate_hz"] == pytest.approx(1000)


@pytest.mark.parametrize(
    "columns, words",
    [
        (
            'Fz_n = { column = "Fz_up_lbf", unit = "stone" }',
            ["m.toml", "columns.Fz_n.unit", "stone"],
        ),
        ('Fz_n = { column = "Fz" }', ["daq.csv", "column 'Fz'", "Fz_up_lbf", "--inspect"]),
        ('Fz_n = "Fz_up_lbf"\nFx_n = "late"', ["daq.csv", "no overlap", "'Fx_n'", "'Fz_n'"]),
    ],
)
def test_cli_bad_input_exits_2_naming_file_where_and_fix(tmp_path, capsys, columns, words):
    csv = tmp_path / "daq.csv"
    rows = [f"{t},{1.0 if t < 500 else ''},{1.0 if t >= 600 else ''}" for t in range(1000)]
    csv.write_text("time,Fz_up_lbf,late\n" + "\n".join(rows) + "\n")  # 'late' starts after
    (tmp_path / "m.toml").write_text(
        '[source]\ntime_column = "time"\ntime_unit = "ms"\n[resample]\nrate_hz = 100\n'
        f"[columns]\n{columns}\n"
    )
    status, _, err = _cli(
        capsys, "import", csv, "--map", tmp_path / "m.toml", "--out", tmp_path / "o"
    )
    assert status == 2 and err.startswith("tusk: error: ") and err.count("\n") == 1
    assert all(w in err for w in words), err


@pytest.mark.parametrize("kind", ["bag", "ulg", "mcap"])
def test_cli_a_corrupt_log_exits_2_with_one_line(tmp_path, capsys, kind):
    pytest.importorskip("rosbags" if kind != "ulg" else "pyulog")
    path = tmp_path / f"broken.{kind}"
    path.write_bytes(b"\x00garbage" * 100)
    status, _, err = _cli(
        capsys, "import", path, "--map", EXAMPLES / "tusk_bag.toml", "--out", tmp_path / "o"
    )
    assert status == 2 and err.count("\n") == 1 and str(path) in err and "Traceback" not in err


# -- bags ---------------------------------------------------------------------------------
def _tunnel_like_run(n: int = 400):
    run = make_run(n, seed=3, role="validation")
    data = dict(run.data)
    data[TIME] = np.arange(n) / 400.0
    rng = np.random.default_rng(4)
    for c in PROBE_PORTS + TAPS:
        data[c] = 50 * rng.normal(size=n)
    for c in CONTROLS:
        data[c] = 20 * np.sin(np.arange(n) / 17.0 + rng.uniform(0, 3))
    data["air_density_kgm3"] = 1.2 + 0.01 * rng.normal(size=n)
    return type(run)(data, dict(run.meta))


@pytest.mark.parametrize("storage, suffix", [("sqlite3", ""), ("mcap", ""), ("ros1", ".bag")])
def test_bag_round_trip_equals_the_run(tmp_path, storage, suffix):
    pytest.importorskip("rosbags")
    from tusk.interop.rosbag_ import write_bag

    run = _tunnel_like_run()
    bag = write_bag(run, tmp_path / f"run{suffix}", storage=storage)
    paths = [bag]
    if storage == "mcap":  # the bare .mcap file inside the bag folder reads on its own too
        paths.append(next(bag.glob("*.mcap")))
    for path in paths:
        got = import_log(path, read_map(EXAMPLES / "tusk_bag.toml")).run
        assert len(got) == len(run)
        for c in (TIME, *PROBE_PORTS, *TAPS, *CONTROLS, *WRENCH, "air_density_kgm3"):
            np.testing.assert_allclose(got[c], run[c], rtol=0, atol=1e-9, err_msg=c)


def test_bag_topics_at_lower_rates_are_resampled_and_reported(tmp_path):
    pytest.importorskip("rosbags")
    from tusk.interop.rosbag_ import write_bag

    run = _tunnel_like_run()
    t = run[TIME]
    run = run.with_columns(Fz_n=3.0 * t - 1.0, u_la_deg=np.floor(t * 40))  # linear, steps
    bag = write_bag(run, tmp_path / "b", every={"/balance/wrench": 4, "/servos/command": 10})
    result = import_log(bag, read_map(EXAMPLES / "tusk_bag.toml"))
    got = result.run
    np.testing.assert_allclose(got["Fz_n"], 3.0 * got[TIME] - 1.0, atol=1e-9)  # linear: exact
    held = np.floor(got[TIME] * 40 + 1e-9)
    np.testing.assert_allclose(got["u_la_deg"], held, atol=1e-9)  # zoh of the 40 Hz command
    rate = {c.name: c.rate_hz for c in result.channels}
    assert rate["probe0_p1_pa"] == pytest.approx(400) and rate["Fz_n"] == pytest.approx(100)
    assert rate["u_la_deg"] == pytest.approx(40)
    gap = {c.name: c.largest_gap_s for c in result.channels}
    assert gap["u_la_deg"] == pytest.approx(0.025)


def test_a_topic_missing_from_the_bag_is_named(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from tusk.interop.rosbag_ import write_bag

    bag = write_bag(_tunnel_like_run(40), tmp_path / "b", skip=["/wing/taps"])
    status, _, err = _cli(
        capsys, "import", bag, "--map", EXAMPLES / "tusk_bag.toml", "--out", tmp_path / "o"
    )
    assert status == 2 and "topic '/wing/taps'" in err and "/probes/pressure" in err
    streams = {s.name: s for s in inspect(bag)}
    assert "/wing/taps" not in streams and "wrench.force.z" in streams["/balance/wrench"].fields


# -- the real PX4 log ---------------------------------------------------------------------
@pytest.fixture
def px4_log() -> Path:
    pytest.importorskip("pyulog")
    if not PX4_LOG.is_file():
        pytest.skip(f"the real PX4 log is not present at {PX4_LOG} (../shared is absent)")
    return PX4_LOG


def test_the_real_px4_log_imports_with_the_shipped_map(px4_log):
    result = import_log(px4_log, read_map(EXAMPLES / "px4_ulog.toml"))
    run = result.run
    rate = {c.name: c.rate_hz for c in result.channels}
    # topics at their own rates: ~400 Hz rates, ~100 Hz airspeed, ~20 Hz air data, ~10 Hz outputs
    assert 300 < rate["p_dps"] < 500 and 50 < rate["airspeed_true_mps"] < 150
    assert 10 < rate["air_density_kgm3"] < 30 and 5 < rate["u_el_deg"] < 15
    assert np.allclose(np.diff(run[TIME]), 0.02)
    assert 1.0 < run["air_density_kgm3"].mean() < 1.3  # kg/m^3 near sea level
    assert np.all(np.abs(run["u_el_deg"]) <= 25)  # PWM 1000-2000 us -> +-25 deg
    # rad/s -> deg/s: the converted rate is 180/pi times what the log holds
    from pyulog import ULog

    log = ULog(str(px4_log), ["vehicle_angular_velocity"])
    raw = log.data_list[0].data["xyz[2]"]
    assert np.abs(run["r_dps"]).max() <= np.degrees(np.abs(raw).max()) + 1e-9


def test_the_real_px4_log_names_a_missing_field_and_topic(px4_log, tmp_path):
    bad = {"source": {"format": "ulog"}, "resample": {"rate_hz": 10}}
    with pytest.raises(SourceError, match="field of airspeed 'tas'.*true_airspeed_m_s"):
        import_log(
            px4_log,
            parse_map({**bad, "columns": {"V_mps": {"topic": "airspeed", "field": "tas"}}}),
        )
    with pytest.raises(SourceError, match="topic 'air_data'.*vehicle_air_data"):
        import_log(
            px4_log,
            parse_map({**bad, "columns": {"V_mps": {"topic": "air_data", "field": "rho"}}}),
        )


def test_a_truncated_ulog_is_a_clear_error(px4_log, tmp_path):
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(px4_log.read_bytes()[:5000])
    try:
        result = import_log(cut, read_map(EXAMPLES / "px4_ulog.toml"))
    except SourceError as exc:
        assert "cut.ulg" in str(exc)
    else:  # pyulog reads what is there: then what is missing must be named
        pytest.fail(f"a log cut at 5000 bytes imported: {len(result.run)} samples")


def test_the_imported_px4_log_is_plotted(px4_log, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    status, _, _ = _cli(
        capsys, "import", px4_log, "--map", EXAMPLES / "px4_ulog.toml", "--out", tmp_path / "f"
    )
    assert status == 0
    status, out, _ = _cli(capsys, "plot", tmp_path / "f", "--out", tmp_path / "fig.png")
    assert status == 0 and (tmp_path / "fig.png").is_file() and "u_el_deg" in out


def test_inspect_lists_the_px4_topics(px4_log, capsys):
    status, out, _ = _cli(capsys, "import", "--inspect", px4_log)
    assert status == 0 and "actuator_outputs[1]" in out and "true_airspeed_m_s" in out

"""The run format: round trips, and one test per kind of bad input, each checking the message."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tusk import runs
from tusk.errors import RunFormatError

from .conftest import make_run


def write_text(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_round_trip_is_lossless_and_keeps_extra_columns(tmp_path):
    rng = np.random.default_rng(1)
    run = make_run(
        50, extra={"motor_rpm": rng.normal(size=50) * 1e4, "weird": rng.normal(size=50) * 1e-300}
    )
    run.meta.update({"tunnel_speed_mps": 10.0, "description": "round trip"})
    runs.write_run(run, tmp_path / "a.csv")
    back = runs.read_run(tmp_path / "a.csv")
    assert back.columns == run.columns
    for name in run.columns:
        np.testing.assert_array_equal(back[name], run[name])
    assert back.meta == run.meta
    assert back.name == "a"


def test_campaign_round_trip_and_roles(tmp_path):
    camp = runs.Campaign(
        "c", [make_run(seed=s, role=r) for s, r in enumerate(["training", "validation"])]
    )
    camp.runs[0].meta["name"] = "train_000"
    camp.runs[1].meta.update(name="val_000", tunnel_speed_mps=14, stage="I")
    runs.write_campaign(camp, tmp_path)
    back = runs.read_campaign(tmp_path)
    assert back.name == "c"
    assert [r.name for r in back.by_role("validation")] == ["val_000"]
    assert back.runs[1].meta["stage"] == "I"
    np.testing.assert_array_equal(back.runs[0]["Fz_n"], camp.runs[0]["Fz_n"])


def test_missing_required_column_is_named(tmp_path):
    run = make_run()
    del run.data["Fz_n"]
    with pytest.raises(RunFormatError, match="Fz_n") as info:
        runs.validate_run(run)
    assert info.value.column == "Fz_n"


def test_unit_suffix_mismatch_names_expected_column(tmp_path):
    run = make_run(role=None, extra={"u_la_rad": np.zeros(20)})
    with pytest.raises(RunFormatError, match="u_la_rad.*expects 'u_la_deg'"):
        runs.validate_run(run)
    with pytest.raises(RunFormatError, match="'probe0_p1_pa'"):
        runs.validate_run(make_run(role=None, extra={"probe0_p1_torr": np.zeros(20)}))
    with pytest.raises(RunFormatError, match="'Fx_n'"):
        runs.validate_run(runs.Run({"t_s": np.arange(3.0), "Fx": np.zeros(3)}))


def test_non_numeric_cell_names_row_and_column(tmp_path):
    path = write_text(tmp_path / "r.csv", "t_s,Fz_n\n0.0,1.0\n0.1,abc\n")
    with pytest.raises(
        RunFormatError, match=r"r.csv, column 'Fz_n', row 2: non-numeric value 'abc'"
    ):
        runs.read_run(path)


def test_ragged_row_is_reported(tmp_path):
    path = write_text(tmp_path / "r.csv", "t_s,Fz_n\n0.0,1.0\n0.1\n")
    with pytest.raises(RunFormatError, match="row 2: has 1 fields, the header has 2"):
        runs.read_run(path)


def test_nan_and_inf_are_counted_and_located(tmp_path):
    path = write_text(tmp_path / "r.csv", "t_s,Fz_n\n0,1\n1,nan\n2,3\n3,inf\n")
    with pytest.raises(
        RunFormatError,
        match=r"column 'Fz_n', row 2: 2 of 4 values are NaN or inf \(50.0 %\), at data rows 2, 4",
    ):
        runs.read_run(path)


def test_time_not_increasing(tmp_path):
    path = write_text(tmp_path / "r.csv", "t_s,Fz_n\n0,1\n1,2\n1,3\n")
    with pytest.raises(
        RunFormatError, match=r"column 't_s', row 3: time is not strictly increasing"
    ):
        runs.read_run(path)


def test_duplicate_column(tmp_path):
    path = write_text(tmp_path / "r.csv", "t_s,Fz_n,Fz_n\n0,1,2\n")
    with pytest.raises(RunFormatError, match="column 'Fz_n', row 0: duplicate column"):
        runs.read_run(path)


@pytest.mark.parametrize("text, message", [("", "empty file"), ("t_s,Fz_n\n", "no data rows")])
def test_empty_file_and_header_only(tmp_path, text, message):
    with pytest.raises(RunFormatError, match=message):
        runs.read_run(write_text(tmp_path / "r.csv", text))


def test_campaign_listing_a_missing_run(tmp_path):
    write_text(
        tmp_path / "campaign.json", json.dumps({"name": "x", "runs": [{"file": "gone.csv"}]})
    )
    with pytest.raises(RunFormatError, match="lists 'gone.csv', which is not there"):
        runs.read_campaign(tmp_path)


def test_campaign_without_index(tmp_path):
    with pytest.raises(RunFormatError, match="campaign.json"):
        runs.read_campaign(tmp_path)


def test_conflicting_metadata_between_sidecar_and_campaign(tmp_path):
    run = make_run()
    run.meta["tunnel_speed_mps"] = 10
    runs.write_run(run, tmp_path / "a.csv")
    write_text(
        tmp_path / "campaign.json",
        json.dumps({"runs": [{"file": "a.csv", "role": "training", "tunnel_speed_mps": 12}]}),
    )
    with pytest.raises(RunFormatError, match="'tunnel_speed_mps' is 10 in the sidecar but 12"):
        runs.read_campaign(tmp_path)


def test_unknown_role(tmp_path):
    with pytest.raises(RunFormatError, match="unknown role 'trainng'"):
        runs.validate_run(make_run(role="trainng"))


def test_air_density_sources():
    base = make_run(3, role=None)
    with pytest.raises(RunFormatError, match="air density unknown"):
        runs.air_density(base)
    from_gas = base.with_columns(air_temp_c=np.full(3, 15.0), static_pa=np.full(3, 101325.0))
    np.testing.assert_allclose(runs.air_density(from_gas), 1.2250, atol=2e-4)
    base.meta["air_density_kgm3"] = 1.2
    np.testing.assert_array_equal(runs.air_density(base), [1.2, 1.2, 1.2])


def test_run_writer_output_is_a_valid_run_at_every_flush(tmp_path):
    path = tmp_path / "log.csv"
    with runs.RunWriter(
        path, ["t_s", "Fz_n"], {"description": "onboard log"}, flush_rows=3
    ) as writer:
        for i in range(7):
            writer.append([i * 0.01, float(i)])
            if i == 3:
                partial = path.read_text().splitlines()
                assert len(partial) == 1 + 3  # header + the flushed rows, no half lines
    back = runs.read_run(path, required=())
    assert len(back) == 7
    np.testing.assert_array_equal(back["Fz_n"], np.arange(7.0))

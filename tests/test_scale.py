"""Lab-scale data (issue 18): the bounded-memory diagnosis gives what the cached one gives, the
block-wise statistics equal their whole-matrix definitions, the columnar run reader equals the
reference parser, and a campaign too large for --max-memory is refused with what to do."""

from __future__ import annotations

import io
import pickle

import numpy as np
import pytest

from tusk import runs, runs_io
from tusk.cli import main
from tusk.errors import ConfigError, MemoryLimitExceeded, RunFormatError
from tusk.memory import MemoryCap, check_estimate, parse_size
from tusk.progress import Progress
from tusk.residuals import LinearAffineModel, Settings, diagnose
from tusk.residuals.residual import Nuisance, analysis_grid, compute_residuals
from tusk.residuals.selection.nulltest import (
    Design,
    draw_shifts,
    fit_coefficients,
    out_of_fold,
    tables,
)
from tusk.residuals.selection.runrows import RunRows
from tusk.tunnel.campaign import paper_specs

from .independent_plant import effect, simulate_campaign


@pytest.fixture(scope="module")
def lagged():
    camp = simulate_campaign(effect("actuator-dynamics", 1.0, seed=3), seed=3, duration_s=12.0)
    return LinearAffineModel().fit(camp.by_role("training")), camp.by_role("validation")


def _summary(d):
    return [
        {
            name: (f.share, f.p_value, f.p_channel, repr(f.parameters), f.unresolved)
            for name, f in step.items()
        }
        for step in d.steps
    ]


def test_no_feature_cache_gives_the_same_diagnosis(lagged):
    """Past the feature budget the features are rebuilt, not approximated: with no cache at all
    the verdict, every share, p-value and estimate of every step are those of the cached run."""
    model, val = lagged
    kept = diagnose(model, val, settings=Settings(max_effects=2, n_null=120, families=FAM))
    rebuilt = diagnose(
        model, val, settings=Settings(max_effects=2, n_null=120, families=FAM, cache_mb=0)
    )
    assert kept.verdict == rebuilt.verdict == "actuator-dynamics"
    assert rebuilt.context.cache_bytes == 0 and rebuilt.context.cached_bytes == 0
    assert kept.context.cached_bytes > 0
    assert _summary(kept) == _summary(rebuilt)
    # only the selected effects keep their out-of-fold fits
    for step in rebuilt.steps:
        for f in step.values():
            assert (f.fitted is not None) == any(f is e.finding for e in rebuilt.effects)


FAM = ("measurement-delay", "actuator-dynamics", "sensor-dynamics")


def test_nuisance_removal_is_the_least_squares_residual(lagged):
    """The block-wise, float32 basis removes what a least-squares fit on the whole float64
    basis would (to float32 accuracy)."""
    model, val = lagged
    data = compute_residuals(model, val)
    analysis = analysis_grid(data)
    w = np.linspace(0.5, 1.5, len(analysis.idx))
    nuis = Nuisance(data, analysis, weight=w)
    x = np.random.default_rng(0).normal(size=(len(analysis.idx), 3))
    q = nuis._q32.astype(float)
    assert np.allclose(q.T @ q, np.eye(nuis.size), atol=2e-4)
    # the basis spans the run intercepts (times the weights)
    run_of = np.repeat(np.arange(data.n_runs), np.diff(analysis.bounds))
    ind = (run_of[:, None] == np.arange(data.n_runs)[None]) * w[:, None]
    assert np.abs(nuis.remove(ind)).max() < 1e-4 * np.abs(ind).max()
    coef, *_ = np.linalg.lstsq(q, x, rcond=None)
    assert np.allclose(nuis.remove(x), x - q @ coef, atol=1e-4)
    assert nuis.remove(x, dtype=np.float32).dtype == np.float32


def test_block_moments_equal_the_whole_matrix_fit():
    """fit_coefficients and out_of_fold sum moments a block of rows at a time: the same ridge
    fit as one on the whole (float64) matrix, for float32 features too."""
    rng = np.random.default_rng(1)
    n = 70_000  # more than one block of rows
    x = rng.normal(size=(n, 6, 2)) * [1.0, 30.0]
    r = x @ np.array([0.5, -0.01]) + rng.normal(size=(n, 6))
    beta = fit_coefficients(x, r)
    xs = x / np.sqrt(np.mean(x**2, axis=(0, 1)))
    g, h = np.einsum("nck,ncl->ckl", xs, xs), np.einsum("nck,nc->ck", xs, r)
    lam = 1e-3 * np.trace(g, axis1=1, axis2=2) / 2 + 1e-12
    ref = np.linalg.solve(g + lam[:, None, None] * np.eye(2), h[..., None])[..., 0]
    assert np.allclose(beta, ref / np.sqrt(np.mean(x**2, axis=(0, 1))), rtol=1e-9)
    d = Design(np.array([0, 20_000, 45_000, n]), np.array([0, 1, 0]), np.arange(3))
    oof = out_of_fold(x.astype(np.float32), r, d)
    for f in (0, 1):
        mask = d.fold_mask(f)
        b = fit_coefficients(x.astype(np.float32)[~mask], r[~mask])
        assert np.allclose(oof[mask], np.einsum("nck,ck->nc", x[mask], b), atol=1e-4)


def test_features_read_run_by_run_equal_the_whole_matrix():
    """RunRows (a run's rows built when read) gives the whole matrix's values bit for bit, by
    any slice of rows across runs, to the statistics (tables, fits) and to a worker (pickled as
    the whole matrix); it holds one run at a time."""
    rng = np.random.default_rng(2)
    bounds = np.array([0, 9_000, 9_000, 30_000, 41_000])
    whole = rng.normal(size=(41_000, 6, 3)).astype(np.float32)
    built = []

    def build(i):
        built.append(i)
        return whole[bounds[i] : bounds[i + 1]].copy()

    rows = RunRows(build, bounds, (6, 3), np.float32)
    assert rows.shape == whole.shape and rows.nbytes == whole.nbytes and len(rows) == 41_000
    for a, b in ((0, 41_000), (8_000, 12_000), (9_000, 30_000), (29_999, 30_001), (5, 5)):
        assert np.array_equal(rows[a:b], whole[a:b])
    assert np.array_equal(np.asarray(rows), whole)
    assert isinstance(pickle.loads(pickle.dumps(rows)), np.ndarray)
    with pytest.raises(TypeError):
        rows[np.arange(3)]
    r = rng.normal(size=(41_000, 6))
    d = Design(np.array([0, 9_000, 20_000, 30_000, 41_000]), np.array([0, 1, 0, 1]), np.arange(4))
    shifts = draw_shifts(d, 20, np.random.default_rng(0))
    built.clear()
    lazy, full = tables(rows, r, d, shifts, shared=True), tables(whole, r, d, shifts, shared=True)
    for name in ("gram", "cross", "cross0", "scale"):
        assert np.array_equal(getattr(lazy, name), getattr(full, name))
    assert built.count(2) == 2  # once per pass (the sum of squares, the segments in it)
    assert np.array_equal(fit_coefficients(rows, r), fit_coefficients(whole, r))
    assert np.array_equal(out_of_fold(rows, r, d), out_of_fold(whole, r, d))


def _write_csv(path, header, rows):
    path.write_text(header + "\n" + "".join(r + "\n" for r in rows), encoding="utf-8")
    return path


@pytest.fixture(params=["pyarrow", "numpy"])
def backend(request, monkeypatch):
    if request.param == "numpy":
        monkeypatch.setattr(runs_io, "_pyarrow", lambda: None)
    else:
        pytest.importorskip("pyarrow")
    return request.param


def test_both_csv_readers_equal_the_reference_parser(tmp_path, backend):
    rng = np.random.default_rng(2)
    table = np.column_stack([np.arange(1, 2001) * 0.01, rng.normal(size=(2000, 3)) * 1e3])
    text = ",".join(["t_s", "Fx_n", "ps0_pa", "motor_rpm"]) + "\n" + runs.format_rows(table)
    path = tmp_path / "run.csv"
    path.write_text(text.replace("\n", "\r\n", 5), encoding="utf-8")
    run = runs.read_run(path)
    ref = np.loadtxt(io.StringIO(text.partition("\n")[2]), delimiter=",")
    assert run.columns == ["t_s", "Fx_n", "ps0_pa", "motor_rpm"]
    for i, c in enumerate(run.columns):
        assert np.array_equal(run[c], ref[:, i]) and run[c].flags.writeable


@pytest.mark.parametrize(
    "rows, message",
    [
        (["0.1,1", "0.2,x"], "non-numeric value 'x'"),
        (["0.1,1", "0.2,"], "non-numeric value ''"),
        (["0.1,1", "0.2,1,3"], "has 3 fields, the header has 2"),
        (["0.1,1", "0.2,nan"], "values are NaN or inf"),
        (["0.1,1", '0.2,"1"'], "could not be parsed as numbers"),  # no quoted numbers (as 0.x)
    ],
)
def test_bad_cells_have_the_same_message_with_either_reader(tmp_path, backend, rows, message):
    path = _write_csv(tmp_path / "bad.csv", "t_s,Fx_n", rows)
    with pytest.raises(RunFormatError, match=message) as err:
        runs.read_run(path)
    assert err.value.row == (None if "parsed" in message else 2)


def test_empty_and_header_only_files(tmp_path, backend):
    with pytest.raises(RunFormatError, match="empty file"):
        runs.read_run(_write_csv(tmp_path / "a.csv", "", ["", ""]))
    with pytest.raises(RunFormatError, match="no data rows"):
        runs.read_run(_write_csv(tmp_path / "b.csv", "t_s,Fx_n", ["", "  "]))


def test_parquet_runs_round_trip_and_are_validated(tmp_path):
    pytest.importorskip("pyarrow")
    import pyarrow as pa
    import pyarrow.parquet as pq

    t = np.arange(1, 501) * 0.002
    run = runs.Run({"t_s": t, "Fz_n": np.sin(t) / 3}, {"stage": "I"})
    camp = runs.Campaign("p", [runs.Run(dict(run.data), {**run.meta, "name": "v0"})], {})
    root = runs.write_campaign(camp, tmp_path / "camp", run_format="parquet")
    back = runs.read_campaign(root).runs[0]
    assert back.path.suffix == ".parquet" and back.meta["stage"] == "I"
    assert np.array_equal(back["Fz_n"], run["Fz_n"]) and np.array_equal(back["t_s"], t)
    pq.write_table(pa.table({"t_s": t, "note": ["x"] * len(t)}), tmp_path / "s.parquet")
    with pytest.raises(RunFormatError, match="not a number") as err:
        runs.read_run(tmp_path / "s.parquet")
    assert err.value.column == "note"
    bad = pa.table({"t_s": pa.array(list(t[:-1]) + [None]), "Fz_n": t})
    pq.write_table(bad, tmp_path / "n.parquet")
    with pytest.raises(RunFormatError, match="NaN or inf"):
        runs.read_run(tmp_path / "n.parquet")
    (tmp_path / "x.parquet").write_text("not parquet")
    with pytest.raises(RunFormatError, match="cannot be read as Parquet"):
        runs.read_run(tmp_path / "x.parquet")


def test_estimated_cells_from_the_file_size(tmp_path):
    table = np.random.default_rng(3).normal(size=(5000, 8))
    path = tmp_path / "r.csv"
    path.write_text(",".join(f"c{i}_n" for i in range(8)) + "\n" + runs.format_rows(table))
    assert 0.8 * table.size < runs_io.estimated_cells(path) < 1.25 * table.size


def test_sizes_and_limits():
    assert parse_size("8G") == 8e9 and parse_size("512M") == 512e6
    assert parse_size("1.5GiB") == int(1.5 * 2**30) and parse_size("300mb") == 300e6
    with pytest.raises(ConfigError, match="cannot read"):
        parse_size("lots")
    with pytest.raises(ConfigError, match="under 64 MB"):
        parse_size("1k")
    with pytest.raises(MemoryLimitExceeded, match="about 3.00 GB, more than --max-memory 2.00"):
        check_estimate(3e9, 2e9, "diagnosing", "do less")
    check_estimate(3e9, None, "diagnosing", "do less")


def test_an_allocation_past_the_cap_is_an_error_with_advice():
    with pytest.raises(MemoryLimitExceeded, match="ran out of memory.*--max-memory.*do less"):
        with MemoryCap(parse_size("512M"), "the step", "do less"):
            np.ones(int(2e9 // 8) * 4)  # 8 GB: far past the cap
    np.ones(int(1e9 // 8))  # the cap is given back on leaving


def test_diagnose_refuses_a_campaign_larger_than_max_memory(tmp_path, capsys):
    camp = simulate_campaign(effect("none", 0.0), seed=0, n_train=2, n_diag=2, duration_s=4.0)
    root = runs.write_campaign(camp, tmp_path / "c")
    assert main(["diagnose", "linear", str(root), "--max-memory", "100M", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tusk: error: reading 4 run files needs about")
    assert "more than --max-memory 0.10 GB; raise --max-memory" in err[0]


def test_a_run_larger_than_max_memory_alone_is_refused_before_reading(tmp_path, capsys):
    header = ",".join(["t_s", *(f"x{i}_n" for i in range(40))])
    path = tmp_path / "long.csv"
    # 200,000 rows x 41 numbers: 66 MB as float64 (never read: refused from the file's size)
    path.write_text(header + "\n" + (",".join(["0"] * 41) + "\n") * 200_000)
    assert main(["diagnose", "linear", str(path), "--max-memory", "400M", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "the run long.csv (about" in err and "a run is read whole, not in chunks" in err


def test_progress_says_how_long_is_left():
    out = io.StringIO()
    bar = Progress(4, "job", stream=out)
    assert bar.time_left_s() is None
    bar._start -= 10.0  # 10 s for the first step
    bar.update(1)
    assert 29.0 < bar.time_left_s() < 32.0
    assert "about 30 s left" in out.getvalue()


def test_length_scale_makes_every_run_longer():
    base, long = paper_specs(), paper_specs(length_scale=4.0)
    assert [s.name for s in base] == [s.name for s in long]
    for a, b in zip(base, long, strict=True):
        assert b.duration_s == pytest.approx(4 * a.duration_s)
        if a.kind == "calibration":
            assert b.meta["hold_s"] == 4 * a.meta["hold_s"]
            assert b.meta["settle_s"] == a.meta["settle_s"]
    short = paper_specs(length_scale=0.25)  # the calibration grid is never shortened
    for a, b in zip(base, short, strict=True):
        k = 1.0 if a.kind == "calibration" else 0.25
        assert b.duration_s == pytest.approx(k * a.duration_s)
    with pytest.raises(ConfigError, match="length_scale"):
        paper_specs(length_scale=0)


def test_a_long_advance_runs_block_by_block_as_one_block(monkeypatch):
    """A run longer than a block (a lab-scale run) is the same run, to the rounding the
    block-versus-one-call test of the tunnel allows, and the paper campaign's runs stay one
    block (what they produce is unchanged)."""
    from tusk.tunnel import VirtualTunnel
    from tusk.tunnel import tunnel as tunnel_mod

    assert max(s.duration_s for s in paper_specs()) * 100.0 <= tunnel_mod.MAX_BLOCK_SAMPLES
    n = 500
    rng = np.random.default_rng(1)
    u = np.cumsum(rng.standard_normal((n, 4)), axis=0)
    alpha, beta = np.linspace(-4, 8, n), np.linspace(3, -2, n)
    one = VirtualTunnel("paper", seed=5).advance(u, alpha, beta, 20.0, 0.0)
    monkeypatch.setattr(tunnel_mod, "MAX_BLOCK_SAMPLES", 128)
    blocks = VirtualTunnel("paper", seed=5).advance(u, alpha, beta, 20.0, 0.0)
    for c, values in one.items():
        atol = 0.151 if c.endswith("_pa") else 1e-9  # a rounding tie flips one LSB at most
        np.testing.assert_allclose(blocks[c], values, rtol=0, atol=atol, err_msg=c)


def test_runs_written_as_they_come_read_back_as_the_campaign(tmp_path):
    """``write_campaign_runs`` takes a generator (each run written, then let go) and writes the
    folder ``write_campaign`` writes."""
    from tusk.tunnel import generate_runs
    from tusk.tunnel import simulate_campaign as tunnel_campaign

    meta, each = generate_runs(quick=True, quiet=True, length_scale=0.05)
    written = runs.write_campaign_runs("paper", each, tmp_path / "streamed", meta)
    whole = tunnel_campaign(quick=True, quiet=True, length_scale=0.05)
    runs.write_campaign(whole, tmp_path / "whole")
    assert [w["name"] for w in written] == [r.name for r in whole.runs]
    assert [w["samples"] for w in written] == [len(r) for r in whole.runs]
    for name in ["campaign.json", *(f"{r.name}.csv" for r in whole.runs)]:
        assert (tmp_path / "streamed" / name).read_bytes() == (
            tmp_path / "whole" / name
        ).read_bytes()


def test_the_compiled_servo_loop_equals_the_numpy_loop(monkeypatch):
    from tusk.residuals import actuator, servo_kernel

    if not servo_kernel.AVAILABLE:
        pytest.skip("numba is not installed (the fast extra): only the numpy loop runs")
    rng = np.random.default_rng(2)
    ts = [np.arange(n) * 0.01 for n in (400, 250, 400)]
    xs = [np.cumsum(rng.standard_normal((len(t), 4)), axis=0) for t in ts]
    args = (ts, xs, [150.0, 60.0, np.inf, 25.0], [0.0, 1.0, 3.0, 0.5], [0.03, 0.0, 0.02, 0.0])
    compiled = actuator.rate_and_backlash_runs(*args, stride=2)
    monkeypatch.setattr(servo_kernel, "AVAILABLE", False)
    plain = actuator.rate_and_backlash_runs(*args, stride=2)
    for a, b in zip(compiled, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_linear_model_fits_block_by_block_as_whole(lagged, monkeypatch):
    """The normal equations summed over blocks of rows (a lab-scale campaign's design is never
    formed whole) give the fit of the whole design, to rounding."""
    from tusk.residuals import linear

    model, val = lagged
    whole = LinearAffineModel().fit(val).coef_
    monkeypatch.setattr(linear, "FIT_ROWS", 777)
    blocks = LinearAffineModel().fit(val).coef_
    np.testing.assert_allclose(blocks, whole, rtol=1e-9, atol=1e-12 * np.abs(whole).max())


def test_large_arrays_on_heap_sets_glibc_once_and_gives_the_memory_back(monkeypatch):
    """The allocator setting of the diagnosis (tusk.residuals.heap): set once for nested uses,
    glibc's defaults and a malloc_trim on leaving the outermost; where there is no glibc, no-op."""
    from tusk.residuals import heap

    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append(("mallopt", param, value))
            return 1

        def malloc_trim(self, pad):
            calls.append(("trim", pad))
            return 1

    monkeypatch.setattr(heap, "_libc", lambda: FakeLibc())
    with heap.large_arrays_on_heap(mmap_bytes=2**30, trim_bytes=2**28):
        with heap.large_arrays_on_heap():
            pass
        assert calls == [
            ("mallopt", heap.M_MMAP_THRESHOLD, 2**30),
            ("mallopt", heap.M_TRIM_THRESHOLD, 2**28),
        ]
    assert calls[2:] == [
        ("mallopt", heap.M_MMAP_THRESHOLD, 128 * 1024),
        ("mallopt", heap.M_TRIM_THRESHOLD, 128 * 1024),
        ("trim", 0),
    ]
    monkeypatch.setattr(heap, "_libc", lambda: None)
    with heap.large_arrays_on_heap():
        pass
    assert len(calls) == 5

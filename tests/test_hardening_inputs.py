"""Bad input ends in exit status 2 and one message naming the file, the field or row, the
problem and the fix; never a traceback, a hang, or a quote of a file outside the campaign.

The cases of issue 15 (categories 6 to 10), on a small synthetic campaign and a model with random
weights of the declared architecture, through ``tusk evaluate`` / ``tusk train`` in-process.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.damage import edit_index, header_edit, rewrite_safetensors, tensor_edit
from tusk import cli
from tusk.errors import ModelFileError, RunFormatError
from tusk.learning.filecheck import expected_weight_shapes
from tusk.learning.model import WrenchModel, load_model
from tusk.learning.specs import model_spec
from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign
from tusk.runs import PLAUSIBLE_LIMITS, read_campaign, read_run, write_campaign
from tusk.textio import MAX_JSON_DEPTH, parse_json, parse_number

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    base = tmp_path_factory.mktemp("hardening")
    camp = synthetic_campaign(seed=0, n_training=2, speeds=(10,), duration_s=2.0, rate_hz=25.0)
    write_campaign(camp, base / "good")
    spec = model_spec("affine-sym")
    rng = np.random.default_rng(0)
    shapes = expected_weight_shapes(spec.structure, spec.n_obs, width=8, depth=3)
    weights = {k: (0.1 * rng.normal(size=s)).astype(np.float32) for k, s in shapes.items()}
    n = spec.n_obs
    norm = {
        "o_mean": np.zeros(n),
        "o_scale": np.full(n, 10.0),
        "u_scale": np.full(4, 10.0),
        "y_mean": np.zeros(6),
        "y_scale": np.ones(6),
    }
    model = WrenchModel(
        spec, weights, norm, width=8, depth=3, calibration=LinearProbeCalibration()
    )
    model.save(base / "model.safetensors")
    return {"base": base, "campaign": base / "good", "model": base / "model.safetensors"}


def run_cli(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    rc = cli.main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def assert_refused(rc: int, err: str, *names: str) -> str:
    """Exit 2, one ``tusk: error:`` line, naming each of ``names``."""
    lines = [ln for ln in err.splitlines() if ln.startswith("tusk: error:")]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


# -- files of a run and its campaign ---------------------------------------------------------
def copy_campaign(fixtures, name: str) -> Path:
    dst = fixtures["base"] / name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(fixtures["campaign"], dst)
    return dst


def validation_run(camp: Path) -> Path:
    return next(camp.glob("val_*I.csv"))


def set_cell(text: str, value: str, row: int = 3, col: int = 1) -> str:
    lines = text.split("\n")
    cells = lines[row].split(",")
    cells[col] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines)


RUN_DAMAGE = {
    "non-UTF-8 byte": (lambda t: set_cell(t, "1.0").encode() + b"\xff", "not UTF-8"),
    "UTF-16": (lambda t: t.encode("utf-16"), "UTF-16"),
    "header over the field limit": (lambda t: ("x" * 140_000 + "_s," + t).encode(), "CSV"),
    "comment row": (lambda t: set_cell(t, "#1.0", col=0).encode(), "non-numeric"),
    "digit separator": (lambda t: set_cell(t, "1_0").encode(), "non-numeric"),
    "1e30 Pa": (lambda t: set_cell(t, "1e30").encode(), "implausible"),
    "-2e6 Pa": (lambda t: set_cell(t, "-2e6").encode(), "implausible"),
}


@pytest.mark.parametrize("case", RUN_DAMAGE)
def test_a_damaged_run_file_is_refused_naming_it(fixtures, capsys, case):
    damage, words = RUN_DAMAGE[case]
    camp = copy_campaign(fixtures, "run_" + case.replace(" ", "_"))
    run = validation_run(camp)
    run.write_bytes(damage(run.read_text()))
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    assert_refused(rc, err, run.name, words)


def test_the_plausibility_limit_names_the_row_and_the_column(fixtures):
    camp = copy_campaign(fixtures, "plausible")
    run = validation_run(camp)
    run.write_text(set_cell(run.read_text(), "-2e6", row=5, col=24))  # Fz_n
    with pytest.raises(RunFormatError) as exc:
        read_run(run)
    assert exc.value.row == 5 and exc.value.column == "Fz_n"
    assert f"{PLAUSIBLE_LIMITS['N']:g}" in str(exc.value) and "docs/runs.md" in str(exc.value)


def test_a_byte_order_mark_is_read(fixtures, capsys):
    camp = copy_campaign(fixtures, "bom")
    run = validation_run(camp)
    run.write_bytes(b"\xef\xbb\xbf" + run.read_bytes())
    assert read_run(run).columns[0] == "t_s"
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    assert rc == 0, err


SIDECAR_DAMAGE = {
    "non-UTF-8": (b'{"stage": "I\xff"}', "not UTF-8"),
    "UTF-16": ('{"stage": "I"}'.encode("utf-16"), "UTF-16"),
    "nested 50k deep": (b'{"a": ' + b"[" * 50_000 + b"]" * 50_000 + b"}", "nested deeper"),
    "5000-digit integer": (b'{"seed": ' + b"9" * 5000 + b"}", "digits"),
    "NaN": (b'{"tunnel_speed_mps": NaN}', "NaN"),
    "speed a list": (b'{"tunnel_speed_mps": [10]}', "tunnel_speed_mps"),
    "stage a number": (b'{"stage": 2}', "stage"),
}


@pytest.mark.parametrize("case", SIDECAR_DAMAGE)
def test_a_damaged_sidecar_is_refused_naming_it(fixtures, capsys, case):
    data, words = SIDECAR_DAMAGE[case]
    camp = copy_campaign(fixtures, "side_" + case.replace(" ", "_"))
    sidecar = validation_run(camp).with_suffix(".json")
    sidecar.write_bytes(data)
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    assert_refused(rc, err, sidecar.name, words)


@pytest.mark.parametrize("value", [123, None, ["a.csv"], ""])
def test_a_campaign_entry_that_is_not_a_file_name_is_refused(fixtures, capsys, value):
    camp = copy_campaign(fixtures, "entry")
    edit_index(camp, lambda i: i["runs"][0].update(file=value))
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    assert_refused(rc, err, "campaign.json", "runs[0]")


@pytest.mark.parametrize("target", ["../../../../etc/passwd", "/etc/passwd", "/proc/self/status"])
def test_campaign_entries_stay_in_the_folder(fixtures, capsys, target):
    camp = copy_campaign(fixtures, "escape")
    edit_index(camp, lambda i: i["runs"][-1].update(file=target))
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    line = assert_refused(rc, err, "campaign.json", target)
    assert "root:" not in err and "Name:" not in err and ("outside" in line or "absolute" in line)


def test_a_symlink_out_of_the_campaign_is_refused_and_not_quoted(fixtures, capsys, tmp_path):
    secret = tmp_path / "secret.csv"
    secret.write_text("password-hunter2,x\n1,2\n")
    camp = copy_campaign(fixtures, "symlink")
    (camp / "link.csv").symlink_to(secret)
    edit_index(camp, lambda i: i["runs"][-1].update(file="link.csv"))
    rc, err = run_cli(["evaluate", fixtures["model"], camp], capsys)
    assert_refused(rc, err, "link.csv", "outside")
    assert "hunter2" not in err


def test_a_symlink_inside_the_campaign_is_fine(fixtures):
    camp = copy_campaign(fixtures, "symlink_in")
    run = validation_run(camp)
    (camp / "alias.csv").symlink_to(run.name)
    edit_index(camp, lambda i: i["runs"][-1].update(file="alias.csv"))
    assert len(read_campaign(camp)) > 0


def test_a_run_listed_twice_is_an_error(fixtures):
    camp = copy_campaign(fixtures, "twice")
    edit_index(
        camp, lambda i: i["runs"].append({**i["runs"][0], "file": "./" + i["runs"][0]["file"]})
    )
    with pytest.raises(RunFormatError, match=r"again \(runs\[0\] lists it too\)"):
        read_campaign(camp)


def test_a_cell_is_quoted_short(fixtures):
    camp = copy_campaign(fixtures, "long_cell")
    run = validation_run(camp)
    run.write_text(set_cell(run.read_text(), "y" * 5000))
    with pytest.raises(RunFormatError) as exc:
        read_run(run)
    assert len(str(exc.value)) < 400


# -- model files ------------------------------------------------------------------------------
MODEL_DAMAGE = {
    "NaN weights": (tensor_edit("hidden.0.weight", lambda a: a * np.nan), "NaN"),
    "inf weights": (tensor_edit("head_b.bias", lambda a: a + np.inf), "NaN or inf"),
    "F32 relabelled I32": (tensor_edit("head_a.weight", lambda a: a, "I32"), "int32"),
    "float16": (
        lambda h, t: (
            h,
            {
                **t,
                "head_a.weight": [
                    "F16",
                    t["head_a.weight"][1],
                    np.frombuffer(t["head_a.weight"][2], np.float32).astype(np.float16).tobytes(),
                ],
            },
        ),
        "float16",
    ),
    "an extra tensor": (
        lambda h, t: (h, {**t, "extra": ["F32", [2], np.zeros(2, np.float32).tobytes()]}),
        "unexpected extra",
    ),
    "a missing tensor": (
        lambda h, t: (h, {k: v for k, v in t.items() if k != "head_b.bias"}),
        "missing head_b.bias",
    ),
    "first layer 8x20": (
        tensor_edit("hidden.0.weight", lambda a: np.hstack([a, np.zeros((8, 7), a.dtype)])),
        "(8, 20)",
    ),
    "reshaped, same bytes": (
        tensor_edit("hidden.0.weight", lambda a: a.reshape(13, 8)),
        "(13, 8)",
    ),
    "NaN normalization": (
        lambda h, t: (
            json.dumps(
                {**h, "normalization": {**h["normalization"], "y_scale": [float("nan")] * 6}}
            ),
            t,
        ),
        "NaN",
    ),
    "zero scale": (
        lambda h, t: ({**h, "normalization": {**h["normalization"], "o_scale": [0.0] * 13}}, t),
        "scale",
    ),
    "architecture null": (header_edit(architecture=None), "architecture"),
    "architecture a list": (header_edit(architecture=[64, 3]), "architecture"),
    "normalization a list": (header_edit(normalization=[1, 2]), "normalization"),
    "training a list": (header_edit(training=[1]), "training"),
    "width a string": (
        lambda h, t: ({**h, "architecture": {**h["architecture"], "width": "8"}}, t),
        "width",
    ),
    "header nested 50k deep": (
        lambda h, t: ('{"a": ' + "[" * 50_000 + "]" * 50_000 + "}", t),
        "nested",
    ),
    "header with a 5000-digit integer": (
        lambda h, t: (json.dumps(h)[:-1] + ', "x": ' + "9" * 5000 + "}", t),
        "digits",
    ),
    "header a list": (lambda h, t: ("[1, 2]", t), "not an object"),
}


@pytest.mark.parametrize("case", MODEL_DAMAGE)
def test_a_damaged_model_file_is_refused_naming_it(fixtures, capsys, case):
    edit, words = MODEL_DAMAGE[case]
    path = rewrite_safetensors(
        fixtures["model"], fixtures["base"] / f"{case.replace(' ', '_')}.safetensors", edit
    )
    with pytest.raises(ModelFileError, match=r".*") as exc:
        load_model(path)
    assert path.name in str(exc.value) and words in str(exc.value), str(exc.value)
    rc, err = run_cli(["evaluate", path, fixtures["campaign"]], capsys)
    assert_refused(rc, err, path.name)


def test_the_intact_model_loads_and_evaluates(fixtures, capsys):
    path = rewrite_safetensors(
        fixtures["model"], fixtures["base"] / "same.safetensors", lambda h, t: (h, t)
    )
    assert load_model(path).width == 8
    rc, err = run_cli(["evaluate", path, fixtures["campaign"]], capsys)
    assert rc == 0, err


def test_an_embedded_calibration_error_names_the_model_file(fixtures, capsys):
    def bad(h, t):
        return {**h, "calibration": {**h["calibration"], "kind": "probe_calibration"}}, t

    path = rewrite_safetensors(fixtures["model"], fixtures["base"] / "badcal.safetensors", bad)
    rc, err = run_cli(["evaluate", path, fixtures["campaign"]], capsys)
    line = assert_refused(rc, err, "badcal.safetensors", "embedded calibration")
    assert "/tmp" not in line.replace(str(fixtures["base"]), "")


# -- JSON and numbers ---------------------------------------------------------------------------
def test_json_depth_limit_is_exact():
    ok = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert parse_json(ok, "x", RunFormatError) is not None
    with pytest.raises(RunFormatError, match="nested deeper"):
        parse_json("[" + ok + "]", "x", RunFormatError)
    assert parse_json(
        '{"a": "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[["}',
        "x",
        RunFormatError,
    )


@pytest.mark.parametrize("cell", ["1_0", "0x10", "١", "1d5", "", "--1", "1e", "inf5"])
def test_only_plain_numbers_are_numbers(cell):
    assert parse_number(cell) is None


@pytest.mark.parametrize(
    "cell,value", [("1", 1.0), (" -2.5e3 ", -2500.0), (".5", 0.5), ("1.", 1.0)]
)
def test_plain_numbers_parse(cell, value):
    assert parse_number(cell) == value


# -- warnings -----------------------------------------------------------------------------------
def test_a_third_party_warning_is_one_line_and_does_not_hang():
    code = (
        "import warnings\n"
        "from tusk.cli import one_line_warnings\n"
        "with one_line_warnings():\n"
        "    warnings.warn('a library\\nsays so', RuntimeWarning)\n"
        "print('returned')\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=30, cwd=ROOT
    )
    assert p.stdout.strip() == "returned"
    assert p.stderr.strip() == "tusk: warning: RuntimeWarning: a library says so"


# -- calibration files ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def calibration_file(tmp_path_factory):
    from tusk.calibration import ProbeCalibrator
    from tusk.calibration.sphere import sphere_pressures_pa

    rng = np.random.default_rng(1)
    a, b = rng.uniform(-12, 12, 200), rng.uniform(-12, 12, 200)
    q = rng.uniform(60, 100, 200)
    p = sphere_pressures_pa(a, b, q, cp_offsets=[0.0, 0.01, -0.01, 0.015, 0.0])
    cal = ProbeCalibrator("nn", max_steps=8, width=8).fit(p, a, b, q, seed=3)
    return cal.save(tmp_path_factory.mktemp("cal") / "probe.safetensors")


def test_the_intact_calibration_loads(calibration_file):
    from tusk.calibration import load_calibration

    assert load_calibration(calibration_file).method_ == "nn"


def first_nn_weight(tensors) -> str:
    return next(k for k, (d, s, _) in tensors.items() if k.startswith("nn.") and len(s) == 2)


@pytest.mark.parametrize(
    "case",
    ["transposed", "NaN", "float16"],
)
def test_a_damaged_calibration_file_is_refused(calibration_file, tmp_path, case):
    from tusk.calibration import load_calibration

    def edit(h, t):
        name = first_nn_weight(t)
        d, s, data = t[name]
        a = np.frombuffer(data, np.float32 if d == "F32" else np.float64).reshape(s).copy()
        if case == "transposed":
            t[name] = [d, [s[1], s[0]], a.T.copy().tobytes()]
        elif case == "NaN":
            t[name] = [d, s, (a * np.nan).tobytes()]
        else:
            t[name] = ["F16", s, a.astype(np.float16).tobytes()]
        return h, t

    path = rewrite_safetensors(calibration_file, tmp_path / f"{case}.safetensors", edit)
    with pytest.raises(ModelFileError) as exc:
        load_calibration(path)
    assert path.name in str(exc.value)

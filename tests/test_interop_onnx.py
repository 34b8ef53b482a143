"""tusk export --onnx: the graph computes what the numpy fast path computes, for every model kind
and both parameterizations, NaN where the fast path gives NaN."""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_learning_models import AFFINE, UNSTRUCTURED, inputs, random_model
from tusk.cli import main
from tusk.learning import SCALINGS

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from tusk.interop.onnx_ import build_graph, compare, export_onnx, session  # noqa: E402

U0 = (1.0, -2.0, 0.5, 3.0)  # a linearization point off zero: A = F(o, u0) - B u0 is exercised


@pytest.mark.parametrize("scaling", SCALINGS)
@pytest.mark.parametrize("name", AFFINE + UNSTRUCTURED)
def test_onnx_matches_the_fast_path(name, scaling):
    model = random_model(name, scaling=scaling, u0=U0)
    o, _ = inputs(model, 300)
    for dtype, rel in (("float32", 1e-5), ("float64", 1e-12)):
        check = compare(model, session(build_graph(model, dtype=dtype)), o)
        assert check["A_max_rel"] < rel and check["B_max_rel"] < rel, (dtype, check)


def test_onnx_float32_holds_when_the_normalization_mean_dwarfs_the_scale():
    """A V / V_r column near 1 with a spread of 1e-3: folding the mean into the bias would lose
    digits in float32; the graph normalizes explicitly."""
    model = random_model("affine-sym", scaling="dynamic-pressure")
    model.norm["o_mean"][[0, 3]] = 0.98
    model.norm["o_scale"][[0, 3]] = 1e-3
    model = type(model)(
        model.spec,
        model.weights,
        model.norm,
        width=model.width,
        depth=model.depth,
        scaling=model.scaling,
    )
    o, _ = inputs(model, 300)
    o[:, 3] = o[:, 0] * (1 - 1e-3 * np.abs(np.random.default_rng(0).normal(size=300)))
    check = compare(model, session(build_graph(model, dtype="float32")), o)
    assert check["A_max_rel"] < 1e-5 and check["B_max_rel"] < 1e-5, check


def test_no_usable_airspeed_gives_nan_as_on_the_fast_path():
    model = random_model("affine-sym", scaling="dynamic-pressure")
    o, _ = inputs(model, 4)
    o[1, [0, 3]] = -1.0  # no positive speed
    o[2, 3] = np.nan
    A, B = session(build_graph(model, dtype="float64")).run(None, {"o": o})
    A_ref, _ = model.affine_terms(o)
    np.testing.assert_array_equal(np.isnan(A), np.isnan(A_ref))
    assert np.isnan(A[1]).all() and np.isnan(B[2]).all() and np.isfinite(A[0]).all()


def test_cli_export_writes_a_file_with_the_metadata(tmp_path, capsys):
    import onnx

    model = random_model("affine-sym", scaling="dynamic-pressure")
    model.save(tmp_path / "m.safetensors")
    status = main(["export", str(tmp_path / "m.safetensors"), "--onnx", str(tmp_path / "m.onnx")])
    out = capsys.readouterr().out
    assert status == 0 and "max |dA|" in out
    meta = {p.key: p.value for p in onnx.load(tmp_path / "m.onnx").metadata_props}
    assert meta["tusk.scaling"] == "dynamic-pressure" and "V0" in meta["tusk.observation"]


def test_export_refuses_what_is_not_a_wrench_network(tmp_path):
    from tusk.errors import ModelFileError

    with pytest.raises(ModelFileError, match="no folded network"):
        export_onnx(object(), tmp_path / "x.onnx")

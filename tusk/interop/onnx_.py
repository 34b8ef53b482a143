"""The wrench network as an ONNX graph: o -> (A(o), B(o)), for onnxruntime or TensorRT on a
Jetson.

The graph is built with the onnx helper API from the model's numpy weights, the same ones the
numpy fast path (:class:`tusk.learning.fastpath.FastWrench`) evaluates, so it computes what the
fast path computes, inside one graph and with nothing to apply by hand beside it:

1. dynamic-pressure scaling (models with ``scaling = "dynamic-pressure"``):
   ``V_r = max(V0, V1)`` (NaN unless finite and positive), ``o~ = o / d`` with
   ``d = [V_r, 1, 1, V_r, 1, 1, V_r^2 ... V_r^2]``;
2. the normalization ``(o~ - o_mean) / o_scale`` and the tanh layers (the first layer's
   normalization stays explicit, not folded into its bias as on the fast path: see
   :func:`_trunk`);
3. the heads, with the output normalization folded in (``y_mean + y_scale W``, B over
   ``u_scale``): affine models read A (6) and B (6 x 4) off one output layer; unstructured models
   give the linearization at ``u0`` by the same forward-mode chain as the fast path
   (``J_1 = diag(1 - h_1^2) W_1u``, ``J_l = diag(1 - h_l^2) W_l J_{l-1}``, ``B = W_out J``,
   ``A = F(o, u0) - B u0``);
4. ``A, B`` times ``V_r^2`` (scaled models).

Input ``o`` (N, n_obs) and outputs ``A`` (N, 6) [N, N m], ``B`` (N, 6, 4) [N/deg, N m/deg] in
float32 (default) or float64; the observation's names and order, the controls, the wrench and
the scaling are in the model's metadata (``metadata_props``). The observation comes from the
probe calibration as in the onboard loop (:meth:`WrenchModel.observation_frame`); the calibration
is not in the graph.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import MissingOptionalDependency, ModelFileError
from ..learning.scaling import V0_COL, V1_COL
from ..learning.specs import N_FLOW, N_U, N_Y

OPSET = 17
_EXTRA = "onnx"


def _onnx():
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError as exc:
        raise MissingOptionalDependency("onnx", _EXTRA, "ONNX export") from exc
    return onnx, TensorProto, helper, numpy_helper


class _Graph:
    """A small builder: constants and nodes with generated names."""

    def __init__(self, dtype) -> None:
        self.onnx, self.TP, self.helper, self.nh = _onnx()
        self.dtype = np.dtype(dtype)
        self.nodes, self.inits, self._n = [], [], 0

    def name(self, base: str) -> str:
        self._n += 1
        return f"{base}_{self._n}"

    def const(self, value, base: str = "c", dtype=None) -> str:
        name = self.name(base)
        arr = np.asarray(value, dtype=dtype or self.dtype)
        self.inits.append(self.nh.from_array(arr, name))
        return name

    def op(self, op_type: str, *inputs: str, base: str | None = None, **attrs) -> str:
        out = self.name(base or op_type.lower())
        self.nodes.append(self.helper.make_node(op_type, list(inputs), [out], **attrs))
        return out


def _scale(g: _Graph, o: str, n_obs: int) -> tuple[str, str]:
    """(o~, V_r^2 (N, 1)) nodes, with the fast path's NaN for an unusable V_r."""
    idx0, idx1 = g.const([V0_COL], dtype=np.int64), g.const([V1_COL], dtype=np.int64)
    v0 = g.op("Gather", o, idx0, axis=1)  # (N, 1)
    v1 = g.op("Gather", o, idx1, axis=1)
    vr = g.op("Max", v0, v1)
    ok = g.op("And", g.op("Greater", vr, g.const(0.0)), g.op("Less", vr, g.const(np.inf)))
    vr = g.op("Where", ok, vr, g.const(np.nan), base="vr")
    q = g.op("Mul", vr, vr, base="q")
    mask_v, mask_q = np.zeros(n_obs), np.zeros(n_obs)
    mask_v[[V0_COL, V1_COL]] = 1.0
    mask_q[N_FLOW:] = 1.0
    ones = 1.0 - mask_v - mask_q
    den = g.op(
        "Add",
        g.op("Add", g.op("Mul", vr, g.const(mask_v)), g.op("Mul", q, g.const(mask_q))),
        g.const(ones),
        base="den",
    )
    return g.op("Div", o, den, base="o_scaled"), q


def _trunk(g: _Graph, x: str, model, u_bias=None) -> list[str]:
    """The tanh layers. The first normalizes explicitly, ``(o - o_mean) / o_scale`` before the
    raw weights: the fast path's folded bias ``b - W o_mean / o_scale`` cancels digits when
    ``|o_mean| >> o_scale`` (a V / V_r column near 1), harmless in float64, not in float32."""
    fast, n_obs = model.fast, model.fast.n_obs
    W1 = np.asarray(model.weights["hidden.0.weight"], dtype=float)[:, :n_obs]
    b1 = np.asarray(model.weights["hidden.0.bias"], dtype=float)
    if u_bias is not None:
        b1 = b1 + u_bias
    x = g.op("Div", g.op("Sub", x, g.const(model.norm["o_mean"])), g.const(model.norm["o_scale"]))
    hs = []
    for i in range(len(fast.WT)):
        WT, b = (W1.T, b1) if i == 0 else (fast.WT[i], fast.b[i])
        x = g.op("Tanh", g.op("Add", g.op("MatMul", x, g.const(WT)), g.const(b)), base=f"h{i}")
        hs.append(x)
    return hs


def build_graph(model, *, dtype="float32"):
    """The ONNX ModelProto of ``model`` (a :class:`tusk.learning.WrenchModel`)."""
    fast = getattr(model, "fast", None)
    if fast is None:
        raise ModelFileError(
            f"{type(model).__name__} has no folded network to export; ONNX export takes a "
            "trained wrench model (tusk train)"
        )
    g = _Graph(dtype)
    n_obs = fast.n_obs
    x, q = ("o", None)
    if fast.scaled:
        x, q = _scale(g, "o", n_obs)
    if fast.structure == "affine":
        h = _trunk(g, x, model)[-1]
        out = g.op("Add", g.op("MatMul", h, g.const(fast.W_outT)), g.const(fast.b_out))
        if q is not None:
            out = g.op("Mul", out, q)
        starts, ends = g.const([0], dtype=np.int64), g.const([N_Y], dtype=np.int64)
        last = g.const([N_Y + N_Y * N_U], dtype=np.int64)
        axis = g.const([1], dtype=np.int64)
        A = g.op("Slice", out, starts, ends, axis, base="A_")
        B = g.op(
            "Reshape",
            g.op("Slice", out, ends, last, axis),
            g.const([-1, N_Y, N_U], dtype=np.int64),
            base="B_",
        )
    else:
        hs = _trunk(g, x, model, fast.W1u @ fast.u0)  # the first layer at u0
        one = g.const(1.0)
        jt = None
        for i, h in enumerate(hs):
            d = g.op(
                "Unsqueeze", g.op("Sub", one, g.op("Mul", h, h)), g.const([1], dtype=np.int64)
            )
            prev = g.const(fast.W1uT[None]) if i == 0 else g.op("MatMul", jt, g.const(fast.WT[i]))
            jt = g.op("Mul", prev, d, base=f"jt{i}")  # (N, 4, H)
        F = g.op("Add", g.op("MatMul", hs[-1], g.const(fast.W_outT)), g.const(fast.b_out))
        B = g.op("Transpose", g.op("MatMul", jt, g.const(fast.W_outT)), perm=[0, 2, 1])
        if q is not None:
            F = g.op("Mul", F, q)
            B = g.op("Mul", B, g.op("Unsqueeze", q, g.const([2], dtype=np.int64)))
        # B u0 as a product and a sum: onnxruntime 1.32's fusion of Transpose into a MatMul
        # with a 1-D operand gives a wrong result (the tests compare with the fast path)
        Bu0 = g.op(
            "ReduceSum",
            g.op("Mul", B, g.const(fast.u0)),
            g.const([2], dtype=np.int64),
            keepdims=0,
        )
        A = g.op("Sub", F, Bu0, base="A_")
    g.nodes.append(g.helper.make_node("Identity", [A], ["A"]))
    g.nodes.append(g.helper.make_node("Identity", [B], ["B"]))
    elem = g.TP.FLOAT if g.dtype == np.float32 else g.TP.DOUBLE
    graph = g.helper.make_graph(
        g.nodes,
        f"tusk_{model.name}",
        [g.helper.make_tensor_value_info("o", elem, ["N", n_obs])],
        [
            g.helper.make_tensor_value_info("A", elem, ["N", N_Y]),
            g.helper.make_tensor_value_info("B", elem, ["N", N_Y, N_U]),
        ],
        g.inits,
    )
    proto = g.helper.make_model(
        graph,
        opset_imports=[g.helper.make_opsetid("", OPSET)],
        producer_name="tusk",
        doc_string=__doc__.split("\n\n")[0],
    )
    proto.ir_version = 8  # readable by onnxruntime >= 1.10 and TensorRT 8
    g.helper.set_model_props(proto, _metadata(model, fast))
    g.onnx.checker.check_model(proto)
    return proto


def _metadata(model, fast) -> dict[str, str]:
    header = model.header()
    return {
        "tusk.model": str(model.name),
        "tusk.structure": fast.structure,
        "tusk.scaling": header["scaling"],
        "tusk.observation": json.dumps(header["observation"]),
        "tusk.controls": json.dumps(header["controls"]),
        "tusk.wrench": json.dumps(header["wrench"]),
        "tusk.u0_deg": json.dumps(header["u0_deg"]),
        "tusk.units": "o: m/s, deg, Pa as named; A: N, N m; B: N/deg, N m/deg",
        "tusk.conventions": "tusk-1",
    }


def export_onnx(model, path: str | Path, *, dtype="float32") -> Path:
    """Write ``model`` as an ONNX file at ``path``."""
    path = Path(path)
    proto = build_graph(model, dtype=dtype)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(proto.SerializeToString())
    return path


def session(path_or_proto, *, threads: int = 1):
    """An onnxruntime session (``threads`` intra-op threads) for a file or a ModelProto."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise MissingOptionalDependency("onnxruntime", _EXTRA, "running ONNX models") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    if isinstance(path_or_proto, (str, Path)):
        src = str(path_or_proto)
    else:
        src = path_or_proto.SerializeToString()
    return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])


def compare(model, sess, o: np.ndarray) -> dict:
    """Max |difference| of the session's (A, B) to the numpy fast path on observations ``o``,
    absolute and relative to each output's largest magnitude."""
    dtype = np.float32 if sess.get_inputs()[0].type == "tensor(float)" else np.float64
    A_o, B_o = sess.run(["A", "B"], {"o": np.ascontiguousarray(o, dtype=dtype)})
    A_n, B_n = model.affine_terms(np.asarray(o, dtype=float))
    out = {"samples": int(len(o))}
    for key, got, ref in (("A", A_o, A_n), ("B", B_o, B_n)):
        diff = float(np.nanmax(np.abs(got.astype(float) - ref)))
        scale = float(np.nanmax(np.abs(ref)))
        out[f"{key}_max_abs"] = diff
        out[f"{key}_max_rel"] = diff / scale if scale > 0 else diff
        out[f"{key}_nan_agree"] = bool(np.array_equal(np.isnan(got), np.isnan(ref)))
    return out


def synthetic_observations(n_obs: int, n: int, seed: int = 0) -> np.ndarray:
    """Observations like the tunnel's: probe speeds 6-15 m/s, angles of a few degrees, taps of
    the order of the dynamic pressure [Pa]."""
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(6.0, 15.0, n)
    v1 = v0 * (1 + 0.05 * rng.normal(size=n))
    angles = rng.normal(0.0, 5.0, size=(n, 4))
    taps = 0.6 * v0[:, None] ** 2 * rng.normal(0.0, 0.5, size=(n, 7))
    return np.column_stack([v0, angles[:, :2], v1, angles[:, 2:], taps])[:, :n_obs]


def validation_observations(model, data: Path, n: int) -> np.ndarray:
    """Up to ``n`` finite observations of ``data``'s validation runs, evenly spaced."""
    from ..runs import read_runs

    campaign = read_runs(data)
    runs = campaign.by_role("validation") or campaign.runs
    o = np.concatenate([model.observation(r, invalid="nan") for r in runs])
    o = o[np.isfinite(o).all(axis=1)]
    if len(o) > n:
        o = o[np.linspace(0, len(o) - 1, n).astype(int)]
    return o

"""``tusk export``: write a trained wrench model as ONNX, checked against the numpy fast path."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import add_common, emit_json

EPILOG = """\
The graph takes the observation o (N, 13 or 6 without taps: V0, alpha0, beta0, V1, alpha1,
beta1, ps0..ps6 in m/s, deg, Pa) and returns A (N, 6) [N, N m] and B (N, 6, 4) [N/deg, N m/deg]
with y = A + B u. The normalization and the dynamic-pressure scaling are inside the graph; the
probe calibration is not (compute o as the onboard loop does). The file is checked with
onnxruntime against the numpy fast path: on the observations of DATA's validation runs with
--data, else on synthetic observations at 6-15 m/s. See docs/interop.md.

examples:
  tusk export affine_sym.safetensors --onnx affine_sym.onnx --data campaign/
"""


def register(commands) -> None:
    p = commands.add(
        "export",
        "write a trained wrench model as ONNX (A(o), B(o)) for the Jetson",
        description=EPILOG,
    )
    p.add_argument("model", type=Path, help="model file written by `tusk train`")
    p.add_argument("--onnx", type=Path, required=True, metavar="OUT.onnx", help="file to write")
    p.add_argument(
        "--dtype",
        choices=("float32", "float64"),
        default="float32",
        help="the graph's float type (default float32)",
    )
    p.add_argument(
        "--data",
        type=Path,
        metavar="CAMPAIGN",
        help="check on the observations of this campaign's validation runs",
    )
    p.add_argument(
        "--samples", type=int, default=10_000, help="observations to check on (default 10000)"
    )
    add_common(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..interop.onnx_ import (
        compare,
        export_onnx,
        session,
        synthetic_observations,
        validation_observations,
    )
    from ..learning import load_model

    model = load_model(args.model)
    path = export_onnx(model, args.onnx, dtype=args.dtype)
    if args.data is not None:
        o, where = validation_observations(model, args.data, args.samples), f"{args.data}"
    else:
        o, where = synthetic_observations(model.n_obs, args.samples), "synthetic observations"
    check = compare(model, session(path), o)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB, {args.dtype}, model {model.name})")
    print(
        f"onnxruntime vs numpy fast path on {check['samples']} observations of {where}: "
        f"max |dA| {check['A_max_abs']:.3g} ({check['A_max_rel']:.2g} of max |A|), "
        f"max |dB| {check['B_max_abs']:.3g} ({check['B_max_rel']:.2g} of max |B|)"
    )
    emit_json(args, {"onnx": str(path), "dtype": args.dtype, "check": {**check, "on": where}})
    return 0

"""``tusk export``: write a trained wrench model as ONNX, checked against the numpy fast path."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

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


def run(args: argparse.Namespace) -> int:
    from ..interop.onnx_ import compare, export_onnx, session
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

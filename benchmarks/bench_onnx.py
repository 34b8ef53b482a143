"""ONNX export of a wrench model: accuracy against the numpy fast path and single-sample time.

    python benchmarks/bench_onnx.py --model affine_sym.safetensors --data CAMPAIGN [--json PATH]

Exports the model (float32 and float64 graphs), checks both with onnxruntime against
``WrenchModel.affine_terms`` on up to 10,000 observations of the campaign's validation runs
(max |difference| absolute and relative to each output's largest magnitude), then times one
observation per call: ``model.affine_terms(o)`` (the numpy fast path, what the onboard loop
calls) against ``session.run`` (onnxruntime, one intra-op thread), median and p99 over
``--repeat`` calls after a warm-up, and batches of 1000. Without ``--model`` it trains nothing:
it uses a random Affine Sym network of the default size on synthetic observations (the timing
does not depend on the weights). Report the load average beside the figures (printed).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tusk.interop.onnx_ import (
    build_graph,
    compare,
    session,
    synthetic_observations,
    validation_observations,
)


def _random_model():
    from tusk.learning import WrenchModel, model_spec

    spec = model_spec("affine-sym")
    rng = np.random.default_rng(0)
    width, depth, n = 64, 3, spec.n_obs
    weights = {
        "hidden.0.weight": rng.normal(0, 0.3, (width, n)),
        "hidden.0.bias": rng.normal(0, 0.1, width),
        "hidden.1.weight": rng.normal(0, 0.2, (width, width)),
        "hidden.1.bias": rng.normal(0, 0.1, width),
        "head_a.weight": rng.normal(0, 0.2, (6, width)),
        "head_a.bias": rng.normal(0, 0.1, 6),
        "head_b.weight": rng.normal(0, 0.2, (24, width)),
        "head_b.bias": rng.normal(0, 0.1, 24),
    }
    norm = {
        "o_mean": np.zeros(n),
        "o_scale": np.ones(n),
        "u_scale": np.full(4, 10.0),
        "y_mean": np.zeros(6),
        "y_scale": np.ones(6),
    }
    return WrenchModel(spec, weights, norm, width=width, depth=depth, scaling="dynamic-pressure")


def _time_us(fn, repeat: int) -> dict:
    for _ in range(min(200, repeat)):
        fn()
    times = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return {
        "median_us": 1e6 * float(np.median(times)),
        "p99_us": 1e6 * float(np.percentile(times, 99)),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, help="a model file (default: random Affine Sym)")
    parser.add_argument("--data", type=Path, help="campaign whose validation runs to check on")
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=5000)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    if args.model is not None:
        from tusk.learning import load_model

        model, name = load_model(args.model), str(args.model)
    else:
        model, name = _random_model(), "random affine-sym 64x3"
    if args.data is not None:
        o, where = validation_observations(model, args.data, args.samples), str(args.data)
    else:
        o, where = synthetic_observations(model.n_obs, args.samples), "synthetic"
    result = {
        "model": name,
        "observations": where,
        "load_before": open("/proc/loadavg").read().split()[:3],
    }
    sessions = {}
    for dtype in ("float32", "float64"):
        sess = session(build_graph(model, dtype=dtype))
        sessions[dtype] = sess
        result[f"check_{dtype}"] = compare(model, sess, o)
    one = np.ascontiguousarray(o[len(o) // 2])
    one32 = one.astype(np.float32)[None]
    batch = np.ascontiguousarray(o[:1000])
    batch32 = batch.astype(np.float32)
    s32 = sessions["float32"]
    result["single_numpy"] = _time_us(lambda: model.affine_terms(one), args.repeat)
    result["single_onnx_float32"] = _time_us(lambda: s32.run(None, {"o": one32}), args.repeat)
    result["batch1000_numpy"] = _time_us(lambda: model.affine_terms(batch), 200)
    result["batch1000_onnx_float32"] = _time_us(lambda: s32.run(None, {"o": batch32}), 200)
    result["onnx_over_numpy_single"] = (
        result["single_onnx_float32"]["median_us"] / result["single_numpy"]["median_us"]
    )
    result["load_after"] = open("/proc/loadavg").read().split()[:3]
    for dtype in ("float32", "float64"):
        c = result[f"check_{dtype}"]
        print(
            f"{dtype}: {c['samples']} observations ({where}): max |dA| {c['A_max_abs']:.3g} "
            f"({c['A_max_rel']:.2g} rel), max |dB| {c['B_max_abs']:.3g} ({c['B_max_rel']:.2g} rel)"
        )
    for key in (
        "single_numpy",
        "single_onnx_float32",
        "batch1000_numpy",
        "batch1000_onnx_float32",
    ):
        r = result[key]
        print(f"{key:24s} median {r['median_us']:9.1f} us   p99 {r['p99_us']:9.1f} us")
    print(
        f"onnxruntime / numpy, one sample: {result['onnx_over_numpy_single']:.2f}x "
        f"(load {' '.join(result['load_before'])} -> {' '.join(result['load_after'])})"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()

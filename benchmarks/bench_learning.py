"""Benchmarks of tusk.learning: training time per model, and ``affine_terms`` on the numpy path.

Two ways to run:

    pytest benchmarks/bench_learning.py --benchmark-only        # pytest-benchmark tables
    python benchmarks/bench_learning.py [--campaign paper|synthetic|DIR] [--json PATH]

The campaign is the virtual tunnel's ``paper`` campaign when ``tusk.tunnel`` is there (or
``TUSK_BENCH_CAMPAIGN`` / ``--campaign`` names one), else the synthetic campaign of
``tusk.learning.synthetic``. Training runs on one torch thread with the default options
(dynamic-pressure scaling); ``affine_terms`` is timed for each model as trained and for the same
weights read as a dimensional model (scaling "none"), which shows what the scaling costs.

Batched numpy calls are BLAS matrix products: when other processes load the cores, OpenBLAS's
own threads can wait a whole scheduler slice (measured here: 8 ms instead of 0.6 ms for 1000
samples); ``OPENBLAS_NUM_THREADS=1`` avoids that. The single-sample path is unaffected.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from tusk.learning import (
    MODEL_NAMES,
    TrainConfig,
    WrenchModel,
    campaign_arrays,
    fit_arrays,
    scale_observation,
)

BATCH = 1000


def load_bench_campaign(which: str | None = None):
    """(campaign, calibration, description) for the benchmark."""
    which = which or os.environ.get("TUSK_BENCH_CAMPAIGN", "auto")
    if which not in ("auto", "paper", "synthetic"):
        from tusk.learning import default_calibration
        from tusk.runs import read_campaign

        campaign = read_campaign(which)
        return campaign, default_calibration(campaign), f"campaign folder {which}"
    if which in ("auto", "paper"):
        try:
            from tusk.tunnel import simulate_campaign
        except ImportError:
            if which == "paper":
                raise
        else:
            from tusk.learning import default_calibration

            campaign = simulate_campaign("paper", seed=0)
            return campaign, default_calibration(campaign), "virtual tunnel, paper campaign"
    from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign

    return synthetic_campaign(seed=0), LinearProbeCalibration(), "synthetic campaign"


def median_us(fn, repeats: int) -> tuple[float, float]:
    """Median and 99th percentile of one call of ``fn`` in microseconds."""
    fn()
    times = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter_ns()
        fn()
        times[i] = time.perf_counter_ns() - t
    return float(np.median(times) / 1e3), float(np.percentile(times, 99) / 1e3)


@pytest.fixture(scope="module")
def bench_data():
    campaign, calibration, what = load_bench_campaign()
    train = campaign_arrays(campaign, calibration, role="training", taps=True, purpose="bench")
    return train, what


@pytest.fixture(scope="module")
def trained(bench_data):
    train, _ = bench_data
    quick = TrainConfig(max_epochs=5)
    return {
        n: fit_arrays(train, n, config=quick, quiet=True) for n in ("affine-sym", "unstructured")
    }


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_training_time(benchmark, bench_data, name):
    train, what = bench_data
    model = benchmark.pedantic(
        fit_arrays, args=(train, name), kwargs={"quiet": True}, rounds=1, iterations=1
    )
    t = model.info["training"]
    benchmark.extra_info.update(campaign=what, epochs=t["epochs"], rows=t["rows_train"])


@pytest.mark.parametrize("name", ["affine-sym", "unstructured"])
def test_affine_terms_single(benchmark, trained, bench_data, name):
    model = trained[name]
    o = np.ascontiguousarray(bench_data[0][0].o[0])
    A, B = benchmark(model.affine_terms, o)
    assert A.shape == (6,) and B.shape == (6, 4)


@pytest.mark.parametrize("name", ["affine-sym", "unstructured"])
def test_affine_terms_batch(benchmark, trained, bench_data, name):
    model = trained[name]
    o = np.ascontiguousarray(np.concatenate([r.o for r in bench_data[0]])[:BATCH])
    A, B = benchmark(model.affine_terms, o)
    benchmark.extra_info["batch"] = len(o)
    assert B.shape == (len(o), 6, 4)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--campaign", default=None, help="paper, synthetic or a campaign folder")
    parser.add_argument("--models", nargs="*", default=list(MODEL_NAMES))
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    campaign, calibration, what = load_bench_campaign(args.campaign)
    t0 = time.perf_counter()
    train = campaign_arrays(campaign, calibration, role="training", taps=True, purpose="bench")
    obs_s = time.perf_counter() - t0
    rows = sum(len(r.o) for r in train)
    print(f"{what}: {len(train)} training runs, {rows} rows (observations in {obs_s:.1f} s)")
    result = {
        "campaign": what,
        "training_runs": len(train),
        "rows": rows,
        "training": {},
        "affine_terms": {},
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    models = {}
    for name in args.models:
        start = time.perf_counter()
        model = fit_arrays(train, name, quiet=True)
        wall = time.perf_counter() - start
        t = model.info["training"]
        models[name] = model
        result["training"][name] = {
            "wall_s": wall,
            "loop_s": t["time_s"],
            "epochs": t["epochs"],
            "rows_train": t["rows_train"],
            "stride": t["stride"],
        }
        print(
            f"train {name:18s} {wall:6.1f} s  ({t['epochs']} epochs, {t['rows_train']} rows, "
            f"stride {t['stride']})"
        )
    o_all = np.concatenate([r.o for r in train])
    timed = {}
    o_scaled = scale_observation(o_all)[0]
    for name, model in models.items():
        timed[name] = model, o_all
        if model.scaling != "none":  # the same weights and values without the scaling: its cost
            timed[f"{name} (none)"] = (
                WrenchModel(
                    model.spec,
                    model.weights,
                    model.norm,
                    width=model.width,
                    depth=model.depth,
                    u0_deg=model.u0_deg,
                    scaling="none",
                ),
                o_scaled,
            )
    for name, (model, o_in) in timed.items():
        o1 = np.ascontiguousarray(o_in[0])
        ob = np.ascontiguousarray(o_in[:BATCH])
        single = median_us(lambda m=model, x=o1: m.affine_terms(x), 20000)
        batch = median_us(lambda m=model, x=ob: m.affine_terms(x), 200)
        result["affine_terms"][name] = {
            "scaling": model.scaling,
            "single_median_us": single[0],
            "single_p99_us": single[1],
            "batch": BATCH,
            "batch_median_us": batch[0],
            "batch_us_per_sample": batch[0] / BATCH,
        }
        print(
            f"affine_terms {name:25s} single {single[0]:6.2f} us (p99 {single[1]:6.2f}); "
            f"batch of {BATCH}: {batch[0] / BATCH:6.3f} us per sample"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

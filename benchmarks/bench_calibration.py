"""Benchmarks of tusk.calibration: the onboard fast path, batch inference and fit time.

    pytest benchmarks/bench_calibration.py --benchmark-only      # pytest-benchmark tables
    python benchmarks/bench_calibration.py [--json PATH]          # medians and p99 in us

The fast paths: ``ProbeCalibrator.predict_one`` (one probe, one sample) and
``AircraftCalibration.flow_one`` (both probes, what the onboard loop calls every tick); aim:
tens of microseconds. Timings on a busy machine are noisy: compare medians, never single runs.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pytest

from tusk.calibration import AircraftCalibration, ProbeCalibrator
from tusk.calibration.sphere import sphere_pressures_pa

BATCH = 1000
AEROPROBE = Path(__file__).resolve().parents[2] / "shared" / "data" / "aeroprobe"


def sphere_points(n: int, seed: int):
    rng = np.random.default_rng(seed)
    alpha, beta = rng.uniform(-12, 12, n), rng.uniform(-12, 12, n)
    q = rng.uniform(40, 90, n)
    return sphere_pressures_pa(alpha, beta, q) + rng.normal(0, 0.05, (n, 5)), alpha, beta, q


def fitted(method: str) -> ProbeCalibrator:
    """A calibrator of the default architecture (short training: inference cost is the same)."""
    p, a, b, q = sphere_points(490, 0)
    options = {"max_steps": 5} if method == "nn" else {}
    return ProbeCalibrator(method, **options).fit(p, a, b, q, seed=0)


def pair(method: str) -> AircraftCalibration:
    pair = AircraftCalibration(method)
    pair.probes_ = [fitted(method), fitted(method)]
    pair.heldout_attitudes_deg_ = np.empty((0, 2))
    pair.n_points_ = 490
    return pair


@pytest.fixture(scope="module", params=["nn", "polynomial"])
def calibrator(request):
    return fitted(request.param)


def test_predict_one(benchmark, calibrator):
    p = sphere_points(1, 7)[0][0]
    benchmark(calibrator.predict_one, p)


def test_predict_batch(benchmark, calibrator):
    p = sphere_points(BATCH, 8)[0]
    benchmark(calibrator.predict, p)


@pytest.mark.parametrize("method", ["nn", "polynomial"])
def test_flow_one_two_probes(benchmark, method):
    cal = pair(method)
    p = np.concatenate([sphere_points(1, 9)[0][0], sphere_points(1, 10)[0][0]])
    benchmark(cal.flow_one, p, 1.2)


def test_fit_real_file(benchmark):
    if not AEROPROBE.is_dir():
        pytest.skip(f"real probe files not present at {AEROPROBE}")
    from tusk.calibration import read_pcf

    cal = read_pcf(AEROPROBE / "16328-1_M050.pcf").calibration
    benchmark.pedantic(
        lambda: ProbeCalibrator("nn").fit(
            cal.pressures_pa, cal.alpha_deg, cal.beta_deg, cal.q_pa, seed=0
        ),
        rounds=1,
        iterations=1,
    )


def median_us(fn, repeats: int) -> tuple[float, float]:
    """Median and 99th percentile of one call of ``fn`` [us]."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    t = np.array(times) * 1e6
    return float(np.median(t)), float(np.percentile(t, 99))


def measure(method: str, repeats: int) -> dict:
    """Fast-path and batch timings of one method."""
    cal, two = fitted(method), pair(method)
    p1 = sphere_points(1, 7)[0][0]
    p10 = np.concatenate([p1, sphere_points(1, 10)[0][0]])
    batch = sphere_points(BATCH, 8)[0]
    out = {}
    med, p99 = median_us(lambda: cal.predict_one(p1), repeats)
    out[f"{method}.predict_one_us"] = {"median": med, "p99": p99}
    med, p99 = median_us(lambda: two.flow_one(p10, 1.2), repeats)
    out[f"{method}.flow_one_two_probes_us"] = {"median": med, "p99": p99}
    med, p99 = median_us(lambda: cal.predict(batch), max(repeats // 20, 20))
    out[f"{method}.predict_us_per_sample_batch{BATCH}"] = {
        "median": med / BATCH,
        "p99": p99 / BATCH,
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    results = {**measure("nn", args.repeats), **measure("polynomial", args.repeats)}
    for name, r in results.items():
        print(f"{name:42s} median {r['median']:8.2f}  p99 {r['p99']:8.2f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

"""The executor: the local pool and Ray give the results of a serial run, in task order; bad
executor input ends the command with status 2 and a message that names the fix."""

from __future__ import annotations

import importlib.util
import socket
import sys

import numpy as np
import pytest

from tusk.cli import main
from tusk.errors import ConfigError, ExecutorError, MissingOptionalDependency
from tusk.executor import make_executor
from tusk.executor.local_ import LocalExecutor
from tusk.tunnel import simulate_campaign
from tusk.tunnel.campaign import _worker, paper_specs

HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAVE_RAY, reason="ray is not installed (pip install 'tusk-control[ray]')"
)


def _jobs(n: int = 3, config=None) -> list[tuple]:
    specs = [s for s in paper_specs(quick=True) if s.kind != "calibration"][:n]
    return [(s, config or {}, 7) for s in specs]


def _same_runs(a, b) -> None:
    assert [r.name for r in a] == [r.name for r in b]
    for x, y in zip(a, b, strict=True):
        assert x.columns == y.columns
        for c in x.columns:
            np.testing.assert_array_equal(x[c], y[c])


@pytest.fixture(scope="module")
def serial_runs():
    return list(LocalExecutor(1).map(_worker, _jobs()))


def test_local_pool_gives_the_serial_runs_in_task_order(serial_runs):
    with LocalExecutor(2) as pool:
        _same_runs(list(pool.map(_worker, _jobs())), serial_runs)
        done = sorted(i for i, _ in pool.as_completed(_worker, _jobs()))
    assert done == [0, 1, 2]


def test_local_pool_raises_the_task_error():
    with LocalExecutor(2) as pool, pytest.raises(ConfigError, match="bogus"):
        list(pool.map(_worker, _jobs(2, config={"bogus": {}})))


@pytest.mark.parametrize(
    ("kind", "options", "match"),
    [
        ("dask", {}, "unknown executor 'dask'"),
        ("local", {"workers": 0}, "at least 1"),
        ("local", {"address": "head:6379"}, "--executor ray only"),
    ],
)
def test_bad_executor_options(kind, options, match):
    with pytest.raises(ConfigError, match=match):
        make_executor(kind, **options)


def test_ray_missing_exits_2_naming_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails, as when not installed
    with pytest.raises(MissingOptionalDependency, match=r"tusk-control\[ray\]"):
        make_executor("ray")
    rc = main(["tunnel", "simulate", "--quick", "--out", str(tmp_path), "--executor", "ray"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--executor ray needs 'ray'" in err and "pip install 'tusk-control[ray]'" in err


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@needs_ray
@pytest.mark.parametrize(
    ("address", "match"),
    [
        (f"127.0.0.1:{_closed_port()}", "no Ray cluster answers at 127.0.0.1"),
        ("head-without-port", "is not HOST:PORT"),
    ],
)
def test_unreachable_ray_address_exits_2(tmp_path, capsys, monkeypatch, address, match):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(ExecutorError, match=match):
        make_executor("ray", address=address)
    rc = main(
        ["tunnel", "simulate", "--quick", "--out", str(tmp_path)]
        + ["--executor", "ray", "--ray-address", address]
    )
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tusk: error:") and match in err and "\n" not in err


@needs_ray
def test_ray_address_from_the_environment(monkeypatch):
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{_closed_port()}")
    with pytest.raises(ExecutorError, match="unset RAY_ADDRESS"):
        make_executor("ray")


@pytest.fixture(scope="module")
def ray_pool():
    """A local Ray of 2 CPUs for this module's tests, always shut down."""
    if not HAVE_RAY:
        pytest.skip("ray is not installed (pip install 'tusk-control[ray]')")
    import os

    saved = os.environ.pop("RAY_ADDRESS", None)
    pool = make_executor("ray", workers=2)
    yield pool
    pool.close()
    if saved is not None:
        os.environ["RAY_ADDRESS"] = saved


@pytest.mark.ray
def test_ray_gives_the_serial_runs_in_task_order(ray_pool, serial_runs):
    assert ray_pool.describe() == {"executor": "ray", "workers": 2, "address": "local"}
    _same_runs(list(ray_pool.map(_worker, _jobs())), serial_runs)


@pytest.mark.ray
def test_ray_raises_the_task_error_as_itself(ray_pool):
    with pytest.raises(ConfigError, match="bogus"):
        list(ray_pool.map(_worker, _jobs(1, config={"bogus": {}})))


@pytest.mark.ray
def test_ray_campaign_equals_the_local_one(ray_pool):
    on_ray = simulate_campaign("paper", quick=True, quiet=True, seed=3, executor=ray_pool)
    local = simulate_campaign("paper", quick=True, quiet=True, seed=3, workers=1)
    _same_runs(on_ray.runs, local.runs)

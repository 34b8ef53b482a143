"""Unwrapping the device's 32-bit microsecond clock, and offset/drift from round trips."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.io.host.timesync import WRAP, ClockSync, Unwrapper


def test_unwrap_across_several_wraps_and_out_of_order_samples():
    true = np.arange(0, 3 * WRAP, 7_000_003, dtype=np.int64) + (WRAP - 5_000_000)
    u = Unwrapper()
    got = [u.unwrap(int(t % WRAP)) for t in true]
    assert np.array_equal(np.array(got) - got[0], true - true[0])
    # a sample slightly older than the newest (a sync reply between two frames) unwraps back
    newest = int(true[-1])
    assert u.unwrap((newest - 1000) % WRAP) - got[0] == newest - 1000 - true[0]
    assert u.unwrap((newest + 10) % WRAP) - got[0] == newest + 10 - true[0]


def test_unwrap_reset_starts_over():
    u = Unwrapper()
    u.unwrap(WRAP - 1)
    assert u.unwrap(5) == WRAP + 5
    u.reset()
    assert u.unwrap(5) == 5


def _round_trips(offset_us, drift, n, *, seed, t_start_us=1e9, period_us=250_000):
    """Synthetic exchanges: device = host + offset + drift (host - t_start); random delays
    with a common floor, slower on the way back half of the time."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        t1 = t_start_us + i * period_us + rng.uniform(0, 1000)
        up = 40 + rng.exponential(30)
        down = 40 + rng.exponential(30) + (rng.uniform(0, 2000) if rng.random() < 0.5 else 0)
        dev = lambda h: h + offset_us + drift * (h - t_start_us)  # noqa: E731
        t2 = dev(t1 + up)
        t3 = t2 + 20
        t4 = t1 + up + 20 / (1 + drift) + down
        yield t1, t2, t3, t4


def test_clock_sync_recovers_offset_and_drift():
    sync = ClockSync()
    offset, drift = -1.2345e9, 40e-6  # a crystal 40 ppm fast
    for t in _round_trips(offset, drift, 64, seed=1):
        sync.add(*t)
    host = 1e9 + 63 * 250_000
    device = host + offset + drift * (host - 1e9)
    assert sync.synced and sync.n_samples == 64
    assert sync.drift_ppm == pytest.approx(40, abs=2)
    # NTP-style offsets are exact up to the path asymmetry of the quick samples (tens of us)
    assert abs(sync.device_to_host_us(device) - host) < 50
    assert abs(sync.host_to_device_us(host) - device) < 50
    assert sync.min_delay_us >= 80


def test_clock_sync_before_round_trips_uses_one_way_bound():
    sync = ClockSync()
    sync.observe_one_way(5_000, 1_000_300)  # 300 us latency
    sync.observe_one_way(7_500, 1_002_600)  # 100 us latency: the better bound
    assert not sync.synced
    assert sync.device_to_host_us(10_000) == pytest.approx(1_005_100)
    sync.add(1_010_000, 15_050, 15_060, 1_010_110)  # symmetric 50 us each way
    assert sync.synced
    assert sync.device_to_host_us(15_050) == pytest.approx(1_010_050)

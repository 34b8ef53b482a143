"""Time sync with the device clock: unwrap its 32-bit microsecond counter, and estimate its
offset and drift against the host clock from four-timestamp round trips.

The Teensy's ``micros()`` wraps every 2^32 us = 71.6 min (docs/references.md "Serial link"), so
every device timestamp goes through :class:`Unwrapper` first. A round trip gives, NTP style,

.. math:: \\theta = \\frac{(t_2 - t_1) + (t_3 - t_4)}{2}, \\qquad
          \\delta = (t_4 - t_1) - (t_3 - t_2)

(device minus host offset, and the round-trip delay spent on the wire); the offset is exact when
the two directions take equally long and off by at most delta / 2 otherwise. :class:`ClockSync`
keeps a window of samples, fits offset = a + b (t_host - t_ref) on the quicker half of them (the
slow ones carry queueing delay) and maps device times to host times with it; b is the drift.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

WRAP = 2**32


class Unwrapper:
    """Turn a wrapping u32 counter into a monotonic integer.

    Steps are taken modulo 2^32 as signed values, so samples that arrive slightly out of order
    (a time-sync reply between two sensor frames) unwrap correctly; only forward steps move the
    reference. Needs at least one sample per half wrap (35.8 min at 1 MHz).
    """

    def __init__(self) -> None:
        self._raw: int | None = None
        self._value = 0

    def reset(self) -> None:
        """Forget the history (the device rebooted)."""
        self._raw = None

    def unwrap(self, raw: int) -> int:
        if self._raw is None:
            self._raw, self._value = raw, raw
            return raw
        step = (raw - self._raw) % WRAP
        if step >= WRAP // 2:
            step -= WRAP
        value = self._value + step
        if step > 0:
            self._raw, self._value = raw, value
        return value


@dataclass(frozen=True)
class SyncSample:
    """One round trip, all in [us]: host time of the reply, offset (device - host), delay."""

    host_us: float
    offset_us: float
    delay_us: float


class ClockSync:
    """Offset and drift of the (unwrapped) device clock against the host clock.

    Parameters
    ----------
    window : round trips kept for the fit.

    Until the first round trip, :meth:`observe_one_way` (device sample time vs host receive time)
    gives a rough offset, biased by the one-way latency.
    """

    def __init__(self, *, window: int = 64) -> None:
        self._samples: deque[SyncSample] = deque(maxlen=window)
        self._one_way: float | None = None
        self.offset_us = 0.0  # device - host at host time ref_us
        self.drift = 0.0  # d(offset)/d(host time), dimensionless
        self.ref_us = 0.0

    def reset(self) -> None:
        self._samples.clear()
        self._one_way = None
        self.offset_us, self.drift, self.ref_us = 0.0, 0.0, 0.0

    @property
    def synced(self) -> bool:
        """At least one round trip has been measured."""
        return bool(self._samples)

    @property
    def n_samples(self) -> int:
        return len(self._samples)

    @property
    def drift_ppm(self) -> float:
        return 1e6 * self.drift

    @property
    def min_delay_us(self) -> float:
        return min((s.delay_us for s in self._samples), default=float("nan"))

    def observe_one_way(self, device_us: float, host_rx_us: float) -> None:
        """A device timestamp and the host time it arrived (used only before a round trip)."""
        offset = device_us - host_rx_us  # latency makes this too small; keep the largest
        if self._one_way is None or offset > self._one_way:
            self._one_way = offset
        if not self._samples:
            self.offset_us, self.drift, self.ref_us = self._one_way, 0.0, host_rx_us

    def add(
        self, t1_host_us: float, t2_dev_us: float, t3_dev_us: float, t4_host_us: float
    ) -> SyncSample:
        """Add one round trip (device times unwrapped) and refit; return the sample."""
        sample = SyncSample(
            host_us=0.5 * (t1_host_us + t4_host_us),
            offset_us=0.5 * ((t2_dev_us - t1_host_us) + (t3_dev_us - t4_host_us)),
            delay_us=(t4_host_us - t1_host_us) - (t3_dev_us - t2_dev_us),
        )
        self._samples.append(sample)
        self._fit()
        return sample

    def _fit(self) -> None:
        samples = list(self._samples)
        delays = np.array([s.delay_us for s in samples])
        keep = [s for s, d in zip(samples, delays, strict=True) if d <= np.median(delays)]
        host = np.array([s.host_us for s in keep])
        offset = np.array([s.offset_us for s in keep])
        self.ref_us = float(host[-1])
        span = host.max() - host.min() if len(keep) > 1 else 0.0
        if len(keep) >= 4 and span > 0:
            drift, at_ref = np.polyfit(host - self.ref_us, offset, 1)
            self.drift, self.offset_us = float(drift), float(at_ref)
        else:
            self.drift, self.offset_us = 0.0, float(np.mean(offset))

    def device_to_host_us(self, device_us: float) -> float:
        """Host time at which the device clock read ``device_us`` (unwrapped)."""
        # device = host + offset + drift (host - ref)  =>  solve for host
        return (device_us - self.offset_us + self.drift * self.ref_us) / (1.0 + self.drift)

    def host_to_device_us(self, host_us: float) -> float:
        return host_us + self.offset_us + self.drift * (host_us - self.ref_us)

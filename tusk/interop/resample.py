"""Channels sampled at their own rates onto one clock.

A log holds channels at different rates (a balance at 1 kHz, probes at 400 Hz, servo commands at
50 Hz, air data at 10 Hz); a run has one clock. The clock covers only the channels' overlap
(from the latest first sample to the earliest last one), so no value is extrapolated; it is
either uniform (``rate_hz``) or the sample times of one channel (``clock``). Each channel is then
read at the clock's times by one of:

- ``linear``: linear interpolation between the two neighbouring samples (smooth signals:
  pressures, loads, rates);
- ``nearest``: the nearest sample in time;
- ``zoh``: zero-order hold, the latest sample at or before the time (commands, which hold until
  the next one; states that switch).

Every channel's original rate (the median of its sample spacing), its largest gap and where, and
the method used are reported, so a sparse or stalled channel is seen, not smoothed over.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SourceError

METHODS = ("linear", "nearest", "zoh")
TIME_TOLERANCE_S = 1e-9  # bag times are integer nanoseconds; closer than this is the same time


@dataclass(frozen=True)
class Series:
    """One channel's samples: times [s] on the source's clock and values."""

    t_s: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class ChannelReport:
    """What one channel held before resampling (times [s] on the source's clock)."""

    name: str
    source: str
    samples: int
    rate_hz: float
    start_s: float
    end_s: float
    largest_gap_s: float  # between the samples the run's clock reads
    gap_at_s: float  # where that gap starts
    method: str

    def as_dict(self) -> dict:
        return asdict(self)


def clean(t_s: np.ndarray, values: np.ndarray) -> Series:
    """Drop non-finite samples and sort by time (a stable sort keeps the order of equal times)."""
    t_s, values = np.asarray(t_s, dtype=float), np.asarray(values, dtype=float)
    keep = np.isfinite(t_s) & np.isfinite(values)
    t_s, values = t_s[keep], values[keep]
    order = np.argsort(t_s, kind="stable")
    return Series(t_s[order], values[order])


def report(
    name: str, source: str, series: Series, method: str, *, span: tuple[float, float]
) -> ChannelReport:
    """The channel's samples, rate (median spacing) and span, and its largest gap between the
    samples that the clock's ``span`` [s] reads (a gap outside the run does not matter)."""
    t = series.t_s
    dt = np.diff(t)
    pos = dt[dt > 0]
    rate = 1.0 / float(np.median(pos)) if len(pos) else float("nan")
    i = max(int(np.searchsorted(t, span[0], side="right")) - 1, 0)
    j = min(int(np.searchsorted(t, span[1], side="left")) + 1, len(t))
    inside = np.diff(t[i:j])
    k = int(np.argmax(inside)) if len(inside) else 0
    gap, at = (float(inside[k]), float(t[i + k])) if len(inside) else (0.0, float(t[i]))
    return ChannelReport(name, source, len(t), rate, float(t[0]), float(t[-1]), gap, at, method)


def overlap(path: Path | None, series: dict[str, Series], sources: dict[str, str]):
    """(start, end) [s] of the span every channel covers; :class:`SourceError` if none."""
    empty = [n for n, s in series.items() if len(s.t_s) == 0]
    if empty:
        raise SourceError(
            path,
            "no finite samples",
            where=f"{sources[empty[0]]} (for '{empty[0]}')",
            fix="check the field holds numbers, or remove the column from the map",
        )
    late = max(series, key=lambda n: series[n].t_s[0])
    early = min(series, key=lambda n: series[n].t_s[-1])
    start, end = series[late].t_s[0], series[early].t_s[-1]
    if not start < end:
        raise SourceError(
            path,
            f"no overlap between channels: '{early}' ({sources[early]}) ends at {end:.6g} s, "
            f"before '{late}' ({sources[late]}) starts at {start:.6g} s",
            fix="import the two from logs of the same time span, or drop one from the map",
        )
    return float(start), float(end)


def uniform_clock(start_s: float, end_s: float, rate_hz: float) -> np.ndarray:
    """Times start, start + 1/rate, ... up to end [s]."""
    n = int(np.floor((end_s - start_s) * rate_hz + 1e-9)) + 1
    return start_s + np.arange(n) / rate_hz


def sample(series: Series, t_s: np.ndarray, method: str) -> np.ndarray:
    """``series`` read at times ``t_s`` (inside its span) by ``method``."""
    t, v = series.t_s, series.values
    if method == "linear":
        return np.interp(t_s, t, v)
    if method == "zoh":  # a sample within 1 ns of the time counts as at it (float rounding)
        i = np.searchsorted(t, t_s + TIME_TOLERANCE_S, side="right") - 1
        return v[np.clip(i, 0, len(t) - 1)]
    if method == "nearest":
        i = np.clip(np.searchsorted(t, t_s), 1, max(len(t) - 1, 1))
        if len(t) == 1:
            return np.full(len(t_s), v[0])
        left_closer = (t_s - t[i - 1]) <= (t[i] - t_s)
        return v[np.where(left_closer, i - 1, i)]
    raise ConfigError("method", f"unknown resampling method {method!r}; use one of {METHODS}")

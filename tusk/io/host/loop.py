"""The onboard loop core: one command per sensor frame, every tick logged as a run.

Each tick: the newest sensor frame from the :class:`~tusk.io.host.link.Link` -> ``compute(frame) ->
(u_cmd_deg (4,), extras)`` -> a command frame back -> one log row. The loop is clocked by the
device: it sleeps in ``select`` until a frame arrives and never busy-waits. ``compute`` is where
the pipeline goes (calibration -> observation -> model -> Allocator.step, see docs/onboard.md);
``extras`` are extra log columns (floats, the same keys every tick, names with unit suffixes).

The log is written with :class:`tusk.runs.RunWriter`, flushed about every 0.1 s, so a crash or
an unplug loses at most that and what was written always reads back with
:func:`tusk.runs.read_run`. Ctrl-C or SIGTERM ends the run cleanly at the end of the tick it
arrives in (a second one interrupts at once): the device is disarmed, the log flushed, and the
sidecar gets the loop statistics and events. A log write error (disk full) does not stop the
loop: it is one ``log_error`` event, logging stops, the rows not written are counted
(``log_rows_dropped``) and the file ends at its last complete row (docs/onboard.md).

A ``compute`` object may offer ``drain_events() -> list[(kind, detail)]``; the loop logs those
events with its own (the onboard pipeline reports non-finite model outputs this way).
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ...errors import DimensionError, LinkTimeout, LogWriteError, RunFormatError
from ...runs import APPLIED, CONTROLS, PROBE_PORTS, TAPS, RunWriter, sidecar_path, write_json
from .. import protocol as P
from .link import Link

log = logging.getLogger("tusk.io.host.loop")

Compute = Callable[[P.Sensor], "tuple[np.ndarray, Mapping[str, float]]"]
_LINK_COUNTERS = (
    "skipped",
    "lost",
    "stale",
    "late",
    "resyncs",
    "corrupted",
    "reconnects",
    "disconnects",
    "tx_dropped",
    "device_errors",
)

# The device's state as the log records it per frame (flags and sequence numbers, not signals).
DEVICE_STATE_COLUMNS = ("status", "armed", "failsafe", "last_cmd_seq", "cmd_seq", "cmd_flags")
# Running counts of the link's and the device's losses (events, not signals).
LINK_COUNT_COLUMNS = (
    "missed",
    "skipped",
    "lost",
    "corrupted",
    "reconnects",
    "dev_tx_dropped",
    "dev_rx_bad",
    "dev_cmd_rejected",
)
# Log layout before the extras. Times in [s] on the host clock since the loop started.
BASE_COLUMNS = (
    "t_s",
    "seq",
    "sample_t_s",
    "device_t_s",
    *PROBE_PORTS,
    *TAPS,
    *CONTROLS,
    *APPLIED,
    *DEVICE_STATE_COLUMNS,
    "compute_s",
    "latency_s",
    "age_s",
    "send_t_s",
    *LINK_COUNT_COLUMNS,
    "clock_offset_s",
)


def set_realtime(priority: int = 50) -> bool:
    """Ask for SCHED_FIFO at ``priority`` (docs/references.md "Serial link": p99 jitter about
    0.25 ms instead of 2 ms at 400 Hz). Returns False where not permitted; the loop then runs
    at normal priority. Safe only because the loop blocks in select and never spins."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError):
        return False
    return True


def _percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    arr = 1e3 * np.asarray(values)
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


@dataclass
class LoopStats:
    """What a run of the loop achieved (times in [ms] unless the name says otherwise)."""

    ticks: int = 0
    duration_s: float = 0.0
    rate_hz: float = 0.0
    target_rate_hz: float = 0.0
    device_rate_hz: float = 0.0  # frames the device produced per second of its own clock
    compute_ms: dict = field(default_factory=dict)
    latency_ms: dict = field(default_factory=dict)
    age_ms: dict = field(default_factory=dict)
    missed_deadlines: int = 0
    skipped_frames: int = 0
    lost_frames: int = 0
    stale_frames: int = 0
    late_frames: int = 0
    resyncs: int = 0
    corrupted_frames: int = 0
    missed_fraction: float = 0.0
    timeouts: int = 0
    reconnects: int = 0
    disconnects: int = 0
    failsafes: int = 0
    tx_dropped: int = 0
    device_errors: int = 0
    log_rows_dropped: int = 0
    events: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)

    def meets_aims(self, target_hz: float) -> bool:
        """The onboard aims: the rate within 1 % of ``target_hz``, compute p99 under 2 ms,
        under 0.1 % of the frames missed (the benchmarks' verdict)."""
        return bool(
            abs(self.rate_hz - target_hz) <= 0.01 * target_hz
            and self.compute_ms.get("p99", math.inf) < 2.0
            and self.missed_fraction < 1e-3
        )

    def summary(self) -> str:
        """A few human lines."""
        c, lat = self.compute_ms, self.latency_ms
        return (
            f"{self.ticks} ticks in {self.duration_s:.2f} s: {self.rate_hz:.1f} Hz "
            f"(target {self.target_rate_hz:.0f}, device sent {self.device_rate_hz:.1f})\n"
            f"compute p50 {c.get('p50', 0):.3f} ms, p99 {c.get('p99', 0):.3f} ms, "
            f"max {c.get('max', 0):.3f} ms; frame-to-command p99 {lat.get('p99', 0):.3f} ms\n"
            f"missed deadlines {self.missed_deadlines}, skipped {self.skipped_frames}, "
            f"lost {self.lost_frames}, corrupted {self.corrupted_frames} "
            f"({100 * self.missed_fraction:.3f} % missed)\n"
            f"reconnects {self.reconnects}, failsafes {self.failsafes}, timeouts {self.timeouts}"
        )


class OnboardLoop:
    """Sensor frame in, command out, one log row, for as long as it runs.

    Parameters
    ----------
    link : an open :class:`~tusk.io.host.link.Link`.
    compute : ``compute(frame) -> (u_cmd_deg, extras)``; ``u_cmd_deg`` has shape (4,)
        (la, ra, el, ru in [deg]), ``extras`` maps log column names to floats.
    rate_hz : the device's sensor rate in [Hz] (from its HELLO when None).
    log_path : run file to write (CSV + sidecar), or None for no log.
    meta : sidecar metadata (set ``role: tracking`` when ``extras`` carry the target wrench).
    arm : arm the device at the start (a command with the ARM flag until it reports live).
    rearm : after a failsafe (watchdog, device reboot) arm again automatically; by default the
        loop keeps sending commands but leaves the device at trim, and logs the event.
    deadline_s : a tick whose command leaves later than this after its frame arrived counts as
        a missed deadline; default one period.
    stall_s : a gap between frames longer than this is logged as a stall; default 5 periods.
    frame_timeout_s : how long one wait for a frame may take before it counts as a timeout.
    realtime : try SCHED_FIFO (see :func:`set_realtime`).

    Raises
    ------
    DimensionError
        From a tick whose ``compute`` returns a command of the wrong shape or non-finite
        values; the run stops and the device is disarmed.
    """

    def __init__(
        self,
        link: Link,
        compute: Compute,
        *,
        rate_hz: float | None = None,
        log_path: str | Path | None = None,
        meta: dict | None = None,
        arm: bool = True,
        rearm: bool = False,
        deadline_s: float | None = None,
        stall_s: float | None = None,
        frame_timeout_s: float = 0.1,
        realtime: bool = False,
    ) -> None:
        self.link = link
        self.compute = compute
        if rate_hz is None:
            period_us = link.device.sensor_period_us if link.device else 2500
            rate_hz = 1e6 / period_us
        self.rate_hz = float(rate_hz)
        self.deadline_s = deadline_s if deadline_s is not None else 1.0 / self.rate_hz
        self.stall_s = stall_s if stall_s is not None else 5.0 / self.rate_hz
        self.frame_timeout_s = frame_timeout_s
        self.log_path = None if log_path is None else Path(log_path)
        self.meta = {
            "sample_rate_hz": self.rate_hz,
            "description": "tusk onboard loop log",
            **(meta or {}),
        }
        self.realtime = set_realtime() if realtime else False
        self._want_arm = arm
        self._rearm = rearm
        self._was_live = False
        self._writer: RunWriter | None = None
        self._extra_keys: list[str] | None = None
        self._seq = 0
        self._start_us = self.link.now_us()
        self._last_t_s = -math.inf
        self._last_rx_us: int | None = None
        # the link's counters when the loop starts: the loop reports what happened while it ran
        ls = link.stats
        self._base = {k: getattr(ls, k) for k in _LINK_COUNTERS}
        self._prev_counts = (ls.skipped, ls.lost, ls.corrupted)
        self._compute_s: list[float] = []
        self._latency_s: list[float] = []
        self._age_s: list[float] = []
        self.stats = LoopStats(target_rate_hz=self.rate_hz)
        self._first_rx_us: int | None = None
        self._last_send_us: int | None = None
        self._closed = False
        self._last_frame_seq = 0
        self._prev_device = None  # (link generation, device time [us]) of the previous tick
        self._device_frames = 0
        self._device_span_us = 0
        self._stop_requested = False

    # events -----------------------------------------------------------------------------------
    def _event(self, kind: str, detail: str, at_us: int | None = None) -> None:
        t_s = ((at_us if at_us is not None else self.link.now_us()) - self._start_us) * 1e-6
        self.stats.events.append({"t_s": round(t_s, 6), "kind": kind, "detail": detail})
        level = logging.INFO if kind in ("connect", "device_hello", "arm") else logging.WARNING
        log.log(level, "%s at %.3f s: %s", kind, t_s, detail)

    def _collect_link_events(self) -> None:
        for ev in self.link.drain_events():
            self._event(ev.kind, ev.detail, ev.host_us)
        drain = getattr(self.compute, "drain_events", None)
        if drain is not None:
            for kind, detail in drain():
                self._event(kind, detail)

    # one tick ---------------------------------------------------------------------------------
    def _arm_flags(self, frame: P.Sensor) -> int:
        if frame.live:
            if not self._was_live:
                self._event("arm", f"device live at seq {frame.seq}")
            self._was_live = True
            return 0
        if self._was_live:
            self._was_live = False
            self.stats.failsafes += 1
            why = "watchdog" if frame.status & P.Status.WATCHDOG else "device not live"
            self._event(
                "failsafe",
                f"{why} at seq {frame.seq} (status {frame.status:#06x}); "
                + ("re-arming" if self._rearm else "servos stay at trim, not re-arming"),
            )
            if not self._rearm:
                self._want_arm = False
        return int(P.CommandFlag.ARM) if self._want_arm else 0

    def _check_command(self, u) -> tuple[float, ...]:
        u = np.asarray(u, dtype=float)
        if u.shape != (P.N_SERVO,):
            raise DimensionError(
                f"compute returned a command of shape {u.shape}; it must be (4,) "
                "deflections la, ra, el, ru in deg"
            )
        if not np.isfinite(u).all():
            raise DimensionError(f"compute returned a non-finite command {u.tolist()}")
        return tuple(u.tolist())

    def _check_extras(self, extras: Mapping[str, float]) -> list[float]:
        if self._extra_keys is None:
            self._extra_keys = list(extras)
        elif list(extras) != self._extra_keys:
            raise RunFormatError(
                self.log_path,
                f"compute returned extras {list(extras)}, the first tick had {self._extra_keys}",
                fix="return the same keys, in the same order, every tick",
            )
        values = [float(v) for v in extras.values()]
        if not all(math.isfinite(v) for v in values):
            raise DimensionError(f"compute returned non-finite extras {dict(extras)}")
        return values

    def step(self) -> bool:
        """Run one tick; False when no frame came within ``frame_timeout_s``."""
        link = self.link
        try:
            frame = link.read_sensor(self.frame_timeout_s)
        except LinkTimeout as exc:
            self.stats.timeouts += 1
            self._collect_link_events()
            if self.stats.timeouts == 1 or self.stats.timeouts % 10 == 0:
                self._event("timeout", str(exc))
            return False
        rx_us = link.rx_us
        self._collect_link_events()
        device_us = link.device_time_us(frame)

        t0 = time.perf_counter()
        u, extras = self.compute(frame)
        compute_s = time.perf_counter() - t0
        u = self._check_command(u)
        extra_values = self._check_extras(extras)

        flags = self._arm_flags(frame)
        self._seq = self._seq % (2**32 - 1) + 1  # 1 .. 2^32 - 1; 0 means "none" on the wire
        link.send(P.Command(self._seq, u, flags, frame.seq))
        self._last_frame_seq = frame.seq
        send_us = self.link.now_us()
        self._record(frame, rx_us, device_us, send_us, compute_s, u, flags, extra_values)
        return True

    def _record(
        self,
        frame: P.Sensor,
        rx_us: int,
        device_us: int,
        send_us: int,
        compute_s: float,
        u: tuple[float, ...],
        flags: int,
        extra_values: list[float],
    ) -> None:
        s, ls = self.stats, self.link.stats
        counts = (ls.skipped, ls.lost, ls.corrupted)
        skipped, lost, corrupted = (a - b for a, b in zip(counts, self._prev_counts, strict=True))
        self._prev_counts = counts
        latency_s = (send_us - rx_us) * 1e-6
        sample_us = self.link.clock.device_to_host_us(device_us)
        age_s = (send_us - sample_us) * 1e-6
        missed = latency_s > self.deadline_s
        if self._last_rx_us is not None and (rx_us - self._last_rx_us) * 1e-6 > self.stall_s:
            self._event(
                "stall",
                f"{(rx_us - self._last_rx_us) * 1e-3:.1f} ms without a frame; "
                f"resumed at the newest frame, seq {frame.seq}, skipping "
                f"{skipped}",
                rx_us,
            )
        self._last_rx_us = rx_us
        self._first_rx_us = self._first_rx_us if self._first_rx_us is not None else rx_us
        if self._prev_device is not None and self._prev_device[0] == self.link.generation:
            self._device_frames += 1 + skipped + lost
            self._device_span_us += device_us - self._prev_device[1]
        self._prev_device = (self.link.generation, device_us)
        s.ticks += 1
        s.missed_deadlines += int(missed)
        self._compute_s.append(compute_s)
        self._latency_s.append(latency_s)
        self._age_s.append(age_s)
        if self.log_path is None:
            return
        t_s = max((rx_us - self._start_us) * 1e-6, self._last_t_s + 1e-6)
        self._last_t_s = t_s
        row = [
            t_s,
            frame.seq,
            (sample_us - self._start_us) * 1e-6,
            device_us * 1e-6,
            *frame.probe_pa,
            *frame.tap_pa,
            *u,
            *frame.servo_deg,
            frame.status,
            int(frame.armed),
            int(frame.failsafe),
            frame.last_cmd_seq,
            self._seq,
            flags,
            compute_s,
            latency_s,
            age_s,
            (send_us - self._start_us) * 1e-6,
            int(missed),
            skipped,
            lost,
            corrupted,
            self.link.stats.reconnects,
            frame.tx_dropped,
            frame.rx_bad,
            frame.cmd_rejected,
            self.link.clock.offset_us * 1e-6,
            *extra_values,
        ]
        try:
            if self._writer is None:
                self._writer = RunWriter(
                    self.log_path,
                    [*BASE_COLUMNS, *self._extra_keys],
                    self.meta,
                    flush_rows=max(1, round(0.1 * self.rate_hz)),
                )
            self._writer.append(row)
        except LogWriteError as exc:
            self._log_failed(exc)

    def _log_failed(self, exc: LogWriteError) -> None:
        """The log's one write error: say it once, keep flying, stop logging."""
        self._event("log_error", f"{exc}; the loop keeps flying without a log")
        if self._writer is None:  # it could not even be opened
            self.log_path = None

    # the run ----------------------------------------------------------------------------------
    def run(
        self,
        *,
        duration_s: float | None = None,
        max_ticks: int | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> LoopStats:
        """Tick until ``duration_s``, ``max_ticks``, ``should_stop()`` or Ctrl-C; then
        :meth:`close` and return the statistics. Exceptions other than KeyboardInterrupt
        propagate after the device was disarmed and the log closed."""
        end_us = None if duration_s is None else self.link.now_us() + int(duration_s * 1e6)
        restore = self._defer_signals()
        try:
            while (end_us is None or self.link.now_us() < end_us) and (
                max_ticks is None or self.stats.ticks < max_ticks
            ):
                if should_stop is not None and should_stop():
                    break
                if self._stop_requested:
                    self._event("stop", "interrupted (Ctrl-C or SIGTERM)")
                    break
                self.step()
        except KeyboardInterrupt:
            self._event("stop", "interrupted twice: stopped at once")
        finally:
            try:
                self.close()
            finally:
                restore()
        return self.stats

    def _defer_signals(self) -> Callable[[], None]:
        """Make the first SIGINT or SIGTERM a stop request seen between ticks (so no write of
        the log is cut short); a second one raises KeyboardInterrupt. Returns the undo."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def request_stop(signum, frame):
            if self._stop_requested:
                raise KeyboardInterrupt
            self._stop_requested = True

        previous = {
            sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)
        }

        def restore() -> None:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

        return restore

    def close(self) -> LoopStats:
        """Disarm the device, finish the statistics, flush and close the log (idempotent)."""
        if self._closed:
            return self.stats
        self._closed = True
        self._seq = self._seq % (2**32 - 1) + 1
        self.link.send(
            P.Command(
                self._seq, (0.0,) * P.N_SERVO, int(P.CommandFlag.DISARM), self._last_frame_seq
            )
        )
        self._collect_link_events()
        self._finish_stats()
        if self._writer is not None:
            try:
                self._writer.close()
            except LogWriteError as exc:
                self._log_failed(exc)
            self.stats.log_rows_dropped = self._writer.rows_dropped
            try:
                write_json(
                    sidecar_path(self.log_path), {**self.meta, "loop_stats": self.stats.as_dict()}
                )
            except OSError as exc:
                log.warning("cannot write the loop statistics to the sidecar: %s", exc)
        return self.stats

    def _finish_stats(self) -> None:
        s, ls = self.stats, self.link.stats
        if self._first_rx_us is not None and self._last_rx_us is not None and s.ticks > 1:
            s.duration_s = (self._last_rx_us - self._first_rx_us) * 1e-6
            s.rate_hz = (s.ticks - 1) / s.duration_s if s.duration_s > 0 else 0.0
        if self._device_span_us > 0:
            s.device_rate_hz = self._device_frames / (self._device_span_us * 1e-6)
        s.compute_ms = _percentiles_ms(self._compute_s)
        s.latency_ms = _percentiles_ms(self._latency_s)
        s.age_ms = _percentiles_ms(self._age_s)
        n = {k: getattr(ls, k) - self._base[k] for k in _LINK_COUNTERS}
        s.skipped_frames, s.lost_frames = n["skipped"], n["lost"]
        s.stale_frames, s.corrupted_frames = n["stale"], n["corrupted"]
        s.late_frames, s.resyncs = n["late"], n["resyncs"]
        s.reconnects, s.disconnects = n["reconnects"], n["disconnects"]
        s.tx_dropped, s.device_errors = n["tx_dropped"], n["device_errors"]
        expected = s.ticks + s.skipped_frames + s.lost_frames
        missed = s.missed_deadlines + s.skipped_frames + s.lost_frames
        s.missed_fraction = missed / expected if expected else 0.0

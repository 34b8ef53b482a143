"""A device that speaks tusk's protocol as the Teensy does, for running without hardware.

:class:`DeviceEmulator` puts :class:`~tusk.io.device.core.DeviceCore` (the firmware's device
logic in Python) behind a pseudo-terminal at a fixed sensor rate, with a pluggable *plant* that
produces the sensor values:

    class Plant(Protocol):
        def step(self, u_cmd_deg: np.ndarray) -> dict[str, float]: ...

``step`` is called once per sensor period with the command the servos are told (trim in
failsafe) and returns run-format columns: at least ``probe0_p1_pa .. probe1_p5_pa`` and
``ps0_pa .. ps6_pa``; ``applied_la_deg .. applied_ru_deg`` when it models the servos (else the
command is reported as applied); anything else (balance, rig state) only goes to the
emulator's own log. A plant with a ``bind(emulator)`` method gets the emulator once, so it can
read the device state (``emulator.core.safety.status``) when it steps.
:class:`StandInPlant` is a simple one for tests and benchmarks; the virtual tunnel plugs in
through :class:`tusk.io.device.tunnel_plant.TunnelPlant`.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ...errors import ConfigError, LogWriteError, TuskWarning
from ...runs import APPLIED, PROBE_PORTS, TAPS, RunWriter
from .. import protocol as P
from .core import DeviceCore, Sample
from .safety import SafetyConfig

COMMANDED = ("u_la_deg", "u_ra_deg", "u_el_deg", "u_ru_deg")


class Plant(Protocol):
    def step(self, u_cmd_deg: np.ndarray) -> dict[str, float]: ...


class PlantPort:
    """Adapts a plant to :class:`DeviceCore`'s ``sample`` and keeps its last row."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.row: dict[str, float] = {}
        self.command_deg = np.zeros(P.N_SERVO)

    def __call__(self, output_deg: np.ndarray) -> Sample:
        self.command_deg = np.asarray(output_deg, dtype=float)
        row = self.plant.step(self.command_deg.copy())
        missing = [c for c in (*PROBE_PORTS, *TAPS) if c not in row]
        if missing:
            raise ConfigError(
                "plant.step",
                f"returned no {', '.join(missing[:4])} ({len(missing)} sensor columns missing)",
            )
        self.row = row
        applied = tuple(row[c] for c in APPLIED) if APPLIED[0] in row else tuple(self.command_deg)
        pressures = [row[c] for c in (*PROBE_PORTS, *TAPS)]
        fault = not all(math.isfinite(v) for v in pressures)
        return Sample(tuple(pressures[:10]), tuple(pressures[10:]), applied, fault)


class StandInPlant:
    """A simple plant for tests and benchmarks (not a tunnel model).

    Servos: first-order lag with time constant ``servo_tau_s`` (docs/references.md "Servos":
    the UMN model's 30 ms). Pressures relative to static in [Pa]: the probe centre ports read the
    dynamic pressure q = rho V^2 / 2 (ISA sea-level density), the outer ports fixed fractions of
    it; the taps a fixed suction pattern plus a term linear in the right flaperon (the taps sit
    on the right wing); plus Gaussian noise of ``noise_pa``.
    """

    def __init__(
        self,
        *,
        sample_rate_hz: float = 400.0,
        speed_mps: float = 10.0,
        servo_tau_s: float = 0.03,
        noise_pa: float = 0.5,
        seed: int = 0,
    ) -> None:
        from ...atmosphere import SEA_LEVEL_DENSITY_KGM3

        self.q_pa = 0.5 * SEA_LEVEL_DENSITY_KGM3 * speed_mps**2
        tau_samples = sample_rate_hz * servo_tau_s
        self._alpha = 1.0 - math.exp(-1.0 / tau_samples) if tau_samples > 0 else 1.0
        self._noise = noise_pa
        self._rng = np.random.default_rng(seed)
        self.applied_deg = np.zeros(P.N_SERVO)
        self._probe_cp = np.array([1.0, -0.2, -0.3, -0.25, -0.25] * 2)
        self._tap_cp = np.array([-1.2, -0.8, -0.3, 0.4, -1.0, -0.7, 0.3])
        self._tap_per_deg = np.array([-0.02, -0.03, -0.05, 0.02, -0.01, -0.01, 0.01])

    def step(self, u_cmd_deg: np.ndarray) -> dict[str, float]:
        self.applied_deg += self._alpha * (np.asarray(u_cmd_deg) - self.applied_deg)
        probe = self.q_pa * self._probe_cp + self._noise * self._rng.standard_normal(10)
        taps = self.q_pa * (self._tap_cp + self._tap_per_deg * self.applied_deg[1])
        taps = taps + self._noise * self._rng.standard_normal(7)
        row = dict(zip(PROBE_PORTS, probe.tolist(), strict=True))
        row.update(zip(TAPS, taps.tolist(), strict=True))
        row.update(zip(APPLIED, self.applied_deg.tolist(), strict=True))
        return row


def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing, before anyone opens it
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


@dataclass
class EmulatorStats:
    frames: int
    tx_dropped: int
    rx_bad: int
    overruns: int
    cmd_rejected: int


class DeviceEmulator:
    """A :class:`DeviceCore` with a plant, behind a pseudo-terminal, at a fixed sensor rate.

    Parameters
    ----------
    plant : see the module docstring.
    rate_hz : sensor rate in [Hz] (the Teensy's default, 400).
    safety : limits, trim and watchdog (default +-25 deg, trim 0, 50 ms).
    firmware_id : reported in HELLO.
    clock_start_us : the emulated ``micros()`` at start (near 2^32 to exercise the wrap).
    log_path : optional run file of every step: ``t_s``, ``seq``, the device ``status`` and
        ``last_cmd_seq`` at the sample (as in its sensor frame), the command given to the plant
        (``u_*_deg``) and the plant's columns; flushed every 0.1 s of rows.

    Use :meth:`start` / :meth:`stop` (a background thread, for tests) or :meth:`serve`.
    """

    def __init__(
        self,
        plant: Plant,
        *,
        rate_hz: float = 400.0,
        safety: SafetyConfig | None = None,
        firmware_id: str = "tusk-emulator",
        clock_start_us: int = 0,
        log_path: str | Path | None = None,
    ) -> None:
        if not rate_hz > 0:
            raise ConfigError("rate_hz", f"must be positive, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self._port = PlantPort(plant)
        self._clock_start_us = int(clock_start_us)
        self._t0_ns = time.monotonic_ns()
        self._master, self._slave, self.path = _open_pty()
        self._pending = b""
        self._log_path = log_path
        self._log: RunWriter | None = None
        self._link_path: Path | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.core = DeviceCore(
            self._sample,
            self._write,
            safety=safety,
            period_us=round(1e6 / rate_hz),
            firmware_id=firmware_id,
            now_us=self.micros(),
            micros=self.micros,
        )
        bind = getattr(plant, "bind", None)
        if callable(bind):
            bind(self)

    def micros(self) -> int:
        """The emulated device clock (u32 microseconds)."""
        return (self._clock_start_us + (time.monotonic_ns() - self._t0_ns) // 1000) % 2**32

    def link(self, path: str | Path) -> None:
        """Also expose the pty as a symlink ``path`` (a stable name, as /dev/serial/by-id/)."""
        path = Path(path)
        path.unlink(missing_ok=True)
        path.symlink_to(self.path)
        self._link_path = path

    def _write(self, data: bytes) -> bool:
        # whole frame or nothing; a partly written frame's tail goes out first next time
        try:
            if self._pending:
                n = os.write(self._master, self._pending)
                self._pending = self._pending[n:]
                if self._pending:
                    return False
            n = os.write(self._master, data)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return False  # nobody at the other end
        self._pending = data[n:]
        return True

    def _sample(self, output_deg: np.ndarray) -> Sample:
        sample = self._port(output_deg)
        if self._log_path is not None:
            safety = self.core.safety
            row = {
                "t_s": (time.monotonic_ns() - self._t0_ns) * 1e-9,
                "seq": float(self.core.seq),
                "status": float(safety.status),
                "last_cmd_seq": float(safety.last_seq if safety.have_seq else 0),
                **dict(zip(COMMANDED, self._port.command_deg.tolist(), strict=True)),
                **self._port.row,
            }
            try:
                if self._log is None:
                    self._log = RunWriter(
                        self._log_path,
                        list(row),
                        {
                            "sample_rate_hz": self.rate_hz,
                            "description": "device emulator: plant input and output",
                        },
                        flush_rows=max(1, round(0.1 * self.rate_hz)),
                    )
                self._log.append([row.get(c, 0.0) for c in self._log.columns])
            except LogWriteError as exc:
                self._log_failed(exc)
        return sample

    def _log_failed(self, exc: LogWriteError) -> None:
        """The log's one write error (disk full, file too large): say it once and keep serving
        without a log, as the host loop does (what was written reads back, docs/onboard.md)."""
        warnings.warn(f"{exc}; the device keeps serving without a log", TuskWarning, stacklevel=2)
        self._log_path = None

    def _close_log(self, *, flush_only: bool) -> None:
        if self._log is None:
            return
        try:
            self._log.flush() if flush_only else self._log.close()
        except LogWriteError as exc:
            if self._log_path is not None:  # not said yet
                self._log_failed(exc)

    def serve(self, *, duration_s: float | None = None) -> EmulatorStats:
        """Run until :meth:`stop`, KeyboardInterrupt or ``duration_s``; sleeps in ``select``
        until the next deadline, never busy-waits."""
        end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not self._stop.is_set() and (end is None or time.monotonic() < end):
                wait_s = self.core.due_in_us(self.micros()) * 1e-6
                ready, _, _ = select.select([self._master], [], [], min(wait_s, 0.05))
                if ready:
                    try:
                        data = os.read(self._master, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    except OSError:
                        data = b""  # host side closed: keep running, as a Teensy would
                        time.sleep(min(wait_s, 0.05))
                    if data:
                        self.core.rx(data, self.micros())
                self.core.poll(self.micros())
        finally:
            self._close_log(flush_only=True)
        return self.stats()

    def stats(self) -> EmulatorStats:
        c = self.core
        return EmulatorStats(c.seq, c.tx_dropped, c.rx_bad, c.overruns, c.safety.cmd_rejected)

    def start(self) -> str:
        """Serve in a background thread; returns the device path."""

        def run() -> None:
            try:
                self.serve()
            except BaseException as exc:  # surfaced by stop()
                self.error = exc

        self._thread = threading.Thread(target=run, name="tusk-device", daemon=True)
        self._thread.start()
        return str(self._link_path or self.path)

    def stop(self) -> EmulatorStats:
        """Stop serving and close the pty (the host sees the device disappear)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.close()
        if self.error is not None:
            raise self.error
        return self.stats()

    def close(self) -> None:
        if self._link_path is not None:
            self._link_path.unlink(missing_ok=True)
            self._link_path = None
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1
        self._close_log(flush_only=False)

    def __enter__(self) -> DeviceEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def serve_pty(
    plant: Plant,
    *,
    rate_hz: float = 400.0,
    safety: SafetyConfig | None = None,
    link_path: str | Path | None = None,
    duration_s: float | None = None,
    firmware_id: str = "tusk-emulator",
    clock_start_us: int = 0,
    log_path: str | Path | None = None,
    stream=None,
) -> EmulatorStats:
    """Serve ``plant`` behind a pty in the foreground (what ``tusk tunnel serve --pty`` runs).

    Prints ``PTY <path>`` (flushed) on ``stream`` (default stdout) once the device is ready,
    then serves until Ctrl-C, SIGTERM or ``duration_s``; returns the device counters.
    """
    import signal
    import sys

    stream = stream if stream is not None else sys.stdout
    emulator = DeviceEmulator(
        plant,
        rate_hz=rate_hz,
        safety=safety,
        firmware_id=firmware_id,
        clock_start_us=clock_start_us,
        log_path=log_path,
    )

    def on_term(signum, frame):  # SIGTERM ends the run like Ctrl-C
        raise KeyboardInterrupt

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_term) if in_main else None
    try:
        if link_path is not None:
            emulator.link(link_path)
        print(f"PTY {link_path or emulator.path}", file=stream, flush=True)
        try:
            emulator.serve(duration_s=duration_s)
        except KeyboardInterrupt:
            pass
        return emulator.stats()
    finally:
        emulator.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

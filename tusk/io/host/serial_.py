"""The serial transport of :class:`~tusk.io.host.link.Link`, on pyserial (imported on first use).

Rules from docs/references.md "Serial link": open with ``exclusive=True``; never
``read(n)`` (it blocks for n bytes) but ``select`` then ``read(in_waiting)``; ``in_waiting`` can
raise a plain OSError when a pty goes away; take the newest frame, since kernel buffers
otherwise build up lag.
"""

from __future__ import annotations

import os
import select
import time

from ...errors import LinkError, require
from .. import protocol as P
from .link import Link

_BACKLOG_READ = 2048  # [bytes]: half the Linux tty buffer; a normal tick reads one or two frames


class SerialLink(Link):
    """:class:`Link` over a serial port (the Teensy's USB serial, or a pty) with pyserial.

    Parameters
    ----------
    port : device path, e.g. ``/dev/ttyACM0``, ``/dev/serial/by-id/...`` or a pty.
    reconnect : when the device disappears, keep trying to reopen ``port`` (reads then time
        out instead of raising); else raise :class:`~tusk.errors.LinkError`.
    reconnect_period_s : time between reopen attempts.
    open_timeout_s : how long the first open may keep retrying.
    baudrate : ignored by USB serial (it runs at USB speed) and ptys; kept for real UARTs.
    timesync_period_s : see :class:`Link`.
    handshake_timeout_s : how long to wait for the device's HELLO after each (re)open.

    Raises
    ------
    LinkError
        When the port cannot be opened within ``open_timeout_s`` (missing, or held by another
        program: the port is opened exclusively), or the device sends no HELLO.
    """

    def __init__(
        self,
        port: str | os.PathLike,
        *,
        reconnect: bool = True,
        reconnect_period_s: float = 0.1,
        open_timeout_s: float = 2.0,
        baudrate: int = 115200,
        timesync_period_s: float = 0.25,
        handshake_timeout_s: float = 1.0,
    ) -> None:
        super().__init__(timesync_period_s=timesync_period_s)
        self._serial = require("serial", "serial", "the serial link (SerialLink)")
        self.port = os.fspath(port)
        self.reconnect = reconnect
        self.reconnect_period_s = reconnect_period_s
        self.baudrate = baudrate
        self._ser = None
        self._pending = b""
        self._last_attempt = 0.0
        self._open_error: Exception | None = None
        self.handshake_timeout_s = handshake_timeout_s
        deadline = time.monotonic() + open_timeout_s
        while not self._try_open():
            if time.monotonic() >= deadline:
                raise LinkError(
                    f"cannot open serial port {self.port}: {self._open_error} "
                    "(check the path, that the device is plugged in, and that no "
                    "other program holds the port)"
                ) from self._open_error
            time.sleep(reconnect_period_s)
        if self.device is None:
            self.close()
            raise LinkError(
                f"{self.port} opened but sent no tusk HELLO within "
                f"{handshake_timeout_s} s ({self.stats.corrupted} packets did not "
                f"decode): is the firmware running and speaking protocol version "
                f"{P.PROTOCOL_VERSION}?"
            )
        self._event("connect", self.port)

    def describe(self) -> str:
        return f"SerialLink({self.port})"

    @property
    def connected(self) -> bool:
        return self._ser is not None

    def _try_open(self) -> bool:
        self._last_attempt = time.monotonic()
        try:
            ser = self._serial.Serial(
                self.port, self.baudrate, timeout=0, write_timeout=0, exclusive=True
            )
        except (self._serial.SerialException, OSError, ValueError) as exc:
            self._open_error = exc
            return False
        os.set_blocking(ser.fileno(), False)
        ser.reset_input_buffer()  # whatever queued up while nobody read is stale
        self._ser = ser
        self._pending = b""
        if not self._start_session(self.handshake_timeout_s):
            self._event("no_hello", f"{self.port}: no HELLO within {self.handshake_timeout_s} s")
        return True

    def _disconnected(self, exc: Exception) -> None:
        ser, self._ser = self._ser, None
        try:
            ser.close()
        except (self._serial.SerialException, OSError):
            pass
        self.stats.disconnects += 1
        self._event("disconnect", f"{self.port}: {exc}")
        if not self.reconnect:
            raise LinkError(f"serial port {self.port} went away: {exc}") from exc

    def _reopen(self, timeout_s: float) -> None:
        """Try to reopen, sleeping (not spinning) between attempts until ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            wait = self._last_attempt + self.reconnect_period_s - time.monotonic()
            if wait > 0:
                if time.monotonic() + wait > deadline:
                    time.sleep(max(0.0, deadline - time.monotonic()))
                    return
                time.sleep(wait)
            if self._try_open():
                self.stats.reconnects += 1
                self._event("reconnect", self.port)
                return
            if time.monotonic() >= deadline:
                return

    def _wait_bytes(self, timeout_s: float) -> bytes:
        if self._ser is None:
            self._reopen(timeout_s)
            return b""
        fd = self._ser.fileno()
        try:
            ready, _, _ = select.select([fd], [], [], timeout_s)
            if not ready:
                return b""
            chunks = [self._ser.read(self._ser.in_waiting or 1)]
            # A tty hands out at most its 4 kB line-discipline buffer per read and refills it
            # asynchronously: after a big read (a backlog), wait briefly for the rest, so that
            # the newest frame is really the newest.
            while len(chunks[-1]) >= _BACKLOG_READ and len(chunks) < 256:
                ready, _, _ = select.select([fd], [], [], 0.002)
                if not ready:
                    break
                chunks.append(self._ser.read(self._ser.in_waiting or 1))
            return b"".join(chunks)
        except (self._serial.SerialException, OSError) as exc:
            self._disconnected(exc)
            return b""

    def _write(self, data: bytes) -> bool:
        if self._ser is None:
            return False
        fd = self._ser.fileno()
        try:
            if self._pending:
                n = os.write(fd, self._pending)
                self._pending = self._pending[n:]
                if self._pending:
                    return False  # still backed up: drop this frame, never block
            n = os.write(fd, data)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError as exc:
            self._disconnected(exc)
            return False
        self._pending = data[n:]
        return True

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (self._serial.SerialException, OSError):
                pass
            self._ser = None

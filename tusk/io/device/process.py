"""A device served on a pseudo-terminal by another process: the firmware's C peer
(:class:`tusk.io.cpeer.CPeer`), the Python emulator (``python -m tusk.io``) or the virtual tunnel
(``tusk tunnel serve --pty``). Each prints ``PTY <path>`` on stdout first, flushed, serves until
SIGTERM and then prints its report."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Sequence

from ...errors import LinkError


class PtyProcess:
    """A process serving a device on a pty; ``path`` is the device once :meth:`start` returned.

    Parameters
    ----------
    argv : the command line; prefix it (``["chrt", "-f", "50", *argv]``) before :meth:`start`.
    """

    def __init__(self, argv: Sequence[str]) -> None:
        self.argv = [str(a) for a in argv]
        self.proc: subprocess.Popen | None = None
        self.path: str | None = None
        self.report = ""

    @classmethod
    def tunnel(cls, *args: str) -> PtyProcess:
        """``tusk tunnel serve --pty ARGS`` with this interpreter."""
        return cls([sys.executable, "-m", "tusk.cli", "tunnel", "serve", "--pty", *args])

    @classmethod
    def emulator(cls, *args: str) -> PtyProcess:
        """``python -m tusk.io ARGS``: the Python device emulator with its stand-in plant."""
        return cls([sys.executable, "-m", "tusk.io", *args])

    def start(self) -> str:
        """Start the process and return the device path once its pty is ready; a process that
        prints anything else first is stopped and raises :class:`LinkError` with its output."""
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        line = self.proc.stdout.readline()
        if not line.startswith("PTY "):
            self.stop()
            raise LinkError(f"{self.argv[0]} did not start: {line!r} {self.report}")
        self.path = line.split(maxsplit=1)[1].strip()
        return self.path

    def stop(self, timeout_s: float = 20.0) -> str:
        """SIGTERM (the device disappears), killed after ``timeout_s``; returns what the process
        printed after the PTY line, stdout then stderr (its report, warnings included)."""
        if self.proc is None or self.proc.returncode is not None:
            return self.report
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self.report = "\n".join(s.strip() for s in (out, err) if s and s.strip())
        return self.report

    def __enter__(self) -> PtyProcess:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

"""Progress display for long work, on standard error.

On a terminal it redraws one line at most every 0.2 s; elsewhere (CI logs, pipes) it prints a line
at each tenth of the way, so logs stay short. Every line after the first step says about how long
is left, at the mean rate so far. ``quiet=True`` silences it.
"""

from __future__ import annotations

import sys
import time


class Progress:
    """Count ``total`` steps of ``label``; use as a context manager or call :meth:`close`."""

    def __init__(self, total: int, label: str, *, quiet: bool = False, stream=None) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.detail = ""
        self._start = time.monotonic()
        self._last_draw = 0.0
        self._last_tenth = -1
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, steps: int = 1, detail: str = "") -> None:
        """Advance by ``steps``; ``detail`` is shown beside the count (e.g. a loss)."""
        self.done = min(self.done + steps, self.total)
        self.detail = detail or self.detail
        if self.quiet:
            return
        now = time.monotonic()
        tenth = 10 * self.done // self.total
        if self._tty and (now - self._last_draw > 0.2 or self.done == self.total):
            self._last_draw = now
            self.stream.write("\r" + self._line(now) + "\x1b[K")
            self.stream.flush()
        elif not self._tty and tenth != self._last_tenth:
            self._last_tenth = tenth
            self.stream.write(self._line(now) + "\n")
            self.stream.flush()

    def _line(self, now: float) -> str:
        elapsed = now - self._start
        pct = 100.0 * self.done / self.total
        text = f"{self.label}: {self.done}/{self.total} ({pct:3.0f} %) {elapsed:6.1f} s"
        left = self.time_left_s(now)
        if left is not None:
            text += f", {format_duration(left)} left"
        return f"{text}  {self.detail}" if self.detail else text

    def time_left_s(self, now: float | None = None) -> float | None:
        """Estimated time to finish [s], at the mean rate so far (None before the first step
        and once done)."""
        if not 0 < self.done < self.total:
            return None
        now = time.monotonic() if now is None else now
        return (now - self._start) * (self.total - self.done) / self.done

    def close(self) -> None:
        if not self.quiet and self._tty:
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def format_duration(seconds: float) -> str:
    """``"about 45 s"``, ``"about 3 min"``, ``"about 1.2 h"``."""
    if seconds < 90:
        return f"about {seconds:.0f} s"
    if seconds < 5400:
        return f"about {seconds / 60:.0f} min"
    return f"about {seconds / 3600:.1f} h"


def stage(message: str, *, quiet: bool = False) -> None:
    """Print one stage heading of a multi-stage job (``tusk demo``) to standard error."""
    if not quiet:
        print(f"== {message}", file=sys.stderr, flush=True)

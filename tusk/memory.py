"""Memory a long job will need, checked against what the user allows (``--max-memory``).

Two guards, so that a campaign too large for the machine ends with a message that says what to
do, never with the kernel's out-of-memory kill:

1. an estimate before the work starts (:func:`check_estimate`): the run files' size says how
   many cells reading them takes (8 bytes each), the samples to analyse what the analysis takes
   (:data:`DIAGNOSIS_BYTES_PER_SAMPLE`, measured by ``benchmarks/bench_scale.py``);
2. a hard cap while it runs (:class:`MemoryCap`): the process's data segment is limited to the
   allowance (``RLIMIT_DATA``), so an allocation past it raises ``MemoryError`` in Python, which
   becomes :class:`~tusk.errors.MemoryLimitExceeded` with the same advice.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

try:
    import resource
except ImportError:  # not on Windows: only the estimate guards there
    resource = None

from .errors import ConfigError, MemoryLimitExceeded

GB = 1e9
# What the interpreter, numpy, scipy and the loaded modules take before any data [bytes].
BASE_BYTES = 0.35 * GB
# Working memory of `tusk diagnose` per diagnosed sample beyond the interpreter and the feature
# cache [bytes] (the diagnosed runs, residual data, the nuisance basis, the per-run views, one
# feature set at a time, read run by run past the cache), measured on the paper campaign by
# benchmarks/bench_scale.py: 2.59 kB at 16x (1.87 GB peak, 512,000 diagnosed samples, less
# 0.35 GB and the 195 MB cache) and 2.52 kB at 30x (3.14 GB, 960,000, cache 366 MB).
DIAGNOSIS_BYTES_PER_SAMPLE = 2600.0
# The data segment counts memory that is reserved and never touched (thread arenas, library
# buffers: about 0.1-0.3 GB more than the resident memory): the cap allows that much beyond.
CAP_SLACK_BYTES = 0.25 * GB
_UNITS = {"": 1.0, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}
_BINARY = {"ki": 2**10, "mi": 2**20, "gi": 2**30, "ti": 2**40}


def parse_size(text: str) -> int:
    """Bytes in ``"4G"``, ``"4GB"``, ``"512M"``, ``"3.5GiB"`` or a plain number of bytes."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kmgt]i?)?b?\s*", str(text), re.IGNORECASE)
    if not m:
        raise ConfigError(
            "--max-memory", f"cannot read {text!r} as a size; write e.g. 8G, 512M or 3.5GiB"
        )
    unit = (m.group(2) or "").lower()
    factor = _BINARY[unit] if unit.endswith("i") else _UNITS[unit]
    size = int(float(m.group(1)) * factor)
    if size < 64 * 2**20:
        raise ConfigError("--max-memory", f"{text!r} is under 64 MB; give at least 256M")
    return size


def format_size(size: float) -> str:
    return f"{size / GB:.2f} GB"


def campaign_files(source: Path | list[Path]) -> list[Path]:
    """The run files of a campaign folder (those its campaign.json lists), or the files."""
    import json

    if isinstance(source, Path) and source.is_dir():
        index = source / "campaign.json"
        try:
            entries = json.loads(index.read_text(encoding="utf-8")).get("runs", [])
        except (OSError, ValueError, AttributeError):
            return []  # the reader reports what is wrong with the index
        return [source / e["file"] for e in entries if isinstance(e, dict) and "file" in e]
    paths = [source] if isinstance(source, Path) else list(source)
    return [p for p in paths if p.is_file()]


def check_estimate(need: float, limit: float | None, what: str, fix: str) -> None:
    """Raise :class:`MemoryLimitExceeded` when ``need`` bytes exceed ``limit``."""
    if limit is not None and need > limit:
        raise MemoryLimitExceeded(
            f"{what} needs about {format_size(need)}, more than --max-memory "
            f"{format_size(limit)}; {fix}",
            need_bytes=need,
            limit_bytes=limit,
        )


class MemoryCap:
    """Limit the process's data segment to ``limit`` bytes while in the block; a
    ``MemoryError`` inside becomes :class:`MemoryLimitExceeded` with ``fix``.

    ``limit`` None: no cap (a ``MemoryError`` still gets the message). The cap is given back on
    exit. Where the platform has no ``RLIMIT_DATA`` only the estimate guards.
    """

    def __init__(self, limit: float | None, what: str, fix: str) -> None:
        self.limit, self.what, self.fix = limit, what, fix
        self._old = None

    def __enter__(self) -> MemoryCap:
        if self.limit is not None and hasattr(resource, "RLIMIT_DATA"):  # (None: Windows)
            self._old = resource.getrlimit(resource.RLIMIT_DATA)
            hard = self._old[1]
            cap = int(self.limit + CAP_SLACK_BYTES)
            cap = cap if hard == resource.RLIM_INFINITY else min(cap, hard)
            resource.setrlimit(resource.RLIMIT_DATA, (cap, hard))
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if self._old is not None:
            resource.setrlimit(resource.RLIMIT_DATA, self._old)
        if (
            kind is not None
            and issubclass(kind, MemoryError)
            and not isinstance(exc, MemoryLimitExceeded)
        ):
            limit = f"--max-memory {format_size(self.limit)}" if self.limit else "the memory free"
            raise MemoryLimitExceeded(
                f"{self.what} ran out of memory ({limit}); {self.fix}",
                need_bytes=None,
                limit_bytes=self.limit,
            ) from None


def current_rss_bytes() -> float:
    """Resident memory of this process now [bytes] (the peak where /proc is not there)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        if resource is None:
            return 0.0
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0


DIAGNOSE_FIX = (
    "raise --max-memory if the machine has it, or diagnose fewer or shorter runs at a time "
    "(pass some run files instead of the folder, or --roles validation)"
)


def diagnosis_cache_mb(
    n_samples: int, limit: float | None, *, arrays_bytes: float, most_mb: float = 512.0
) -> float:
    """Check that diagnosing ``n_samples`` fits in ``limit`` (raise
    :class:`MemoryLimitExceeded` if not) and return the feature cache to keep beside it [MB]:
    a quarter of the campaign's own arrays (``arrays_bytes``), between 32 MB and ``most_mb``,
    and within half of what ``limit`` leaves. (Half of them took the 16x campaign's diagnosis
    past 0.5 GB + twice its arrays: 2.26 GB against 2.06 GB.)"""
    need = current_rss_bytes() + DIAGNOSIS_BYTES_PER_SAMPLE * n_samples
    check_estimate(need + 32e6, limit, f"diagnosing {n_samples} samples", DIAGNOSE_FIX)
    cache = min(arrays_bytes / 4e6, most_mb)
    if limit is not None:
        cache = min(cache, (limit - need) / 2e6)
    return float(max(cache, 32.0))


def check_reading(files: list[Path], limit: float | None) -> None:
    """Refuse, before reading, run files that will not fit in ``limit``: one run alone (a run
    is read whole, column by column, never in pieces), or all of them."""
    from .runs_io import estimated_cells

    if limit is None or not files:
        return
    cells = {p: estimated_cells(p) for p in files}
    total = sum(cells.values())
    big = max(files, key=cells.get)
    if 2 * cells[big] >= total:  # one run is most of it: say that run is too large
        check_estimate(
            BASE_BYTES + 8 * cells[big],
            limit,
            f"the run {big.name} (about {cells[big]:,} numbers) alone",
            "a run is read whole, not in chunks: split it into shorter runs (rows in time "
            "order, each file with the same header and sidecar), or raise --max-memory",
        )
    check_estimate(BASE_BYTES + 8 * total, limit, f"reading {len(files)} run files", DIAGNOSE_FIX)

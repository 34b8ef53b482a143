"""What every log reader offers, and which reader a file needs.

A reader opens one file and offers two things: :meth:`~LogSource.streams` (what the file holds,
for ``tusk import --inspect``) and :meth:`~LogSource.read` (the samples of the channels a map
names, as :class:`~tusk.interop.resample.Series` on the file's own clock in [s]). Readers:
:mod:`tusk.interop.tables` (CSV, Parquet), :mod:`tusk.interop.rosbag_` (ROS 1 and ROS 2 bags,
MCAP; needs rosbags), :mod:`tusk.interop.ulog_` (PX4 ULog; needs pyulog).
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ..errors import SourceError, TuskWarning
from .mapping import FORMATS, Channel, ImportMap
from .resample import Series


class LogImportWarning(TuskWarning):
    """A log imports, but not cleanly: a channel with a large gap, a corrupt stretch skipped."""


@dataclass(frozen=True)
class Stream:
    """One column of a table, or one topic (instance) of a message log.

    Attributes
    ----------
    name : the column, or the topic (ULog: ``topic`` or ``topic[instance]``).
    kind : the message type (``"geometry_msgs/msg/WrenchStamped"``), or ``"column"``.
    fields : numeric fields of a message (paths a map can name), empty for a column.
    samples : how many samples or messages.
    rate_hz : median rate.
    start_s, end_s : first and last time on the file's clock [s].
    """

    name: str
    kind: str
    fields: tuple[str, ...]
    samples: int
    rate_hz: float
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def as_dict(self) -> dict:
        return {**asdict(self), "fields": list(self.fields), "duration_s": self.duration_s}


def stream_of(name: str, kind: str, fields, t_s: np.ndarray) -> Stream:
    """A :class:`Stream` with rate and span measured from its sample times ``t_s``."""
    t_s = np.sort(np.asarray(t_s, dtype=float))
    dt = np.diff(t_s)
    dt = dt[dt > 0]
    rate = 1.0 / float(np.median(dt)) if len(dt) else float("nan")
    start, end = (float(t_s[0]), float(t_s[-1])) if len(t_s) else (float("nan"),) * 2
    return Stream(name, kind, tuple(fields), len(t_s), rate, start, end)


class LogSource(Protocol):
    """An open log file."""

    path: Path

    def streams(self, imap: ImportMap | None = None) -> list[Stream]: ...

    def read(self, channels: Sequence[Channel], imap: ImportMap) -> dict[str, Series]: ...


_READERS = {
    "csv": "tusk.interop.tables:CsvSource",
    "parquet": "tusk.interop.tables:ParquetSource",
    "ros1": "tusk.interop.rosbag_:BagSource",
    "ros2": "tusk.interop.rosbag_:BagSource",
    "mcap": "tusk.interop.rosbag_:BagSource",
    "ulog": "tusk.interop.ulog_:ULogSource",
}
_SUFFIXES = {
    ".csv": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".bag": "ros1",
    ".db3": "ros2",
    ".mcap": "mcap",
    ".ulg": "ulog",
}


def detect_format(path: Path) -> str:
    """The format of ``path`` by its name: a folder with metadata.yaml is a ROS 2 bag."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        raise SourceError(
            path,
            "a folder without metadata.yaml",
            fix="give a ROS 2 bag folder, or one file (.csv .parquet .bag .db3 .mcap .ulg)",
        )
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise SourceError(
            path,
            f"unknown file type {path.suffix!r}",
            fix=f"use .csv .parquet .bag .db3 .mcap .ulg, or set [source] format to one of "
            f"{', '.join(FORMATS)}",
        )
    return fmt


def open_source(path: str | Path, fmt: str | None = None) -> LogSource:
    """Open ``path`` with the reader of its format (``fmt``, else by its name)."""
    path = Path(path)
    if not path.exists():
        raise SourceError(path, "file not found")
    fmt = fmt or detect_format(path)
    module, _, cls = _READERS[fmt].partition(":")
    return getattr(importlib.import_module(module), cls)(path, fmt)


def missing(path: Path, what: str, name: str, channel: Channel, have: Sequence[str]):
    """The error for a map naming a ``what`` (topic, field, column) that the file lacks: it
    suggests the closest names and lists what the file has."""
    have = list(have)
    close = difflib.get_close_matches(name, have, n=3, cutoff=0.5)
    hint = f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""
    shown = ", ".join(have[:12]) + (f" and {len(have) - 12} more" if len(have) > 12 else "")
    return SourceError(
        path,
        f"{what} '{name}' (mapped to '{channel.name}') is not in the file",
        fix=f"{hint}the file has: {shown or 'nothing'}; see `tusk import --inspect {path}`",
    )

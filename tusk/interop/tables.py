"""Tables as sources: a DAQ's CSV export or a Parquet file, one column per channel.

The time is one column (``[source] time_column``, in ``time_unit``). A channel recorded at a
lower rate than the table's rows leaves empty cells between its samples (what multi-rate DAQ
exports do): those rows are not samples of it, so each channel is read where it holds a number.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import SourceError, require
from ..runs import TIME
from .mapping import Channel, ImportMap
from .resample import Series, clean
from .sources import Stream, missing, stream_of


class _Table:
    """Columns as float arrays (non-numeric cells NaN)."""

    path: Path
    columns: dict[str, np.ndarray]

    def streams(self, imap: ImportMap | None = None) -> list[Stream]:
        """Each column with its rate on the time column: the map's, else ``t_s`` if there,
        else the row number (then the rate is per row and the kind says so)."""
        name = imap.time_column if imap is not None else TIME
        factor = imap.time_factor if imap is not None else 1.0
        t = self.columns[name] * factor if name in self.columns else None
        kind = "column" if t is not None else "column (rate per row: no time column)"
        out = []
        for col, values in self.columns.items():
            finite = np.isfinite(values)
            times = t[finite] if t is not None else np.flatnonzero(finite).astype(float)
            out.append(stream_of(col, kind, (), times))
        return out

    def read(self, channels: Sequence[Channel], imap: ImportMap) -> dict[str, Series]:
        if imap.time_column not in self.columns:
            raise SourceError(
                self.path,
                f"time column '{imap.time_column}' is not in the file",
                where=f"column '{imap.time_column}'",
                fix=f"set [source] time_column to one of: {', '.join(list(self.columns)[:12])}",
            )
        t = self.columns[imap.time_column] * imap.time_factor
        out = {}
        for ch in channels:
            if ch.column is None:
                raise SourceError(
                    self.path,
                    f"'{ch.name}' names a topic, but a table has columns",
                    where=f"columns.{ch.name}",
                    fix=f'write {ch.name} = {{ column = "..." }}',
                )
            if ch.column not in self.columns:
                raise missing(self.path, "column", ch.column, ch, list(self.columns))
            out[ch.name] = clean(t, self.columns[ch.column])
        return out


class CsvSource(_Table):
    """A CSV file with a header row; empty or non-numeric cells are not samples."""

    def __init__(self, path: Path, fmt: str = "csv") -> None:
        self.path = path
        try:
            with open(path, encoding="utf-8", newline="") as fh:
                header = [h.strip() for h in next(csv.reader(fh), [])]
        except UnicodeDecodeError as exc:
            raise SourceError(path, f"not a text CSV file ({exc.reason})") from exc
        if not any(header):
            raise SourceError(
                path, "empty file: no header row", fix="the first line names the columns"
            )
        if len(set(header)) != len(header):
            dup = next(h for h in header if header.count(h) > 1)
            raise SourceError(path, "duplicate column", where=f"column '{dup}'")
        table = np.genfromtxt(
            path,
            delimiter=",",
            skip_header=1,
            dtype=float,
            filling_values=np.nan,
            ndmin=2,
            invalid_raise=False,
            encoding="utf-8",
        )
        if table.size == 0:
            raise SourceError(path, "no data rows")
        if table.shape[1] != len(header):
            raise SourceError(path, f"rows have {table.shape[1]} fields, the header {len(header)}")
        self.columns = {h: np.ascontiguousarray(table[:, i]) for i, h in enumerate(header)}


class ParquetSource(_Table):
    """A Parquet file (needs pyarrow); non-numeric columns are left out."""

    def __init__(self, path: Path, fmt: str = "parquet") -> None:
        pq = require("pyarrow.parquet", "interop", "reading Parquet files")
        self.path = path
        try:
            table = pq.read_table(path)
        except Exception as exc:  # pyarrow raises its own ArrowInvalid / OSError types
            raise SourceError(path, f"not a readable Parquet file ({exc})") from exc
        self.columns = {}
        for name in table.column_names:
            col = table.column(name)
            try:
                self.columns[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
            except (TypeError, ValueError):
                continue  # text or nested column: not a channel

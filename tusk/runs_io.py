"""Column readers and writers of run files, fast at lab scale (a million rows and more).

A run file is CSV (the reference format) or Parquet (``.parquet``, with the ``parquet`` extra:
``pip install tusk-control[parquet]``). Both are read column by column by a C parser, never a
Python object per cell: CSV by pyarrow's multithreaded reader when pyarrow is installed, else by
numpy's ``loadtxt`` streaming the file (a block of lines at a time, the text is never held
whole); Parquet by pyarrow. What the run *means* (header rules, validation, the messages that
name the file, column and row) stays in :mod:`tusk.runs`, which calls these.

A CSV run is read whole into memory as float64 columns (8 bytes per cell): a run larger than the
memory a user allows is refused before it is read (``tusk diagnose --max-memory``), with
:func:`estimated_cells` from the file's size.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from .errors import MissingOptionalDependency, RunFormatError
from .textio import decode_text

PARQUET_SUFFIXES = (".parquet", ".pq")
_HEAD_BYTES = 65536
_TAIL_BYTES = 1 << 20  # where the last newline of a cut-short file is looked for
_ROW_BYTES = b"0123456789+-.,eEinfaINFA"  # what a row written by tusk is made of
_CSV_BLOCK_BYTES = 1 << 20  # per parsing thread; a column's buffers are then ~100 kB+


def is_parquet(path: str | Path) -> bool:
    """Whether ``path`` names a Parquet run (by its suffix)."""
    return Path(path).suffix.lower() in PARQUET_SUFFIXES


def _pyarrow():
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    import pyarrow.csv

    return pyarrow


def read_head(path: Path) -> str:
    """The header line of a CSV run and what follows up to its first non-blank character (or
    the end): what the checks for an empty file, the header and a missing data row need,
    without reading a large file whole. Decoded strictly (:func:`tusk.textio.decode_text`: a
    byte-order mark dropped, UTF-16 or a bad byte refused naming the line)."""
    with open(path, "rb") as fh:
        first = fh.readline()
        rest = b""
        while True:
            chunk = fh.read(_HEAD_BYTES)
            rest += chunk
            if not chunk or chunk.strip():
                break
    # the header line strictly; the rest is only looked at for being blank (a character may be
    # cut at its end, and a bad byte in a data row is named when the rows are parsed)
    return decode_text(first, path, RunFormatError) + rest.decode("utf-8", "replace")


def unterminated_tail(path: Path) -> int | None:
    """The length in bytes of the file's complete lines when its last line has no newline and
    is the start of a numeric row (a writer killed in the middle of a row: the kernel may cut
    a write at a page), else None."""
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        if size == 0:
            return None
        fh.seek(size - 1)
        if fh.read(1) == b"\n":
            return None
        start = max(0, size - _TAIL_BYTES)
        fh.seek(start)
        tail = fh.read()
    cut = tail.rfind(b"\n")
    if cut < 0 or tail[cut + 1 :].strip(_ROW_BYTES):  # not the start of a numeric row
        return None
    return start + cut + 1


def read_csv_columns(path: Path, n_columns: int, n_bytes: int | None = None) -> list[np.ndarray]:
    """The data rows of a CSV run (after its header line) as ``n_columns`` float64 columns;
    with ``n_bytes``, only the file's first ``n_bytes`` (its complete lines).

    Raises ``ValueError`` when the rows are not a clean numeric table of ``n_columns`` fields
    (the caller then locates the bad cell and names it).
    """
    source = path
    if n_bytes is not None:  # rare (a killed writer): the complete part, read into memory
        with open(path, "rb") as fh:
            source = io.BytesIO(fh.read(n_bytes))
    pa = _pyarrow()
    if pa is None:
        table = np.loadtxt(
            source,
            delimiter=",",
            skiprows=1,
            dtype=float,
            ndmin=2,
            comments=None,
            encoding="utf-8",
        )
        if table.shape[1] != n_columns:
            raise ValueError(f"{table.shape[1]} fields, the header has {n_columns}")
        return [np.ascontiguousarray(table[:, i]) for i in range(n_columns)]
    names = [f"c{i}" for i in range(n_columns)]
    try:
        table = pa.csv.read_csv(
            source,
            read_options=pa.csv.ReadOptions(
                skip_rows=1, column_names=names, block_size=_CSV_BLOCK_BYTES
            ),
            parse_options=pa.csv.ParseOptions(quote_char=False),  # as numpy: no quoting
            convert_options=pa.csv.ConvertOptions(
                column_types=dict.fromkeys(names, pa.float64()),
                null_values=[],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise ValueError(str(exc)) from None
    if table.num_rows == 0:
        raise ValueError("no data rows")
    held = [table]
    del table
    return _arrow_columns(held)


def _arrow_columns(held: list) -> list[np.ndarray]:
    """Float64 numpy columns of the Arrow table in ``held`` (taken out of it, so that no
    other reference keeps it), each its own writable array, the table's buffers released
    column by column (peak: the table plus one column)."""
    import pyarrow as pa

    table = held.pop()
    pool = pa.default_memory_pool()
    out = []
    while table.num_columns:
        col = table.column(0)
        table = table.remove_column(0)
        if col.null_count:  # Parquet nulls: NaN, which validation reports by row
            col = col.fill_null(float("nan"))
        chunks = [c.to_numpy(zero_copy_only=False) for c in col.chunks]
        out.append(np.concatenate(chunks) if len(chunks) != 1 else chunks[0].copy())
        del col, chunks
        pool.release_unused()
    return out


def read_parquet(path: Path) -> tuple[list[str], list[np.ndarray]]:
    """Column names and float64 columns of a Parquet run; every column must be numeric."""
    pa = _require_pyarrow()
    import pyarrow.parquet as pq

    try:
        table = pq.ParquetFile(path, memory_map=False).read(use_threads=True)
    except (pa.ArrowInvalid, OSError) as exc:
        raise RunFormatError(
            path, f"cannot be read as Parquet ({exc})", fix="is this the right file?"
        ) from None
    names = list(table.column_names)
    for field in table.schema:
        kind = field.type
        if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
            raise RunFormatError(
                path,
                f"column of type {kind}, not a number",
                column=field.name,
                fix="every column of a run is numeric (float or integer)",
            )
    held = [table.cast(pa.schema([(n, pa.float64()) for n in names]))]
    del table
    return names, _arrow_columns(held)


def write_parquet(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write float columns as a Parquet file (zstd), atomically."""
    pa = _require_pyarrow()
    import pyarrow.parquet as pq

    table = pa.table({k: np.asarray(v, dtype=float) for k, v in columns.items()})
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)


def _require_pyarrow():
    pa = _pyarrow()
    if pa is None:
        raise MissingOptionalDependency(
            "pyarrow", "parquet", purpose="Parquet run files (CSV needs nothing extra)"
        )
    return pa


def estimated_cells(path: str | Path) -> int:
    """About how many numeric cells a run file holds, from its size (no parsing): what reading
    it whole will take, at 8 bytes a cell."""
    path = Path(path)
    size = path.stat().st_size
    if is_parquet(path):
        pa = _pyarrow()
        if pa is not None:
            import pyarrow.parquet as pq

            meta = pq.ParquetFile(path).metadata
            return int(meta.num_rows) * int(meta.num_columns)
        return size // 2
    with open(path, "rb") as fh:
        head = fh.read(_HEAD_BYTES)
    lines = head.split(b"\n")[1:-1] or [head]
    per_cell = max(1.0, np.mean([len(ln) / max(ln.count(b",") + 1, 1) for ln in lines]))
    return int(size / per_cell)

"""The run format: read, validate and write runs and campaigns.

A run is one time series of one experiment: a CSV file with a header row, plus an optional JSON
sidecar with the same stem holding free-form metadata. A campaign is a folder of runs with a
``campaign.json`` that lists them. Columns carry their unit in the name (``_pa``, ``_deg``, ...);
the table of known columns is :data:`KNOWN_COLUMNS`. Any other column is kept and carried along.

Validation never guesses: a bad file raises :class:`~tusk.errors.RunFormatError` naming the file,
the column or row, the problem and the fix.
"""

from __future__ import annotations

import csv
import io
import json
import math
import numbers
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import runs_io
from .atmosphere import air_density_kgm3 as _gas_law_density
from .errors import ConfigError, LogWriteError, RunFormatError, TuskWarning
from .progress import Progress
from .textio import parse_number, read_json, read_text

CONVENTIONS = "tusk-1"

TIME = "t_s"
PROBE_PORTS = tuple(f"probe{p}_p{i}_pa" for p in (0, 1) for i in range(1, 6))
TAPS = tuple(f"ps{i}_pa" for i in range(7))
CONTROLS = ("u_la_deg", "u_ra_deg", "u_el_deg", "u_ru_deg")
# the deflections the servos reached (a plant that models them reports these beside the command)
APPLIED = ("applied_la_deg", "applied_ra_deg", "applied_el_deg", "applied_ru_deg")
WRENCH = ("Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm")
TARGETS = tuple(f"target_{c}" for c in WRENCH)
TUNNEL_SPEED = "tunnel_speed_mps"
RIG_ATTITUDE = ("rig_alpha_deg", "rig_beta_deg")
GUST = ("gust_yaw_deg", "gust_x_m")
DENSITY = "air_density_kgm3"
AIR_TEMP = "air_temp_c"
STATIC_PRESSURE = "static_pa"  # absolute static pressure, unlike the probe and tap pressures


def probe_ports(probe: int) -> tuple[str, ...]:
    """Column names of the five ports of ``probe`` (0: right wing tip, 1: left)."""
    if probe not in (0, 1):
        raise ConfigError("probe", f"{probe!r}; give 0 (right wing tip) or 1 (left)")
    return PROBE_PORTS[5 * probe : 5 * probe + 5]


# Known columns: name -> (unit, meaning). The unit suffix after the last '_' is checked.
KNOWN_COLUMNS: dict[str, tuple[str, str]] = {
    TIME: ("s", "time since run start"),
    **{c: ("Pa", "probe port pressure relative to tunnel static") for c in PROBE_PORTS},
    **{c: ("Pa", "wing tap pressure relative to tunnel static") for c in TAPS},
    **{c: ("deg", "commanded deflection") for c in CONTROLS},
    **{c: ("N" if c.startswith("F") else "N m", "measured wrench (balance)") for c in WRENCH},
    **{c: ("N" if "_F" in c else "N m", "desired wrench") for c in TARGETS},
    TUNNEL_SPEED: ("m/s", "tunnel reference speed"),
    RIG_ATTITUDE[0]: ("deg", "rig angle of attack"),
    RIG_ATTITUDE[1]: ("deg", "rig sideslip"),
    GUST[0]: ("deg", "gust vane yaw"),
    GUST[1]: ("m", "gust vane stage position"),
    DENSITY: ("kg/m^3", "air density"),
    AIR_TEMP: ("degC", "air temperature"),
    STATIC_PRESSURE: ("Pa", "absolute static pressure"),
}

# Physical plausibility: the largest magnitude a known column may hold, by unit. A value past it
# is a unit or scaling mistake (kPa written as Pa twice, a raw ADC count), not a measurement; the
# run is refused naming the row. Generous on purpose: a small airframe in a tunnel sees loads of
# tens of N and pressures of a few kPa. Documented in docs/runs.md.
PLAUSIBLE_LIMITS: dict[str, float] = {
    "Pa": 1e6,  # ten atmospheres, absolute static included
    "N": 1e4,
    "N m": 1e4,
    "deg": 360.0,
    "m/s": 1e3,
    "m": 1e3,
    "kg/m^3": 100.0,
    "degC": 1e3,
}
# Sidecar and campaign-entry keys tusk reads, with the type each must have.
_META_TYPES: dict[str, tuple[type, ...]] = {
    "role": (str,),
    "stage": (str,),
    "name": (str,),
    "description": (str,),
    "tunnel_speed_mps": (numbers.Real,),  # numpy scalars too: in-memory runs carry them
    "sample_rate_hz": (numbers.Real,),
    "air_density_kgm3": (numbers.Real,),
    "seed": (numbers.Integral,),
}
# Longest cell or header field a run may hold (the csv module's own limit).
MAX_FIELD_CHARS = 131072

ROLES = ("calibration", "training", "validation", "tracking")
_MODEL_COLUMNS = (TIME, *PROBE_PORTS, *TAPS, *CONTROLS, *WRENCH)
REQUIRED_BY_ROLE: dict[str, tuple[str, ...]] = {
    "calibration": (TIME, *PROBE_PORTS, TUNNEL_SPEED, *RIG_ATTITUDE),
    "training": _MODEL_COLUMNS,
    "validation": _MODEL_COLUMNS,
    # a tracking set-up holds the target; a recorded tracking run has the model columns too
    "tracking": (TIME, *TARGETS),
}


def _split_unit(name: str) -> tuple[str, str]:
    base, _, suffix = name.rpartition("_")
    return (base, suffix) if base else (name, "")


_KNOWN_BASES = {_split_unit(c)[0].lower(): c for c in KNOWN_COLUMNS}


def _check_unit_suffix(name: str, path: Path | None) -> None:
    """Raise if ``name`` is a known quantity written with another unit suffix or case."""
    if name in KNOWN_COLUMNS:
        return
    expected = _KNOWN_BASES.get(_split_unit(name)[0].lower()) or _KNOWN_BASES.get(name.lower())
    if expected is None:
        return
    unit = KNOWN_COLUMNS[expected][0]
    raise RunFormatError(
        path,
        f"unit suffix does not match: tusk expects '{expected}' ({unit})",
        column=name,
        fix=f"convert the values to {unit} and rename the column to '{expected}'",
    )


@dataclass
class Run:
    """One time series: named float columns plus free-form metadata.

    Attributes
    ----------
    data : column name -> 1-D float array, all of one length, in file order.
    meta : metadata (sidecar plus campaign entry): ``role``, ``tunnel_speed_mps``, ``stage``, ...
    path : the CSV file it came from, if any.
    """

    data: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
    path: Path | None = None

    @property
    def name(self) -> str:
        """Run name: ``meta['name']``, else the file stem, else ``'run'``."""
        if "name" in self.meta:
            return str(self.meta["name"])
        return self.path.stem if self.path is not None else "run"

    @property
    def role(self) -> str | None:
        return self.meta.get("role")

    @property
    def columns(self) -> list[str]:
        return list(self.data)

    def __len__(self) -> int:
        return len(next(iter(self.data.values()))) if self.data else 0

    def __contains__(self, column: object) -> bool:
        return column in self.data

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self.data[column]
        except KeyError:
            raise self._missing([column], "requested") from None

    def matrix(self, columns: Sequence[str]) -> np.ndarray:
        """Columns stacked as an (N, len(columns)) float array."""
        self.require(columns, "requested")
        return (
            np.column_stack([self.data[c] for c in columns])
            if columns
            else np.empty((len(self), 0))
        )

    def require(self, columns: Iterable[str], purpose: str) -> None:
        """Raise :class:`RunFormatError` naming every column of ``columns`` that is missing."""
        missing = [c for c in columns if c not in self.data]
        if missing:
            raise self._missing(missing, purpose)

    def _missing(self, missing: list[str], purpose: str) -> RunFormatError:
        shown = ", ".join(missing[:6]) + (
            f" and {len(missing) - 6} more" if len(missing) > 6 else ""
        )
        return RunFormatError(
            self.path,
            f"missing required column(s) {shown} ({purpose})",
            column=missing[0],
            fix="add them; see the column table in tusk.runs.KNOWN_COLUMNS or README.md",
        )

    def with_columns(self, **columns: np.ndarray) -> Run:
        """A copy with columns added or replaced (each of the run's length)."""
        data = dict(self.data)
        for name, values in columns.items():
            values = np.asarray(values, dtype=float)
            if values.shape != (len(self),):
                raise RunFormatError(
                    self.path,
                    f"new column has shape {values.shape}, run has {len(self)} rows",
                    column=name,
                )
            data[name] = values
        return Run(data, dict(self.meta), self.path)

    def slice(self, rows: slice | np.ndarray) -> Run:
        """A copy restricted to ``rows`` (a slice or a boolean/integer index)."""
        return Run({k: v[rows] for k, v in self.data.items()}, dict(self.meta), self.path)


def run_from_arrays(
    columns: Mapping[str, Sequence[float] | np.ndarray], meta: dict | None = None
) -> Run:
    """Build and validate an in-memory run from column arrays."""
    run = Run({k: np.asarray(v, dtype=float) for k, v in columns.items()}, dict(meta or {}))
    validate_run(run)
    return run


def validate_run(run: Run, required: Iterable[str] = ()) -> None:
    """Check a run against the run format; raise :class:`RunFormatError` on the first problem.

    Checks: at least one row, equal column lengths, unit suffixes of known quantities, finite
    values (reporting how many are not and where), a strictly increasing ``t_s`` and the
    ``required`` columns (plus those the run's role requires).
    """
    path = run.path
    if not run.data:
        raise RunFormatError(path, "no columns", fix="write a header row and data rows")
    lengths = {k: len(v) for k, v in run.data.items()}
    if len(set(lengths.values())) > 1:
        raise RunFormatError(path, f"columns differ in length: {lengths}")
    if len(run) == 0:
        raise RunFormatError(path, "no data rows", fix="a run needs at least one sample")
    for name in run.data:
        _check_unit_suffix(name, path)
    check_meta(run.meta, path)
    role = run.meta.get("role")
    if role is not None and role not in ROLES:
        raise RunFormatError(path, f"unknown role {role!r}", fix=f"use one of {', '.join(ROLES)}")
    run.require(
        [TIME, *required, *REQUIRED_BY_ROLE.get(role, ())],
        f"role {role!r}" if role else "run format",
    )
    for name, values in run.data.items():
        bad = ~np.isfinite(values)
        if bad.any():
            rows = np.flatnonzero(bad) + 1
            shown = ", ".join(map(str, rows[:5])) + (", ..." if len(rows) > 5 else "")
            raise RunFormatError(
                path,
                f"{len(rows)} of {len(values)} values are NaN or inf "
                f"({100 * len(rows) / len(values):.1f} %), at data rows {shown}",
                column=name,
                row=int(rows[0]),
                fix="repair or drop those rows; tusk does not interpolate silently",
            )
    _check_plausible(run)
    dt = np.diff(run.data[TIME])
    if (dt <= 0).any():
        row = int(np.flatnonzero(dt <= 0)[0]) + 2
        before, after = float(run.data[TIME][row - 2]), float(run.data[TIME][row - 1])
        raise RunFormatError(
            path,
            f"time is not strictly increasing ({before!r} then {after!r})",
            column=TIME,
            row=row,
            fix="sort the rows by time and remove duplicates",
        )


def _check_plausible(run: Run) -> None:
    """Refuse a known column holding a value past :data:`PLAUSIBLE_LIMITS` for its unit."""
    for name, values in run.data.items():
        if name not in KNOWN_COLUMNS:
            continue
        unit = KNOWN_COLUMNS[name][0]
        limit = PLAUSIBLE_LIMITS.get(unit)
        if limit is None:
            continue
        bad = np.abs(values) > limit
        if bad.any():
            row = int(np.flatnonzero(bad)[0]) + 1
            raise RunFormatError(
                run.path,
                f"{values[row - 1]:.6g} {unit} is physically implausible (|value| > {limit:g} "
                f"{unit}; {int(bad.sum())} such value(s))",
                column=name,
                row=row,
                fix=f"check the units and scaling of '{name}'; the limits are "
                "tusk.runs.PLAUSIBLE_LIMITS, see docs/runs.md",
            )


def check_meta(meta: Mapping, path: Path | None) -> None:
    """Refuse a known metadata key (:data:`_META_TYPES`) holding a value of the wrong type."""
    for key, types in _META_TYPES.items():
        value = meta.get(key)
        if value is None:
            continue  # absent or null: not given (no role: a plain run)
        ok = isinstance(value, types) and not isinstance(value, (bool, np.bool_))
        if ok and isinstance(value, numbers.Real):
            ok = math.isfinite(value)
        if not ok:
            kind = (
                "a string"
                if str in types
                else "a whole number"
                if types == (numbers.Integral,)
                else "a number"
            )
            raise RunFormatError(
                path,
                f"metadata '{key}' is {_shown(value)}, expected {kind}",
                fix=f"write '{key}' as {kind} in the sidecar or the campaign entry",
            )


def _shown(value, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters: messages quote a user's cell, not a file."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def sidecar_path(csv_path: str | Path) -> Path:
    """The JSON sidecar of a run file: same folder and stem, ``.json``."""
    return Path(csv_path).with_suffix(".json")


def _read_json(path: Path) -> dict:
    value = read_json(path, RunFormatError)
    if not isinstance(value, dict):
        raise RunFormatError(path, f"expected a JSON object, got {type(value).__name__}")
    return value


def _csv_rows(path: Path, text: str):
    """csv rows of ``text``; a field over :data:`MAX_FIELD_CHARS` is a :class:`RunFormatError`."""
    reader = csv.reader(io.StringIO(text))
    row_no = 0
    try:
        for row_no, row in enumerate(reader):
            yield row_no, row
    except csv.Error as exc:
        raise RunFormatError(
            path,
            f"cannot be read as CSV ({exc}; a field over {MAX_FIELD_CHARS} characters?)",
            row=row_no + 1,
            fix="a run holds short numeric cells; is this the right file?",
        ) from None


def _parse_header(path: Path, text: str) -> list[str]:
    first = text.partition("\n")[0]
    header = next((row for _, row in _csv_rows(path, first)), [])
    header = [h.strip() for h in header]
    if not any(header):
        raise RunFormatError(
            path, "empty file: no header row", fix="the first line names the columns"
        )
    seen: set[str] = set()
    for i, name in enumerate(header):
        if not name:
            raise RunFormatError(path, f"header field {i + 1} is empty", row=0)
        if name in seen:
            raise RunFormatError(
                path,
                "duplicate column",
                column=name[:40],
                row=0,
                fix="each column name may appear once",
            )
        seen.add(name)
    return header


def _locate_bad_cell(path: Path, text: str, header: list[str]) -> RunFormatError:
    """Slow path after the fast parser failed: find the first bad cell and describe it."""
    for row_no, row in _csv_rows(path, text):
        if not row or row_no == 0:
            continue
        if len(row) != len(header):
            return RunFormatError(
                path, f"has {len(row)} fields, the header has {len(header)}", row=row_no
            )
        for name, cell in zip(header, row, strict=True):
            if parse_number(cell) is None:
                return RunFormatError(
                    path,
                    f"non-numeric value {_shown(cell.strip())}",
                    column=name[:40],
                    row=row_no,
                    fix="every cell must be a plain number; tusk reads no comment rows",
                )
    return RunFormatError(path, "could not be parsed as numbers")


def read_run(path: str | Path, *, required: Iterable[str] = (), meta: dict | None = None) -> Run:
    """Read and validate one run (CSV plus optional JSON sidecar).

    Parameters
    ----------
    path : the CSV file.
    required : columns the caller needs beyond those of the run's role.
    meta : metadata to merge over the sidecar's (a campaign entry); a key present in both with
        different values is an error.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFormatError(path, "file not found")
    if runs_io.is_parquet(path):
        header, columns = runs_io.read_parquet(path)
        line = io.StringIO()
        csv.writer(line).writerow(header)
        _parse_header(path, line.getvalue())  # the same rules for the column names
    else:
        header, columns = _read_csv(path)
    run_meta = _read_json(sidecar_path(path)) if sidecar_path(path).is_file() else {}
    check_meta(run_meta, sidecar_path(path))
    for key, value in (meta or {}).items():
        if key in run_meta and run_meta[key] != value:
            raise RunFormatError(
                path,
                f"metadata '{key}' is {run_meta[key]!r} in the sidecar "
                f"but {value!r} in campaign.json",
                fix="make the two agree",
            )
        run_meta[key] = value
    run = Run(dict(zip(header, columns, strict=True)), run_meta, path)
    validate_run(run, required)
    return run


def _read_csv(path: Path) -> tuple[list[str], list[np.ndarray]]:
    """Header and float64 columns of a CSV run; the text is read whole only to describe a bad
    cell (:mod:`tusk.runs_io` parses the rows)."""
    text = runs_io.read_head(path)
    if not text.strip():
        raise RunFormatError(path, "empty file", fix="a run needs a header row and data rows")
    header = _parse_header(path, text)
    body = text.partition("\n")[2]
    if not body.strip():
        raise RunFormatError(path, "no data rows", fix="a run needs at least one sample")
    try:
        return header, runs_io.read_csv_columns(path, len(header))
    except ValueError:
        complete = runs_io.unterminated_tail(path)
        if complete is not None:  # a log whose writer was killed in the middle of its last row
            try:
                columns = runs_io.read_csv_columns(path, len(header), complete)
            except ValueError:
                pass
            else:
                warnings.warn(
                    TuskWarning(
                        f"{path}: its last row is cut short (the writer stopped in the middle "
                        "of it, e.g. killed): read up to the last complete row"
                    ),
                    stacklevel=3,
                )
                return header, columns
        raise _locate_bad_cell(path, read_text(path, RunFormatError), header) from None


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def write_json(path: str | Path, value) -> None:
    """Write ``value`` as indented JSON (numpy scalars and arrays converted), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write_text(path, json.dumps(value, indent=2, default=_json_default) + "\n")


def format_rows(table: np.ndarray) -> str:
    """CSV lines for a 2-D float table, each value in its shortest lossless form."""
    return "".join(",".join(map(repr, row)) + "\n" for row in table.tolist())


def write_run(run: Run, path: str | Path) -> Path:
    """Write ``run`` as CSV (lossless: shortest round-trip floats), or Parquet for a
    ``.parquet`` path (lossless float64), plus its sidecar JSON."""
    path = Path(path)
    validate_run(run)
    path.parent.mkdir(parents=True, exist_ok=True)
    if runs_io.is_parquet(path):
        runs_io.write_parquet(path, run.data)
    else:
        table = np.column_stack(list(run.data.values()))
        _atomic_write_text(path, ",".join(run.data) + "\n" + format_rows(table))
    meta = {k: v for k, v in run.meta.items() if k != "name"}
    if meta:
        write_json(sidecar_path(path), meta)
    return path


class RunWriter:
    """Append rows to a run file as they happen (the onboard log), flushed every ``flush_rows``.

    What has been flushed is always a valid run: complete lines only, header first, no row
    twice. The sidecar is written on open, so the metadata survives a crash. Durability (the
    policy of docs/onboard.md):

    - A flush takes the pending rows off the queue before it writes them, in one ``os.write``
      per attempt on the file descriptor, so an interrupt (Ctrl-C, SIGTERM) can never make the
      next flush write a block again.
    - The writer knows how many bytes are complete on disk; before each write it compares that
      with the file's size and cuts back a block that an interrupt or a failed write left
      partial. SIGKILL leaves at most the rows not yet flushed unwritten, and perhaps
      the start of one row (the kernel may stop a write at a page for a fatal signal), which
      :func:`read_run` leaves out with a warning.
    - A write error (disk full, EFBIG, I/O error) cuts the file back to its last complete row
      and raises :class:`~tusk.errors.LogWriteError` once; the writer is then *failed*: later
      rows are counted in :attr:`rows_dropped` and not written, and :meth:`close` never raises
      for the file again.
    """

    def __init__(
        self,
        path: str | Path,
        columns: Sequence[str],
        meta: dict | None = None,
        *,
        flush_rows: int = 50,
    ) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        if len(set(self.columns)) != len(self.columns):
            raise RunFormatError(self.path, "duplicate column names in the log layout")
        for name in self.columns:
            _check_unit_suffix(name, self.path)
        self._pending: list[str] = []
        self._flush_rows = flush_rows
        self.rows_written = 0
        self.rows_dropped = 0
        self.error: OSError | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if meta:
                write_json(sidecar_path(self.path), meta)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise LogWriteError(self.path, exc, 0) from exc
        self._good_bytes = 0  # bytes of complete lines on disk
        self._last_block = 0  # size of the block being written (to tell whether it landed)
        self._write((",".join(self.columns) + "\n").encode("utf-8"))

    @property
    def failed(self) -> bool:
        return self.error is not None

    def append(self, values: Sequence[float]) -> None:
        """Queue one row (values in column order); flushes every ``flush_rows`` rows."""
        if len(values) != len(self.columns):
            raise RunFormatError(
                self.path, f"row has {len(values)} values, layout has {len(self.columns)}"
            )
        if self.failed:
            self.rows_dropped += 1
            return
        self._pending.append(",".join(map(repr, map(float, values))) + "\n")
        if len(self._pending) >= self._flush_rows:
            self.flush()

    def flush(self) -> None:
        """Write the queued rows; :class:`~tusk.errors.LogWriteError` on the first failure."""
        if not self._pending or self.failed:
            return
        block, n_rows = "".join(self._pending).encode("utf-8"), len(self._pending)
        self._pending = []  # off the queue first: an interrupt below cannot repeat the block
        self._write(block, n_rows)

    def _write(self, block: bytes, n_rows: int = 0) -> None:
        self._settle()
        self._last_block = len(block)
        try:
            done = 0
            while done < len(block):
                done += self._write_some(block[done:])
        except OSError as exc:
            self._fail(exc, n_rows)
            raise LogWriteError(self.path, exc, self.rows_dropped) from exc
        self._good_bytes += len(block)
        self._last_block = 0
        self.rows_written += n_rows

    def _write_some(self, data: bytes) -> int:
        """One ``write`` system call (the unit an interrupt or a full disk can cut)."""
        return os.write(self._fd, data)

    def _settle(self) -> None:
        """Make the file end at a line boundary after an interrupted write."""
        size = os.fstat(self._fd).st_size
        if size == self._good_bytes:
            return
        if size == self._good_bytes + self._last_block:  # the block landed, the count did not
            self._good_bytes = size
        else:
            os.ftruncate(self._fd, self._good_bytes)
            os.lseek(self._fd, self._good_bytes, os.SEEK_SET)
        self._last_block = 0

    def _fail(self, exc: OSError, n_rows: int) -> None:
        self.error = exc
        self.rows_dropped += n_rows
        try:  # cut back to the last complete row: what is on disk stays a readable run
            os.ftruncate(self._fd, self._good_bytes)
            os.lseek(self._fd, self._good_bytes, os.SEEK_SET)
        except OSError:
            pass

    def close(self) -> None:
        """Flush and close; raises :class:`~tusk.errors.LogWriteError` only if this flush is
        the first to fail."""
        if self._fd is None:
            return
        try:
            self.flush()
            if not self.failed:
                self._settle()
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Campaign:
    """A folder of runs listed in ``campaign.json``.

    Attributes
    ----------
    name : campaign name.
    runs : the runs, in ``campaign.json`` order, each with its entry merged into ``meta``.
    meta : the rest of ``campaign.json`` (``conventions`` and any other keys).
    root : the folder, if read from disk.
    """

    name: str
    runs: list[Run]
    meta: dict = field(default_factory=dict)
    root: Path | None = None

    def by_role(self, *roles: str) -> list[Run]:
        """Runs whose role is one of ``roles``, in campaign order."""
        unknown = set(roles) - set(ROLES)
        if unknown:
            raise ConfigError("role", f"unknown role(s) {sorted(unknown)}; roles are {ROLES}")
        return [r for r in self.runs if r.role in roles]

    def __len__(self) -> int:
        return len(self.runs)


CAMPAIGN_FILE = "campaign.json"


def read_campaign(root: str | Path, *, quiet: bool = True) -> Campaign:
    """Read a campaign folder: ``campaign.json`` plus every run it lists, each validated
    (``quiet=False``: a progress line per run, with the time left)."""
    root = Path(root)
    index_path = root / CAMPAIGN_FILE
    if not index_path.is_file():
        raise RunFormatError(
            index_path,
            "campaign index not found",
            fix="a campaign folder needs a campaign.json that lists its runs",
        )
    index = _read_json(index_path)
    entries = index.get("runs")
    if not isinstance(entries, list) or not entries:
        raise RunFormatError(
            index_path, "'runs' must be a non-empty list of {\"file\": ...} entries"
        )
    conventions = index.get("conventions", CONVENTIONS)
    if conventions != CONVENTIONS:
        raise RunFormatError(
            index_path,
            f"conventions {conventions!r} are not {CONVENTIONS!r}",
            fix="convert the data to tusk's axes, signs and units first",
        )
    runs = []
    seen: dict[Path, int] = {}
    bar = Progress(len(entries), f"reading {root.name}", quiet=quiet)
    for i, entry in enumerate(entries):
        run_path, resolved = _entry_path(index_path, root, i, entry)
        if resolved in seen:
            raise RunFormatError(
                index_path,
                f"runs[{i}] lists '{entry['file']}' again (runs[{seen[resolved]}] lists it too)",
                fix="list each run once; a run listed twice would count twice",
            )
        seen[resolved] = i
        check_meta(entry, index_path)
        runs.append(read_run(run_path, meta={k: v for k, v in entry.items() if k != "file"}))
        bar.update(1, runs[-1].name)
    bar.close()
    meta = {k: v for k, v in index.items() if k not in ("name", "runs")}
    return Campaign(str(index.get("name", root.name)), runs, meta, root)


def _entry_path(index_path: Path, root: Path, i: int, entry) -> tuple[Path, Path]:
    """The file of campaign entry ``i`` (as listed, and resolved), confined to the folder.

    Refused: a missing or non-string ``file``, an absolute path, and a path that leaves the
    folder by ``..`` or by a symlink. Nothing of the named file is read before this check, so
    no message can quote a file outside the campaign.
    """
    if not isinstance(entry, dict) or "file" not in entry:
        raise RunFormatError(index_path, f"runs[{i}] has no 'file' key")
    name = entry["file"]
    if not isinstance(name, str) or not name.strip():
        raise RunFormatError(
            index_path,
            f"runs[{i}]: 'file' is {_shown(name)}, expected a file name",
            fix='write {"file": "run.csv", ...} with the path relative to the campaign folder',
        )
    fix = "campaign runs live in the campaign folder; copy the file there"
    if Path(name).is_absolute() or Path(name).drive:
        raise RunFormatError(index_path, f"runs[{i}]: '{name}' is an absolute path", fix=fix)
    base = root.resolve()
    path = (root / name).resolve()
    if not path.is_relative_to(base):
        raise RunFormatError(
            index_path, f"runs[{i}]: '{name}' leads outside the campaign folder", fix=fix
        )
    if not path.is_file():
        raise RunFormatError(
            index_path,
            f"runs[{i}] lists '{name}', which is not there",
            fix="add the file or remove the entry",
        )
    return root / name, path


def write_campaign(campaign: Campaign, root: str | Path, *, run_format: str = "csv") -> Path:
    """Write every run of ``campaign`` as ``<name>.csv`` (``run_format="parquet"``:
    ``<name>.parquet``, see :mod:`tusk.runs_io`) plus sidecar, and ``campaign.json``."""
    write_campaign_runs(campaign.name, campaign.runs, root, campaign.meta, run_format=run_format)
    return Path(root)


def write_campaign_runs(
    name: str,
    runs: Iterable[Run],
    root: str | Path,
    meta: Mapping | None = None,
    *,
    run_format: str = "csv",
) -> list[dict]:
    """Write runs as they come (each written, then let go: a generator of runs is never held
    whole) and ``campaign.json`` at the end, as :func:`write_campaign`. Returns per run its
    ``campaign.json`` entry with ``name`` and ``samples`` (for a summary)."""
    if run_format not in ("csv", "parquet"):
        raise ConfigError("run_format", f"{run_format!r}; use 'csv' or 'parquet'")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    entries, written, names = [], [], set()
    for run in runs:
        if run.name in names:
            raise RunFormatError(root, "two runs share a name; run names become file names")
        names.add(run.name)
        write_run(run, root / f"{run.name}.{run_format}")
        entry = {"file": f"{run.name}.{run_format}"}
        entry.update(
            {k: run.meta[k] for k in ("role", "tunnel_speed_mps", "stage") if k in run.meta}
        )
        entries.append(entry)
        written.append({"name": run.name, **entry, "samples": len(run)})
    index = {"name": name, "conventions": CONVENTIONS, **(meta or {}), "runs": entries}
    write_json(root / CAMPAIGN_FILE, index)
    return written


def read_runs(source: str | Path | Sequence[str | Path], *, quiet: bool = True) -> Campaign:
    """Read a campaign folder, or one or more run files as an ad-hoc campaign."""
    if isinstance(source, (str, Path)) and Path(source).is_dir():
        return read_campaign(source, quiet=quiet)
    paths = [Path(source)] if isinstance(source, (str, Path)) else [Path(p) for p in source]
    if not paths:
        raise RunFormatError(None, "no runs given")
    return Campaign("runs", [read_run(p) for p in paths], {"conventions": CONVENTIONS}, None)


def air_density(run: Run) -> np.ndarray:
    """Air density per sample in [kg/m^3].

    From the ``air_density_kgm3`` column; else ``air_temp_c`` and ``static_pa`` by the ideal gas
    law; else a constant ``air_density_kgm3`` in the metadata. Never guessed: raises
    :class:`RunFormatError` when none is there.
    """
    if DENSITY in run:
        return run[DENSITY]
    if AIR_TEMP in run and STATIC_PRESSURE in run:
        return _gas_law_density(run[STATIC_PRESSURE], run[AIR_TEMP])
    if DENSITY in run.meta:
        return np.full(len(run), float(run.meta[DENSITY]))
    raise RunFormatError(
        run.path,
        "air density unknown",
        column=DENSITY,
        fix=f"add an '{DENSITY}' column, or '{AIR_TEMP}' and '{STATIC_PRESSURE}' columns, "
        f"or '{DENSITY}' in the sidecar",
    )

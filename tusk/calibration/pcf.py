"""Reader for Aeroprobe PCF calibration files (the vendor format of shared/data/aeroprobe).

A PCF file is ``NHL`` header lines: ``key=value`` lines (``CalPts``, ``TstPts``, ``Mach``,
``Units``, ...) and, last, a tab-separated column header; then one row per point:
Theta [deg], Phi [deg], P1..P6 [Torr, gauge], Pt [Torr, gauge total], Ps [Torr, absolute
static], Ts [degC]. The first ``CalPts`` rows are calibration points, the rest the vendor's
held-out test points. Some files hold one test row fewer than ``TstPts`` says; that is accepted
with a :class:`PcfWarning` and recorded in :attr:`PcfFile.missing_test_rows`.

Conversion to tusk: pressures Torr -> Pa (:data:`tusk.atmosphere.TORR_PA`), ports P1..P5 become
tusk ports 1..5 in file order (P6 is kept aside), q = Pt (gauge), rho from Ps and Ts by the ideal
gas law, alpha = atan(tan(Theta) cos(Phi)), beta = atan(tan(Theta) sin(Phi)).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atmosphere import TORR_PA, air_density_kgm3
from ..errors import CalibrationError, TuskWarning
from ..textio import decode_text, parse_number
from .features import MIN_DP_PA, flow_angles_deg, speed_from_q

COLUMNS = ("Theta", "Phi", "P1", "P2", "P3", "P4", "P5", "P6", "Pt", "Ps", "Ts")
_REQUIRED_KEYS = ("NHL", "CalPts", "TstPts")


class PcfFormatError(CalibrationError):
    """A PCF file is malformed.

    Attributes
    ----------
    path : the file.
    line : 1-based line number at fault (None for whole-file problems).
    field : header key or column name at fault, if any.
    """

    def __init__(
        self,
        path,
        problem: str,
        *,
        line: int | None = None,
        field: str | None = None,
        fix: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.line = line
        self.field = field
        where = [str(self.path)]
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field '{field}'")
        super().__init__(f"{', '.join(where)}: {problem}" + (f" ({fix})" if fix else ""))


class PcfWarning(TuskWarning):
    """A PCF file deviates from its header in a way that is safe to accept."""


@dataclass
class ProbePoints:
    """Calibration or test points of one probe.

    Attributes
    ----------
    pressures_pa : (N, 5) ports 1..5 relative to static [Pa].
    alpha_deg, beta_deg : (N,) flow angles [deg].
    q_pa : (N,) dynamic pressure [Pa].
    rho_kgm3 : (N,) air density [kg/m^3].
    theta_deg, phi_deg : (N,) cone and roll angles as in the file [deg].
    lines : (N,) 1-based line numbers in the file.
    """

    pressures_pa: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    q_pa: np.ndarray
    rho_kgm3: np.ndarray
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.q_pa)

    @property
    def speed_mps(self) -> np.ndarray:
        """True airspeed sqrt(2 q / rho) [m/s]."""
        return speed_from_q(self.q_pa, self.rho_kgm3)


@dataclass
class PcfFile:
    """One PCF file: header, calibration points and test points."""

    path: Path
    header: dict[str, str]
    calibration: ProbePoints
    test: ProbePoints
    missing_test_rows: int = 0
    p6_pa: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def mach(self) -> float:
        return float(self.header.get("Mach", "nan"))

    @property
    def serial(self) -> str:
        return self.header.get("Serial", self.path.stem)


def _header_int(path: Path, header: dict[str, str], lines: dict[str, int], key: str) -> int:
    try:
        value = int(header[key].strip())
    except ValueError:
        raise PcfFormatError(
            path,
            f"{key}={header[key].strip()!r} is not a whole number",
            line=lines[key],
            field=key,
        ) from None
    if value < 0 or (key == "NHL" and value < 2):
        raise PcfFormatError(path, f"{key}={value} is out of range", line=lines[key], field=key)
    return value


def _parse_header(path: Path, text_lines: list[str]) -> tuple[dict[str, str], int, int, int]:
    header: dict[str, str] = {}
    where: dict[str, int] = {}
    for no, raw in enumerate(text_lines, start=1):
        if raw.split("\t")[0].strip().startswith("Theta"):
            break
        key, sep, value = raw.partition("=")
        if not sep:
            raise PcfFormatError(
                path, f"expected 'key=value' or the column header, got {raw.strip()!r}", line=no
            )
        header[key.strip()] = value.strip()
        where[key.strip()] = no
    else:
        raise PcfFormatError(
            path,
            "no column header line (starting with 'Theta') found",
            fix="is this an Aeroprobe PCF file?",
        )
    if header.get("FileType", "PCF").strip().upper() != "PCF":
        raise PcfFormatError(
            path,
            f"FileType is {header['FileType']!r}, not PCF",
            line=where["FileType"],
            field="FileType",
        )
    for key in _REQUIRED_KEYS:
        if key not in header:
            raise PcfFormatError(path, f"header key '{key}' is missing", field=key)
    nhl = _header_int(path, header, where, "NHL")
    if nhl != no:
        raise PcfFormatError(
            path,
            f"NHL={nhl} but the column header is on line {no}",
            line=where["NHL"],
            field="NHL",
        )
    units = header.get("Units", "Torr")
    if "Torr" not in units.split():
        raise PcfFormatError(
            path,
            f"Units={units!r}: only Torr pressures are supported",
            line=where.get("Units"),
            field="Units",
        )
    if "Mach" in header and parse_number(header["Mach"]) is None:
        raise PcfFormatError(
            path,
            f"Mach={header['Mach'][:40]!r} is not a number",
            line=where["Mach"],
            field="Mach",
        )
    return (
        header,
        _header_int(path, header, where, "CalPts"),
        _header_int(path, header, where, "TstPts"),
        nhl,
    )


def _check_columns(path: Path, line: str, line_no: int) -> None:
    names = [c.split("[")[0].strip() for c in line.split("\t") if c.strip()]
    if tuple(names) != COLUMNS:
        raise PcfFormatError(
            path,
            f"columns are {names}, expected {list(COLUMNS)}",
            line=line_no,
            fix="tusk reads 5-hole PCF files with P1..P6, Pt, Ps, Ts",
        )


def _parse_rows(
    path: Path, text_lines: list[str], first_line: int
) -> tuple[np.ndarray, np.ndarray]:
    rows, numbers = [], []
    for no, raw in enumerate(text_lines, start=first_line):
        cells = raw.split()
        if not cells:
            continue
        if len(cells) != len(COLUMNS):
            raise PcfFormatError(
                path,
                f"has {len(cells)} fields, expected {len(COLUMNS)} ({', '.join(COLUMNS)})",
                line=no,
            )
        values = []
        for name, cell in zip(COLUMNS, cells, strict=True):
            value = parse_number(cell)
            if value is None:
                raise PcfFormatError(
                    path, f"value {cell[:40]!r} is not a number", line=no, field=name
                )
            if not np.isfinite(value):
                raise PcfFormatError(path, f"value {cell!r} is not finite", line=no, field=name)
            values.append(value)
        rows.append(values)
        numbers.append(no)
    return np.array(rows, dtype=float).reshape(-1, len(COLUMNS)), np.array(numbers, dtype=int)


def _points(path: Path, table: np.ndarray, lines: np.ndarray) -> ProbePoints:
    col = {name: table[:, i] for i, name in enumerate(COLUMNS)}
    for name in ("Ps", "Ts"):
        low = col[name] <= (0.0 if name == "Ps" else -273.15)
        if low.any():
            i = int(np.flatnonzero(low)[0])
            raise PcfFormatError(
                path,
                f"{name}={col[name][i]} is not physical "
                f"({'absolute static pressure' if name == 'Ps' else 'temperature in C'})",
                line=int(lines[i]),
                field=name,
            )
    pressures_pa = table[:, 2:7] * TORR_PA
    flat = np.ptp(pressures_pa, axis=1) < MIN_DP_PA
    if flat.any():
        i = int(np.flatnonzero(flat)[0])
        raise PcfFormatError(
            path,
            f"ports P1..P5 spread by {np.ptp(pressures_pa[i]):.3g} Pa, under {MIN_DP_PA:g} Pa: "
            f"the point has no flow angle ({int(flat.sum())} such row(s))",
            line=int(lines[i]),
            fix="remove the row or repair its pressures",
        )
    alpha, beta = flow_angles_deg(col["Theta"], col["Phi"])
    return ProbePoints(
        pressures_pa=pressures_pa,
        alpha_deg=alpha,
        beta_deg=beta,
        q_pa=col["Pt"] * TORR_PA,
        rho_kgm3=air_density_kgm3(col["Ps"] * TORR_PA, col["Ts"]),
        theta_deg=col["Theta"].copy(),
        phi_deg=col["Phi"].copy(),
        lines=lines,
    )


def read_pcf(path) -> PcfFile:
    """Read an Aeroprobe PCF file into calibration and test points (see the module docstring).

    Raises
    ------
    PcfFormatError
        On a malformed file, naming the line and the field.
    """
    path = Path(path)
    if not path.is_file():
        raise PcfFormatError(path, "file not found")
    text_lines = decode_text(path.read_bytes(), path, PcfFormatError).splitlines()
    header, n_cal, n_test, nhl = _parse_header(path, text_lines)
    _check_columns(path, text_lines[nhl - 1], nhl)
    table, lines = _parse_rows(path, text_lines[nhl:], nhl + 1)
    n = len(table)
    missing = 0
    if n < n_cal + n_test:
        missing = n_cal + n_test - n
        if missing > 1 or n_cal == 0:
            raise PcfFormatError(
                path,
                f"{n} data rows, but CalPts={n_cal} + TstPts={n_test} = {n_cal + n_test}",
                field="TstPts" if n > n_cal else "CalPts",
                fix="the file is truncated",
            )
        warnings.warn(
            f"{path}: {n - n_cal} test rows, one fewer than TstPts={n_test}; "
            "using the rows that are there",
            PcfWarning,
            stacklevel=2,
        )
    elif n > n_cal + n_test:
        raise PcfFormatError(
            path,
            f"{n} data rows, more than CalPts={n_cal} + TstPts={n_test}",
            line=int(lines[n_cal + n_test]),
            fix="fix CalPts/TstPts in the header",
        )
    return PcfFile(
        path,
        header,
        _points(path, table[:n_cal], lines[:n_cal]),
        _points(path, table[n_cal:], lines[n_cal:]),
        missing,
        table[:, 7] * TORR_PA,
    )

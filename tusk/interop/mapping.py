"""The import map: a TOML file that says how a user's log becomes a tusk run.

.. code-block:: toml

    [source]
    format = "csv"          # csv | parquet | ros1 | ros2 | mcap | ulog (default: by file name)
    time_column = "time"    # tables: the time column (default "t_s")
    time_unit = "ms"        # its unit (default s)
    stamp = "header"        # bags: header.stamp where a message has one (default), or "receive"

    [resample]              # onto one clock (see tusk.interop.resample)
    rate_hz = 100           # a uniform clock over the channels' overlap, or
    # clock = "Fz_n"        # the sample times of one mapped channel
    method = "linear"       # default for every channel: linear | nearest | zoh
    max_gap_s = 0.5         # optional: a larger gap in any channel is an error

    [run]                   # metadata of every run imported with this map
    role = "validation"
    tunnel_speed_mps = 10

    [runs.lab_003]          # per-file metadata, by file stem
    tunnel_speed_mps = 14

    [columns]               # tusk column -> where it comes from
    Fz_n = { column = "Fz_lbf", unit = "lbf", sign = -1 }
    Tx_nm = { topic = "/balance/wrench", field = "wrench.torque.x", unit = "lbf in" }
    u_la_deg = { topic = "actuator_outputs", instance = 1, field = "output[4]",
                 unit = "pwm", pwm = [1000, 2000, -25, 25], method = "zoh" }
    air_density_kgm3 = { value = 1.2 }

A channel's value in tusk's unit is ``sign * (factor * x + offset)`` with (factor, offset) of its
``unit`` (:mod:`tusk.interop.units`; no ``unit`` means the source is in tusk's unit already);
``unit = "pwm"`` maps the pulse width linearly through ``pwm = [us_a, us_b, deg_a, deg_b]``. An
axis flip into tusk's body frame (FRD) is a channel that names the other axis's field, with
``sign = -1`` where the axes point opposite ways (from ROS's FLU: y and z).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ImportMapError
from ..runs import ROLES, TIME
from .resample import METHODS
from .units import UNITS, conversion

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

FORMATS = ("csv", "parquet", "ros1", "ros2", "mcap", "ulog")
STAMPS = ("header", "receive")
PWM = "pwm"

_SECTIONS = {"source", "resample", "run", "runs", "columns"}
_SOURCE_KEYS = {"format", "time_column", "time_unit", "stamp"}
_RESAMPLE_KEYS = {"rate_hz", "clock", "method", "max_gap_s"}
_CHANNEL_KEYS = {"column", "topic", "field", "instance", "unit", "sign", "pwm", "method", "value"}


@dataclass(frozen=True)
class Channel:
    """One tusk column of the imported run and where it comes from.

    Attributes
    ----------
    name : the tusk column, e.g. ``"Fz_n"``.
    column : the source table's column (CSV, Parquet), or None.
    topic, field, instance : the source message stream, the field path in its messages
        (``"wrench.force.z"``, ``"output[3]"``) and the ULog multi-instance id.
    unit : the source unit (None: tusk's already), ``"pwm"`` for a pulse width.
    factor, offset : the conversion of ``unit`` (value = sign * (factor * x + offset)).
    sign : +1 or -1.
    pwm : (us_a, us_b, deg_a, deg_b) of a PWM channel.
    method : how it is resampled onto the run's clock.
    value : a constant instead of a source.
    """

    name: str
    column: str | None = None
    topic: str | None = None
    field: str | None = None
    instance: int = 0
    unit: str | None = None
    factor: float = 1.0
    offset: float = 0.0
    sign: float = 1.0
    pwm: tuple[float, float, float, float] | None = None
    method: str = "linear"
    value: float | None = None

    @property
    def source(self) -> str:
        """Where it comes from, in words (for reports and errors)."""
        if self.value is not None:
            return f"constant {self.value:g}"
        if self.column is not None:
            return f"column '{self.column}'"
        inst = f" instance {self.instance}" if self.instance else ""
        return f"topic '{self.topic}'{inst} field '{self.field}'"

    def convert(self, x: np.ndarray) -> np.ndarray:
        """Source values -> values in the tusk column's unit."""
        x = np.asarray(x, dtype=float)
        if self.pwm is not None:
            us_a, us_b, deg_a, deg_b = self.pwm
            y = deg_a + (x - us_a) * ((deg_b - deg_a) / (us_b - us_a))
        else:
            y = self.factor * x + self.offset if (self.factor, self.offset) != (1.0, 0.0) else x
        return self.sign * y if self.sign != 1.0 else y


@dataclass(frozen=True)
class ImportMap:
    """A validated import map (see the module docstring for the file form)."""

    channels: tuple[Channel, ...]
    format: str | None = None
    time_column: str = TIME
    time_factor: float = 1.0
    stamp: str = "header"
    rate_hz: float | None = None
    clock: str | None = None
    max_gap_s: float | None = None
    run: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    path: Path | None = None

    def meta_for(self, stem: str) -> dict:
        """Run metadata for the file of stem ``stem``: ``[run]`` then ``[runs.<stem>]``."""
        return {**self.run, **self.runs.get(stem, {})}

    def channel(self, name: str) -> Channel:
        return next(c for c in self.channels if c.name == name)


def _fail(path, key, problem, fix=None):
    raise ImportMapError(path, key, problem, fix=fix)


def _unknown_keys(path, where: str, table: Mapping, allowed: set) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        _fail(
            path,
            f"{where}.{extra[0]}" if where else extra[0],
            "unknown key",
            fix=f"allowed here: {', '.join(sorted(allowed))}",
        )


def _number(path, key, value, *, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(path, key, f"expected a number, got {value!r}")
    if not np.isfinite(value) or (positive and value <= 0):
        _fail(path, key, f"expected a {'positive ' if positive else ''}finite number, got {value}")
    return float(value)


def _method(path, key, value) -> str:
    if value not in METHODS:
        _fail(path, key, f"unknown resampling method {value!r}", fix=f"use one of {METHODS}")
    return value


def _channel(path, name: str, spec, default_method: str) -> Channel:
    key = f"columns.{name}"
    if isinstance(spec, str):  # shorthand: Fz_n = "Fz" (a table column in tusk's unit)
        spec = {"column": spec}
    if not isinstance(spec, Mapping):
        _fail(path, key, 'expected a table such as { column = "...", unit = "..." }')
    _unknown_keys(path, key, spec, _CHANNEL_KEYS)
    if name == TIME:
        _fail(path, key, "t_s is the run's clock", fix="name the time in [source] time_column")
    kinds = [k for k in ("column", "topic", "value") if k in spec]
    if len(kinds) != 1:
        _fail(path, key, "needs exactly one of column, topic (with field) or value")
    if "topic" in spec and "field" not in spec:
        _fail(path, f"{key}.field", "a topic channel needs the field to read")
    if "field" in spec and "topic" not in spec:
        _fail(path, f"{key}.topic", "a field needs its topic")
    for text_key in ("column", "topic", "field"):
        if text_key in spec and not (isinstance(spec[text_key], str) and spec[text_key]):
            _fail(
                path, f"{key}.{text_key}", f"expected a non-empty string, got {spec[text_key]!r}"
            )
    unit = spec.get("unit")
    factor, offset, pwm = 1.0, 0.0, None
    if unit == PWM:
        raw = spec.get("pwm")
        if not (isinstance(raw, list) and len(raw) == 4):
            _fail(
                path,
                f"{key}.pwm",
                "a PWM channel needs pwm = [us_a, us_b, deg_a, deg_b]",
                fix="e.g. pwm = [1000, 2000, -25, 25]: 1000 us is -25 deg, 2000 us is +25 deg",
            )
        pwm = tuple(_number(path, f"{key}.pwm", v) for v in raw)
        if pwm[0] == pwm[1]:
            _fail(path, f"{key}.pwm", "the two pulse widths must differ")
        if not name.endswith("_deg"):
            _fail(path, f"{key}.unit", "PWM maps to degrees; the column must end in _deg")
    elif unit is not None:
        if not isinstance(unit, str):
            _fail(path, f"{key}.unit", f"expected a unit name, got {unit!r}")
        conv = conversion(unit, name)
        if isinstance(conv, str):
            _fail(path, f"{key}.unit", conv)
        factor, offset = conv
        if "pwm" in spec:
            _fail(path, f"{key}.pwm", 'pwm = [...] goes with unit = "pwm"')
    sign = spec.get("sign", 1)
    if sign not in (1, -1) or isinstance(sign, bool):
        _fail(path, f"{key}.sign", f"sign is 1 or -1, got {sign!r}")
    instance = spec.get("instance", 0)
    if not isinstance(instance, int) or isinstance(instance, bool) or instance < 0:
        _fail(path, f"{key}.instance", f"expected an instance number >= 0, got {instance!r}")
    value = spec.get("value")
    return Channel(
        name=name,
        column=spec.get("column"),
        topic=spec.get("topic"),
        field=spec.get("field"),
        instance=instance,
        unit=unit,
        factor=factor,
        offset=offset,
        sign=float(sign),
        pwm=pwm,
        method=_method(path, f"{key}.method", spec.get("method", default_method)),
        value=None if value is None else _number(path, f"{key}.value", value),
    )


def _meta(path, key: str, table) -> dict:
    if not isinstance(table, Mapping):
        _fail(path, key, "expected a table of metadata")
    role = table.get("role")
    if role is not None and role not in ROLES:
        _fail(path, f"{key}.role", f"unknown role {role!r}", fix=f"use one of {', '.join(ROLES)}")
    if "tunnel_speed_mps" in table:
        _number(path, f"{key}.tunnel_speed_mps", table["tunnel_speed_mps"])
    return dict(table)


def parse_map(table: Mapping, path: str | Path | None = None) -> ImportMap:
    """Validate a map given as a dict (what :func:`read_map` parses from TOML)."""
    path = None if path is None else Path(path)
    _unknown_keys(path, "", table, _SECTIONS)
    source = table.get("source", {})
    _unknown_keys(path, "source", source, _SOURCE_KEYS)
    fmt = source.get("format")
    if fmt is not None and fmt not in FORMATS:
        _fail(path, "source.format", f"unknown format {fmt!r}", fix=f"use one of {FORMATS}")
    time_unit = source.get("time_unit", "s")
    if UNITS.get(time_unit) is None or UNITS[time_unit].quantity != "time":
        _fail(
            path, "source.time_unit", f"{time_unit!r} is not a unit of time", fix="s, ms, us, ns"
        )
    stamp = source.get("stamp", "header")
    if stamp not in STAMPS:
        _fail(path, "source.stamp", f"unknown stamp {stamp!r}", fix=f"use one of {STAMPS}")
    resample = table.get("resample", {})
    _unknown_keys(path, "resample", resample, _RESAMPLE_KEYS)
    method = _method(path, "resample.method", resample.get("method", "linear"))
    rate = resample.get("rate_hz")
    rate = None if rate is None else _number(path, "resample.rate_hz", rate, positive=True)
    gap = resample.get("max_gap_s")
    gap = None if gap is None else _number(path, "resample.max_gap_s", gap, positive=True)
    clock = resample.get("clock")
    if rate is not None and clock is not None:
        _fail(path, "resample.clock", "give rate_hz or clock, not both")
    columns = table.get("columns")
    if not isinstance(columns, Mapping) or not columns:
        _fail(
            path,
            "columns",
            "the map names no columns",
            fix="add [columns] with one entry per tusk column",
        )
    channels = tuple(_channel(path, name, spec, method) for name, spec in columns.items())
    if clock is not None and clock not in columns:
        _fail(
            path,
            "resample.clock",
            f"{clock!r} is not a mapped column",
            fix="name a key of [columns]",
        )
    if clock is not None and any(c.name == clock and c.value is not None for c in channels):
        _fail(path, "resample.clock", f"{clock!r} is a constant; a clock needs samples")
    runs = table.get("runs", {})
    if not isinstance(runs, Mapping):
        _fail(path, "runs", "expected tables [runs.<file stem>]")
    return ImportMap(
        channels=channels,
        format=fmt,
        time_column=source.get("time_column", TIME),
        time_factor=UNITS[time_unit].factor,
        stamp=stamp,
        rate_hz=rate,
        clock=clock,
        max_gap_s=gap,
        run=_meta(path, "run", table.get("run", {})),
        runs={stem: _meta(path, f"runs.{stem}", meta) for stem, meta in runs.items()},
        path=path,
    )


def read_map(path: str | Path) -> ImportMap:
    """Read and validate an import map file (TOML)."""
    path = Path(path)
    if not path.is_file():
        raise ImportMapError(path, "(file)", "map file not found")
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ImportMapError(path, "(file)", f"not valid TOML: {exc}") from exc
    return parse_map(table, path)

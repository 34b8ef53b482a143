"""Units of imported channels: what a map may name and how each converts to tusk's.

Every tusk column carries its unit in its name (``_pa``, ``_deg``, ``_n``, ...); a map names the
unit of the source channel, and the value in tusk's unit is ``factor * x + offset``. A source
unit converts only to a tusk column of the same quantity (a pressure to ``_pa``, a moment to
``_nm``), so a map that sends ``lbf`` into ``Tx_nm`` is an error, not a silent 1.36 factor.

PWM is not in this table: a servo's pulse width maps to degrees through its own linear map
(``pwm = [us_at_a, us_at_b, deg_at_a, deg_at_b]`` in the map), see :mod:`tusk.interop.mapping`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..runs import KNOWN_COLUMNS

_INCH_M = 0.0254
_FOOT_M = 0.3048
_LBF_N = 4.4482216152605  # pound-force, exact by definition (0.45359237 kg * 9.80665 m/s^2)
_G_MPS2 = 9.80665


@dataclass(frozen=True)
class Unit:
    """One unit: the quantity it measures and its affine map to tusk's unit of that quantity.

    value_in_tusk_unit = factor * value + offset
    """

    quantity: str
    factor: float
    offset: float = 0.0


# tusk's unit of each quantity (factor 1) and the names a map may use for them.
UNITS: dict[str, Unit] = {
    # time
    "s": Unit("time", 1.0),
    "ms": Unit("time", 1e-3),
    "us": Unit("time", 1e-6),
    "ns": Unit("time", 1e-9),
    # pressure (tusk: Pa)
    "Pa": Unit("pressure", 1.0),
    "hPa": Unit("pressure", 100.0),
    "mbar": Unit("pressure", 100.0),
    "kPa": Unit("pressure", 1e3),
    "bar": Unit("pressure", 1e5),
    "psi": Unit("pressure", _LBF_N / _INCH_M**2),
    "Torr": Unit("pressure", 101325.0 / 760.0),
    "mmHg": Unit("pressure", 133.322387415),
    "inH2O": Unit("pressure", 249.08891),  # conventional inch of water at 4 degC
    "mmH2O": Unit("pressure", 9.80665),
    # force (tusk: N)
    "N": Unit("force", 1.0),
    "kN": Unit("force", 1e3),
    "lbf": Unit("force", _LBF_N),
    "kgf": Unit("force", _G_MPS2),
    "ozf": Unit("force", _LBF_N / 16.0),
    # moment (tusk: N m)
    "N m": Unit("moment", 1.0),
    "N mm": Unit("moment", 1e-3),
    "lbf ft": Unit("moment", _LBF_N * _FOOT_M),
    "lbf in": Unit("moment", _LBF_N * _INCH_M),
    "ozf in": Unit("moment", _LBF_N / 16.0 * _INCH_M),
    # angle (tusk: deg)
    "deg": Unit("angle", 1.0),
    "rad": Unit("angle", 180.0 / math.pi),
    # angular rate and acceleration (tusk: deg/s, deg/s^2)
    "deg/s": Unit("angular rate", 1.0),
    "rad/s": Unit("angular rate", 180.0 / math.pi),
    "deg/s^2": Unit("angular acceleration", 1.0),
    "rad/s^2": Unit("angular acceleration", 180.0 / math.pi),
    # speed (tusk: m/s)
    "m/s": Unit("speed", 1.0),
    "km/h": Unit("speed", 1.0 / 3.6),
    "kt": Unit("speed", 1852.0 / 3600.0),
    "mph": Unit("speed", 1609.344 / 3600.0),
    "ft/s": Unit("speed", _FOOT_M),
    # acceleration (tusk: m/s^2)
    "m/s^2": Unit("acceleration", 1.0),
    "g": Unit("acceleration", _G_MPS2),
    # length (tusk: m)
    "m": Unit("length", 1.0),
    "mm": Unit("length", 1e-3),
    "in": Unit("length", _INCH_M),
    "ft": Unit("length", _FOOT_M),
    # density (tusk: kg/m^3)
    "kg/m^3": Unit("density", 1.0),
    "slug/ft^3": Unit("density", 515.378818),
    # temperature (tusk: degC)
    "degC": Unit("temperature", 1.0),
    "K": Unit("temperature", 1.0, -273.15),
    "degF": Unit("temperature", 5.0 / 9.0, -32.0 * 5.0 / 9.0),
    # frequency and the rest
    "Hz": Unit("frequency", 1.0),
    "rpm": Unit("rotation speed", 1.0),
    "1": Unit("dimensionless", 1.0),
}

# tusk column suffix -> tusk unit (after KNOWN_COLUMNS, which names the units of known columns).
SUFFIX_UNITS: dict[str, str] = {
    "s": "s",
    "pa": "Pa",
    "n": "N",
    "nm": "N m",
    "deg": "deg",
    "dps": "deg/s",
    "dps2": "deg/s^2",
    "mps": "m/s",
    "mps2": "m/s^2",
    "m": "m",
    "kgm3": "kg/m^3",
    "c": "degC",
    "hz": "Hz",
    "rpm": "rpm",
}
_KNOWN_UNIT_NAMES = {"kg/m^3": "kg/m^3", "degC": "degC"}


def tusk_unit(column: str) -> str | None:
    """The unit of tusk column ``column`` (from the known columns, else its suffix), or None
    when the name has no unit suffix tusk knows (then only unit-less sources map into it)."""
    if column in KNOWN_COLUMNS:
        unit = KNOWN_COLUMNS[column][0]
        return _KNOWN_UNIT_NAMES.get(unit, unit)
    suffix = column.rpartition("_")[2].lower() if "_" in column else ""
    return SUFFIX_UNITS.get(suffix)


def conversion(source_unit: str, column: str) -> tuple[float, float] | str:
    """(factor, offset) from ``source_unit`` to the unit of ``column``, or the reason why not."""
    unit = UNITS.get(source_unit)
    if unit is None:
        return f"unknown unit {source_unit!r}; known: {', '.join(UNITS)}"
    target = tusk_unit(column)
    if target is None:
        if unit.quantity == "dimensionless":
            return (1.0, 0.0)
        return (
            f"column '{column}' has no unit suffix tusk knows, so a {unit.quantity} cannot "
            f"go into it; name it with a suffix ({', '.join('_' + s for s in SUFFIX_UNITS)})"
        )
    want = UNITS[target]
    if want.quantity != unit.quantity:
        return (
            f"unit {source_unit!r} is a {unit.quantity}, column '{column}' holds a "
            f"{want.quantity} in {target}"
        )
    return (unit.factor, unit.offset)

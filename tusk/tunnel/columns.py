"""Output columns of the virtual tunnel, in order, and where the physics writes each group."""

from __future__ import annotations

from .. import runs

APPLIED = runs.APPLIED
TRUE_WRENCH = tuple(f"true_{c}" for c in runs.WRENCH)
TRUE_PROBE_FLOW = tuple(
    f"true_probe{p}_{q}" for p in (0, 1) for q in ("speed_mps", "alpha_deg", "beta_deg")
)
LOGGED = (runs.AIR_TEMP, "motor_rpm")
COLUMNS = (
    runs.TIME,
    *runs.PROBE_PORTS,
    *runs.TAPS,
    *runs.CONTROLS,
    *runs.WRENCH,
    runs.TUNNEL_SPEED,
    *runs.RIG_ATTITUDE,
    *runs.GUST,
    runs.DENSITY,
    *LOGGED,
    *APPLIED,
    *TRUE_WRENCH,
    *TRUE_PROBE_FLOW,
)
# positions in COLUMNS of each group the physics writes
SLOTS = {
    "t": 0,
    "pressures": slice(1, 18),
    "controls": slice(18, 22),
    "wrench": slice(22, 28),
    "speed": 28,
    "slow": slice(29, 33),
    "density": 33,
    "temp": 34,
    "rpm": 35,
    "applied": slice(36, 40),
    "true_wrench": slice(40, 46),
    "probe_flow": slice(46, 52),
}

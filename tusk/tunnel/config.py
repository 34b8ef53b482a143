"""Effect switches and parameters of the virtual tunnel: :class:`TunnelConfig` and presets.

The config is a set of sections (dataclasses), one per effect or component. Every key is
addressable by a dotted name (``actuator_dynamics.lag_s``); a JSON file or mapping may give any
subset of them over a preset (``{"preset": "clean", "drift": {"enabled": true}}``). Unknown keys
and bad values raise :class:`~tusk.errors.ConfigError` naming the dotted key.

Physical effects (stall, unsteady lift, the gust vane, probe upwash, balance bandwidth, noise)
have switches for experiments; the *undeclared-effect families* that ``tusk diagnose`` looks for
each have ``enabled`` and a ``strength`` multiplier (see :data:`EFFECT_FAMILIES`).

Presets: ``paper`` (realistic: UMN servos and tubing lag on, the diagnosis-only families off),
``clean`` (every undeclared family off, noise on) and ``ideal`` (clean, and no noise, no
quantization, no turbulence).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..effects import EFFECT_FAMILIES as FAMILY_NAMES
from ..effects import config_section
from ..errors import ConfigError
from . import params as P


def _positive(lo: float = 0.0, hi: float = math.inf, *, strict: bool = False) -> dict:
    return {"lo": lo, "hi": hi, "strict": strict}


@dataclass(frozen=True)
class Sim:
    """Numerics. ``physics_dt_s``: largest internal step [s]; the output period is cut into
    equal steps no longer than it."""

    physics_dt_s: float = field(default=0.0025, metadata=_positive(1e-4, 0.01, strict=True))


@dataclass(frozen=True)
class Air:
    """Air state: temperature [degC] wandering by ``temp_wander_c`` (rms) over ``temp_time_s``."""

    temp_c: float = field(default=P.AIR_TEMP_C, metadata=_positive(-30.0, 60.0))
    static_pa: float = field(default=P.STATIC_PA, metadata=_positive(5e4, 1.2e5))
    temp_wander_c: float = field(default=0.4, metadata=_positive(0.0, 10.0))
    temp_time_s: float = field(default=30.0, metadata=_positive(1.0, 1e4))


@dataclass(frozen=True)
class Freestream:
    """Tunnel turbulence: uniform velocity fluctuation, intensity (fraction of V), time scale."""

    turbulence: bool = True
    intensity: float = field(default=0.003, metadata=_positive(0.0, 0.2))
    time_s: float = field(default=0.05, metadata=_positive(1e-3, 10.0, strict=True))


@dataclass(frozen=True)
class Airframe:
    """Aerodynamic effects: stall, Wagner/Kussner lag, fading control power, surface drag."""

    stall: bool = True
    unsteady: bool = True
    fading: bool = True
    fading_scale_deg: float = field(
        default=P.FADING_SCALE_DEG, metadata=_positive(5.0, 1e3, strict=True)
    )
    surface_drag: bool = True


@dataclass(frozen=True)
class Gust:
    """The gust vane and its field (see :mod:`tusk.tunnel.gust`)."""

    enabled: bool = True
    bound_vortex: bool = True
    shed_vortices: bool = True
    shedding: bool = True
    wake: bool = True
    strouhal: float = field(default=0.15, metadata=_positive(0.01, 1.0, strict=True))
    shedding_onset_deg: float = field(default=25.0, metadata=_positive(5.0, 85.0))
    shedding_strength: float = field(default=1.0, metadata=_positive(0.0, 10.0))
    shedding_convection: float = field(default=0.85, metadata=_positive(0.1, 1.5, strict=True))
    strouhal_jitter: float = field(default=0.03, metadata=_positive(0.0, 0.5))
    strouhal_wander_s: float = field(default=0.5, metadata=_positive(0.01, 100.0, strict=True))
    core_radius_m: float = field(default=0.04, metadata=_positive(1e-3, 0.5, strict=True))
    core_growth_m2s: float = field(default=0.001, metadata=_positive(0.0, 1.0))
    release_spacing_m: float = field(default=0.05, metadata=_positive(1e-3, 1.0, strict=True))
    release_max_spacing_m: float = field(default=0.25, metadata=_positive(1e-3, 5.0, strict=True))
    release_min_circulation: float = field(default=0.01, metadata=_positive(0.0, 10.0))
    wake_strength: float = field(default=1.0, metadata=_positive(0.0, 5.0))


@dataclass(frozen=True)
class Probes:
    """Five-hole probe model: sphere law constants, upwash at the booms, port asymmetry."""

    k: float = field(default=P.PROBE_K, metadata=_positive(0.5, 4.0, strict=True))
    cone_deg: float = field(default=P.PROBE_CONE_DEG, metadata=_positive(5.0, 60.0, strict=True))
    upwash: bool = True
    upwash_fraction: float = field(default=P.UPWASH_FRACTION, metadata=_positive(0.0, 1.0))
    asymmetry: bool = True


@dataclass(frozen=True)
class Sensors:
    """Pressure sensors (probe ports and taps): white and coloured noise, quantization."""

    noise: bool = True
    noise_pa: float = field(default=0.6, metadata=_positive(0.0, 100.0))
    colored_noise_pa: float = field(default=0.3, metadata=_positive(0.0, 100.0))
    colored_time_s: float = field(default=0.05, metadata=_positive(1e-3, 100.0, strict=True))
    quantization: bool = True
    lsb_pa: float = field(default=P.PRESSURE_LSB_PA, metadata=_positive(1e-6, 100.0, strict=True))


@dataclass(frozen=True)
class Balance:
    """Six-axis balance: noise per channel [N, N m], sting mode (bandwidth), sample rate."""

    noise: bool = True
    noise_std: tuple = P.BALANCE_NOISE
    colored_share: float = field(default=0.5, metadata=_positive(0.0, 1.0))
    colored_time_s: float = field(default=0.05, metadata=_positive(1e-3, 100.0, strict=True))
    bandwidth: bool = True
    mode_hz: float = field(default=P.BALANCE_MODE_HZ, metadata=_positive(1.0, 1e4, strict=True))
    damping: float = field(default=P.BALANCE_DAMPING, metadata=_positive(0.05, 5.0, strict=True))
    sample_rate_hz: float = field(
        default=P.BALANCE_SAMPLE_HZ, metadata=_positive(1.0, 1e5, strict=True)
    )


@dataclass(frozen=True)
class Servo:
    """Servo position limit [deg] (always applied; the dynamics are ``actuator_dynamics``)."""

    limit_deg: float = field(default=P.SERVO_LIMIT_DEG, metadata=_positive(1.0, 90.0, strict=True))


# ------------------------------------------------------------------ undeclared-effect families
@dataclass(frozen=True)
class ActuatorDynamics:
    """Servo delay, lag, rate limit, deadband and backlash; ``strength`` scales the delay, lag,
    deadband and backlash and divides the rate limit."""

    enabled: bool = True
    strength: float = field(default=1.0, metadata=_positive(0.0, 20.0))
    delay_s: float = field(default=P.SERVO_DELAY_S, metadata=_positive(0.0, 1.0))
    lag_s: float = field(default=P.SERVO_LAG_S, metadata=_positive(0.0, 2.0))
    rate_dps: float = field(default=P.SERVO_RATE_DPS, metadata=_positive(1.0, 1e5, strict=True))
    deadband_deg: float = field(default=P.SERVO_DEADBAND_DEG, metadata=_positive(0.0, 10.0))
    backlash_deg: float = field(default=P.SERVO_BACKLASH_DEG, metadata=_positive(0.0, 10.0))


@dataclass(frozen=True)
class SensorDynamics:
    """Pneumatic tubing: first-order lag per port and tap plus an acoustic delay; ``strength``
    scales every time constant and the delay."""

    enabled: bool = True
    strength: float = field(default=1.0, metadata=_positive(0.0, 50.0))
    probe_tau_s: tuple = P.PROBE_TAU_S[0] + P.PROBE_TAU_S[1]
    tap_tau_s: tuple = P.TAP_TAU_S
    delay_s: float = field(default=P.TUBING_DELAY_S, metadata=_positive(0.0, 0.5))


@dataclass(frozen=True)
class MeasurementDelay:
    """The balance stream lags the sensor and command streams by ``strength * delay_s``."""

    enabled: bool = False
    strength: float = field(default=1.0, metadata=_positive(0.0, 20.0))
    delay_s: float = field(default=0.03, metadata=_positive(0.0, 1.0))


@dataclass(frozen=True)
class ControlNonlinearity:
    """Control power that depends on the deflection beyond the physical fading.

    Each surface's effective deflection ``d`` (command signs, deg) becomes
    ``d + s (square d^2 + abs_square |d| d) / ref_deg`` and the elevator's
    ``d_el (1 + s cross_el_flaperon (d_la - d_ra) / ref_deg)``, with ``s = strength``.
    """

    enabled: bool = False
    strength: float = field(default=1.0, metadata=_positive(0.0, 20.0))
    square: float = field(default=0.25, metadata=_positive(-5.0, 5.0))
    abs_square: float = field(default=0.0, metadata=_positive(-5.0, 5.0))
    cross_el_flaperon: float = field(default=0.2, metadata=_positive(-5.0, 5.0))
    ref_deg: float = field(default=20.0, metadata=_positive(1.0, 90.0, strict=True))


@dataclass(frozen=True)
class UnusedChannel:
    """Logged channels that load the balance: a running motor (``motor_rpm``: thrust along +x
    below the reference, reaction torque about x) and a temperature-dependent balance zero
    (``air_temp_c``). The channels are always logged; ``enabled`` makes them load the balance."""

    enabled: bool = False
    strength: float = field(default=1.0, metadata=_positive(0.0, 20.0))
    motor: bool = True
    temperature: bool = True
    thrust_n_per_krpm2: float = field(default=0.10, metadata=_positive(0.0, 10.0))
    torque_nm_per_krpm2: float = field(default=0.002, metadata=_positive(0.0, 1.0))
    thrust_line_z_m: float = field(default=0.03, metadata=_positive(-0.5, 0.5))
    temp_zero_per_c: tuple = (0.03, 0.02, 0.08, 0.004, 0.006, 0.003)
    rpm_max: float = field(default=9000.0, metadata=_positive(0.0, 5e4))
    rpm_hold_s: float = field(default=3.0, metadata=_positive(0.05, 1e3, strict=True))


@dataclass(frozen=True)
class Periodic:
    """A narrow-band load on the balance that no sensor sees (rig vibration): amplitude per
    channel [N, N m] times ``strength`` at ``frequency_hz`` with a phase that wanders within
    ``bandwidth_hz``."""

    enabled: bool = False
    strength: float = field(default=1.0, metadata=_positive(0.0, 20.0))
    frequency_hz: float = field(default=6.3, metadata=_positive(0.01, 1e3, strict=True))
    amplitude: tuple = (0.05, 0.03, 0.25, 0.02, 0.03, 0.01)
    bandwidth_hz: float = field(default=0.05, metadata=_positive(0.0, 100.0))


@dataclass(frozen=True)
class Drift:
    """Slow balance tare drift: per run, a linear drift of random sign with rms rate
    ``rate_per_min`` per channel [N/min, N m/min] times ``strength``."""

    enabled: bool = False
    strength: float = field(default=1.0, metadata=_positive(0.0, 50.0))
    rate_per_min: tuple = (0.2, 0.1, 0.3, 0.02, 0.03, 0.01)


SECTIONS: dict[str, type] = {
    "sim": Sim,
    "air": Air,
    "freestream": Freestream,
    "airframe": Airframe,
    "gust": Gust,
    "probes": Probes,
    "sensors": Sensors,
    "balance": Balance,
    "servo": Servo,
    "actuator_dynamics": ActuatorDynamics,
    "sensor_dynamics": SensorDynamics,
    "measurement_delay": MeasurementDelay,
    "control_nonlinearity": ControlNonlinearity,
    "unused_channel": UnusedChannel,
    "periodic": Periodic,
    "drift": Drift,
}

# Family names used by `tusk diagnose` -> config section (tusk.effects names them once).
EFFECT_FAMILIES: dict[str, str] = {f: config_section(f) for f in FAMILY_NAMES}

_TUPLE_LENGTHS = {
    "balance.noise_std": 6,
    "sensor_dynamics.probe_tau_s": 10,
    "sensor_dynamics.tap_tau_s": 7,
    "unused_channel.temp_zero_per_c": 6,
    "periodic.amplitude": 6,
    "drift.rate_per_min": 6,
}

_CLEAN = {f"{s}.enabled": False for s in EFFECT_FAMILIES.values()}
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "clean": dict(_CLEAN),
    "ideal": {
        **_CLEAN,
        "sensors.noise": False,
        "sensors.quantization": False,
        "balance.noise": False,
        "freestream.turbulence": False,
    },
}


def _coerce(key: str, value: Any, default: Any, meta) -> Any:
    """Check one value against its default's type and the field's range."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if isinstance(default, tuple):
        length = _TUPLE_LENGTHS[key]
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise ConfigError(key, f"expected a list of {length} numbers, got {value!r}")
        items = tuple(_coerce(f"{key}[{i}]", v, 0.0, {}) for i, v in enumerate(value))
        if any(v < 0 for v in items):
            raise ConfigError(key, f"values must be >= 0, got {list(items)}")
        return items
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value!r}")
    lo, hi, strict = meta.get("lo", -math.inf), meta.get("hi", math.inf), meta.get("strict", False)
    if value < lo or value > hi or (strict and value == lo):
        low = f"> {lo:g}" if strict else f">= {lo:g}"
        raise ConfigError(key, f"{value:g} is out of range (must be {low} and <= {hi:g})")
    return value


@dataclass(frozen=True)
class TunnelConfig:
    """Every effect switch and parameter of the tunnel, one attribute per section.

    Build with :meth:`preset`, :meth:`from_dict` or :meth:`from_file`; change with
    :meth:`updated` (dotted keys) or :meth:`with_effect`; serialize with :meth:`to_dict`.
    """

    sim: Sim = Sim()
    air: Air = Air()
    freestream: Freestream = Freestream()
    airframe: Airframe = Airframe()
    gust: Gust = Gust()
    probes: Probes = Probes()
    sensors: Sensors = Sensors()
    balance: Balance = Balance()
    servo: Servo = Servo()
    actuator_dynamics: ActuatorDynamics = ActuatorDynamics()
    sensor_dynamics: SensorDynamics = SensorDynamics()
    measurement_delay: MeasurementDelay = MeasurementDelay()
    control_nonlinearity: ControlNonlinearity = ControlNonlinearity()
    unused_channel: UnusedChannel = UnusedChannel()
    periodic: Periodic = Periodic()
    drift: Drift = Drift()
    name: str = "paper"

    @classmethod
    def preset(cls, name: str = "paper") -> TunnelConfig:
        """A named preset: ``paper``, ``clean`` or ``ideal``."""
        if name not in PRESETS:
            raise ConfigError(
                "preset", f"unknown preset {name!r}; presets are {', '.join(PRESETS)}"
            )
        return cls().updated(PRESETS[name], name=name)

    @classmethod
    def from_dict(cls, data: dict) -> TunnelConfig:
        """Overlay a nested mapping (optionally with ``"preset"``) on its preset (``paper``)."""
        if not isinstance(data, dict):
            raise ConfigError("<root>", f"expected a JSON object, got {type(data).__name__}")
        data = dict(data)
        base = data.pop("preset", "paper")
        if not isinstance(base, str):
            raise ConfigError("preset", f"expected a preset name, got {base!r}")
        flat: dict[str, Any] = {}
        for section, values in data.items():
            if section == "name":
                continue
            if section not in SECTIONS:
                raise ConfigError(section, f"unknown section; sections are {', '.join(SECTIONS)}")
            if not isinstance(values, dict):
                raise ConfigError(section, f"expected an object of settings, got {values!r}")
            flat.update({f"{section}.{k}": v for k, v in values.items()})
        return cls.preset(base).updated(flat, name=str(data.get("name", base)))

    @classmethod
    def from_file(cls, path: str | Path) -> TunnelConfig:
        """Read a JSON config file (see :meth:`from_dict`)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(str(path), "config file not found") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(str(path), f"invalid JSON at line {exc.lineno}: {exc.msg}") from exc
        return cls.from_dict(data)

    @classmethod
    def coerce(cls, config: TunnelConfig | dict | str | Path | None) -> TunnelConfig:
        """Accept a config, a mapping, a preset name, a JSON path, or None (``paper``)."""
        if config is None:
            return cls.preset("paper")
        if isinstance(config, TunnelConfig):
            return config
        if isinstance(config, dict):
            return cls.from_dict(config)
        if isinstance(config, str) and config in PRESETS:
            return cls.preset(config)
        return cls.from_file(config)

    def updated(self, changes: dict[str, Any], *, name: str | None = None) -> TunnelConfig:
        """A copy with dotted keys changed, e.g. ``{"drift.enabled": True}``; values checked."""
        sections = {s: getattr(self, s) for s in SECTIONS}
        for key, value in changes.items():
            section, _, item = key.partition(".")
            if section not in SECTIONS:
                raise ConfigError(
                    key, f"unknown section '{section}'; sections are {', '.join(SECTIONS)}"
                )
            fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
            if item not in fields:
                raise ConfigError(key, f"unknown key; {section} has {', '.join(fields)}")
            default = getattr(SECTIONS[section](), item)
            checked = _coerce(key, value, default, fields[item].metadata)
            sections[section] = dataclasses.replace(sections[section], **{item: checked})
        return dataclasses.replace(self, **sections, name=name or self.name)

    def with_effect(self, family: str, strength: float = 1.0, **params: Any) -> TunnelConfig:
        """A copy with one undeclared-effect family on, e.g. ``with_effect("drift", 2.0)``."""
        section = EFFECT_FAMILIES.get(family, family)
        if section not in EFFECT_FAMILIES.values():
            raise ConfigError(
                family, f"unknown effect family; families are {', '.join(EFFECT_FAMILIES)}"
            )
        changes = {f"{section}.enabled": True, f"{section}.strength": strength}
        changes.update({f"{section}.{k}": v for k, v in params.items()})
        return self.updated(changes)

    def to_dict(self) -> dict[str, Any]:
        """Every section and value as plain JSON types (``from_dict`` reads it back)."""
        out: dict[str, Any] = {
            "preset": self.name if self.name in PRESETS else "paper",
            "name": self.name,
        }
        for section in SECTIONS:
            values = dataclasses.asdict(getattr(self, section))
            out[section] = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
        return out

    def enabled_families(self) -> list[str]:
        """Names of the undeclared-effect families that are on."""
        return [f for f, s in EFFECT_FAMILIES.items() if getattr(self, s).enabled]

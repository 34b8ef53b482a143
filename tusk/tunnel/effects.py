"""The undeclared-effect families that load the balance or bend the control law.

Each family is switched by its config section (``enabled``, ``strength``); the channels it
uses (``motor_rpm``, ``air_temp_c``) are generated and logged whether or not it is on, so that
switching a family changes the wrench and nothing else.

- control nonlinearity: :func:`control_nonlinearity` on the effective deflections;
- unused channel: motor thrust and torque from ``motor_rpm``; a balance zero that follows
  ``air_temp_c`` since the tare at the start of the run;
- periodic: a narrow-band load (rig vibration) that no sensor sees;
- drift: a linear tare drift of random sign per run.
"""

from __future__ import annotations

import numpy as np

from .filters import FilterBank, ar1, first_order_lag

MOTOR_SPINUP_S = 0.2  # first-order spin-up of the motor to a new rpm setting
_TX = np.array([0.0, 0, 0, 1, 0, 0])  # reaction torque of the propeller, about x


def control_nonlinearity(deflection_deg: np.ndarray, cfg) -> np.ndarray:
    """Effective deflections (n, 4) with the configured nonlinearity (identity when off)."""
    if not cfg.enabled or cfg.strength == 0:
        return deflection_deg
    d = np.asarray(deflection_deg, dtype=float)
    s, ref = cfg.strength, cfg.ref_deg
    out = d + s * (cfg.square * d * d + cfg.abs_square * np.abs(d) * d) / ref
    out[:, 2] = out[:, 2] * (1.0 + s * cfg.cross_el_flaperon * (d[:, 0] - d[:, 1]) / ref)
    return out


class Environment:
    """Air temperature and motor rpm (always logged) and the loads and zeros they cause.

    Parameters
    ----------
    config : the :class:`~tusk.tunnel.config.TunnelConfig`; ``dt_out_s`` output period [s];
    ``n_sub`` physics steps per output sample; ``rngs`` mapping of named generators.
    """

    def __init__(self, config, dt_out_s: float, n_sub: int, rngs: dict) -> None:
        self.cfg = config
        self.dt_out = dt_out_s
        self.n_sub = n_sub
        self.rng = rngs
        air = config.air
        self.temp_filter = ar1(air.temp_time_s, dt_out_s, 1)
        self.spinup = FilterBank(*first_order_lag(MOTOR_SPINUP_S, dt_out_s), 1)
        # thrust along +x on a line below the reference (z > 0): Fx and a nose-up Ty
        self.motor_axes = np.array([1.0, 0, 0, 0, config.unused_channel.thrust_line_z_m, 0])
        self.reset()

    def reset(self) -> None:
        air = self.cfg.air
        start = float(self.rng["temperature"].standard_normal())  # unit-variance state
        self.temp_filter.z = np.array([[-self.temp_filter.a[0, 1] * start], [0.0]])
        self.temp_tare_c = air.temp_c + air.temp_wander_c * start  # balance tared at the start
        self.rpm_level = 0.0
        self.spinup.reset()
        self.phase = float(self.rng["periodic"].uniform(0, 2 * np.pi))
        rates = (
            self.rng["drift"].standard_normal(6) * np.asarray(self.cfg.drift.rate_per_min) / 60.0
        )
        self.drift_rate = rates * self.cfg.drift.strength

    def advance(self, out_index0: int, n: int) -> dict[str, np.ndarray]:
        """Logged channels at the next ``n`` output samples and the loads they cause.

        Returns ``air_temp_c`` (n,), ``motor_rpm`` (n,), ``load`` (n * n_sub, 6) applied to the
        balance [N, N m] and ``zero`` (n, 6) added to its reading.
        """
        cfg = self.cfg
        shaped = self.temp_filter.run(self.rng["temperature"].standard_normal((n, 1)))[:, 0]
        temp = cfg.air.temp_c + cfg.air.temp_wander_c * shaped
        rpm = self._rpm(n)
        zero, load = 0.0, 0.0  # scalars while no family loads the balance
        uc = cfg.unused_channel
        if uc.enabled and uc.temperature:
            zero = zero + uc.strength * np.outer(temp - self.temp_tare_c, uc.temp_zero_per_c)
        if uc.enabled and uc.motor:
            krpm2 = np.repeat((rpm / 1000.0) ** 2, self.n_sub)[:, None]
            thrust = uc.strength * uc.thrust_n_per_krpm2 * krpm2
            torque = uc.strength * uc.torque_nm_per_krpm2 * krpm2
            load = load + thrust * self.motor_axes - torque * _TX
        if cfg.drift.enabled:
            t_out = (out_index0 + 1 + np.arange(n)) * self.dt_out
            zero = zero + np.outer(t_out, self.drift_rate)
        if cfg.periodic.enabled:
            load = load + self._periodic(out_index0, n)
        return {"air_temp_c": temp, "motor_rpm": rpm, "load": load, "zero": zero}

    def _rpm(self, n: int) -> np.ndarray:
        """Motor setting: random levels held for ``rpm_hold_s`` on average, spun up by a lag."""
        uc = self.cfg.unused_channel
        change = self.rng["motor"].uniform(size=n) < self.dt_out / uc.rpm_hold_s
        levels = np.empty(n)
        level = self.rpm_level
        draws = self.rng["motor_levels"].uniform(size=(int(change.sum()), 2))
        j = 0
        for i in range(n):
            if change[i]:
                off, frac = draws[j]
                j += 1
                level = 0.0 if off < 0.2 else uc.rpm_max * (0.3 + 0.7 * frac)
            levels[i] = level
        self.rpm_level = level
        return self.spinup.run(levels[:, None])[:, 0]

    def _periodic(self, out_index0: int, n: int) -> np.ndarray:
        per = self.cfg.periodic
        m = n * self.n_sub
        dt = self.dt_out / self.n_sub
        wander = self.rng["periodic"].standard_normal(m) * (
            2 * np.pi * per.bandwidth_hz * np.sqrt(dt)
        )
        phase = np.cumsum(
            np.concatenate([[self.phase], 2 * np.pi * per.frequency_hz * dt + wander])
        )
        self.phase = float(phase[-1])
        return per.strength * np.outer(np.sin(phase[1:]), per.amplitude)

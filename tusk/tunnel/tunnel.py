"""The virtual wind tunnel: one physics implementation, advanced block by block.

:class:`VirtualTunnel` holds every state (servos, unsteady-lift filters, shed vortices,
tubing, balance, noise generators) and advances it over a block of output samples with
:meth:`~VirtualTunnel.advance`; the campaign generator calls it with whole runs, a closed loop
with :meth:`~VirtualTunnel.step` (a block of one sample). Each output period is cut into
``n_sub`` physics steps of at most ``sim.physics_dt_s``. Commands are held over the period; rig
and vane inputs ramp linearly from the previous sample's value, so a stage speed is defined.

Sample ``k`` (time ``k / sample_rate_hz`` after :meth:`reset`, the first at one period) holds the
command that was active during the period that ends at it and every measurement at that instant.
"""

from __future__ import annotations

import math

import numpy as np

from ..atmosphere import air_density_kgm3
from ..errors import ConfigError, DimensionError
from . import params as P
from .airframe import Airframe, StripFlow, fade, separation
from .balance import BalanceModel
from .columns import COLUMNS, SLOTS
from .config import TunnelConfig
from .effects import Environment, control_nonlinearity
from .filters import FilterBank, History, ar1, first_order_lag
from .gust import GustVane
from .probes import ProbeModel, TapModel
from .servo import ServoParams, Servos

STREAMS = (
    "sensor_white",
    "sensor_colored",
    "balance_white",
    "balance_colored",
    "turbulence",
    "strouhal",
    "temperature",
    "motor",
    "motor_levels",
    "periodic",
    "drift",
)
# The physics of one block holds about 35 kB per output sample (every strip at every physics
# step); a longer advance runs block by block (the state carries over, to rounding, see
# tests/test_tunnel_core.py), so a lab-scale run needs no more. Above the paper campaign's
# longest run (6,000 samples), which stays one block and so unchanged.
MAX_BLOCK_SAMPLES = 8192


def _last_row(x) -> np.ndarray:
    """The last row of an (n, 6) load, or zeros for the scalar 0.0 (no load)."""
    return x[-1] if np.ndim(x) else np.zeros(6)


class VirtualTunnel:
    """The airframe on its two-axis rig in the tunnel, with vane, probes, taps, servos, balance.

    Parameters
    ----------
    config : a :class:`TunnelConfig`, a mapping, a preset name or a JSON path (None: ``paper``).
    seed : seed of every random stream (noise, turbulence, shedding wander, motor, drift).
    speed_mps : tunnel speed [m/s].
    sample_rate_hz : output sample rate [Hz].
    """

    def __init__(
        self, config=None, *, seed: int = 0, speed_mps: float = 10.0, sample_rate_hz: float = 100.0
    ) -> None:
        self.config = TunnelConfig.coerce(config)
        if not np.isfinite(sample_rate_hz) or not 1.0 <= sample_rate_hz <= 1e4:
            raise ConfigError("sample_rate_hz", f"{sample_rate_hz!r} must be within 1 .. 10000 Hz")
        self.sample_rate_hz = float(sample_rate_hz)
        self.dt_out = 1.0 / self.sample_rate_hz
        self.n_sub = max(1, int(np.ceil(self.dt_out / self.config.sim.physics_dt_s - 1e-9)))
        self.dt = self.dt_out / self.n_sub
        af = self.config.airframe
        self.airframe = Airframe(stall=af.stall, surface_drag=af.surface_drag)
        self.probe_model = ProbeModel(self.config.probes)
        self.tap_model = TapModel(self.airframe.y_m, self.airframe.edges_m)
        n = self.airframe.n
        self.tail, self.fin, self.probe_idx = n, n + 1, np.array([n + 2, n + 3])
        self.points_body = np.vstack(
            [
                self.airframe.points_m,
                [[P.HTAIL_X_M, 0.0, 0.0], [P.VTAIL_X_M, 0.0, P.VTAIL_Z_M]],
                [[P.PROBE_X_M, y, 0.0] for y in P.PROBE_Y_M],
            ]
        )
        self._points_xyz = tuple(c[None, :] for c in self.points_body.T)  # (1, points) each
        # Upwash at each probe: the fraction of the mean effective angle (c_l over its slope)
        # of the three outermost strips on its side, as weights on the strips' c_l.
        slope = P.SECTION_LIFT_SLOPE * self.airframe.M.sum(axis=1)
        self.upwash_weights = np.zeros((n, 2))
        for probe, strips in enumerate((np.arange(n - 3, n), np.arange(3))):
            self.upwash_weights[strips, probe] = (
                self.config.probes.upwash_fraction / 3 / slope[strips].mean()
            )
        self.reset(seed=seed, speed_mps=speed_mps)

    # ------------------------------------------------------------------ state
    def reset(
        self,
        *,
        seed: int | None = None,
        speed_mps: float | None = None,
        u_deg=(0.0, 0.0, 0.0, 0.0),
        rig_alpha_deg: float = 0.0,
        rig_beta_deg: float = 0.0,
        gust_yaw_deg: float = 0.0,
        gust_x_m: float = 0.0,
    ) -> None:
        """Start a new run at rest: servos at ``u_deg``, rig and vane at the given values."""
        cfg = self.config
        if seed is not None:
            self.seed = int(seed)
        if speed_mps is not None:
            if not np.isfinite(speed_mps) or not 1.0 <= speed_mps <= 60.0:
                raise ConfigError("speed_mps", f"{speed_mps!r} must be within 1 .. 60 m/s")
            self.speed_mps = float(speed_mps)
        children = np.random.SeedSequence(self.seed).spawn(len(STREAMS))
        self.rng = {n: np.random.default_rng(s) for n, s in zip(STREAMS, children, strict=True)}
        self.k = 0
        self.out_index = 0
        self.prev_slow = np.array(
            [rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m], dtype=float
        )
        ad = cfg.actuator_dynamics
        s = ad.strength
        dyn = ad.enabled and s > 0
        params = ServoParams(
            cfg.servo.limit_deg,
            dyn,
            ad.delay_s * s,
            ad.lag_s * s,
            ad.rate_dps / max(s, 1e-9),
            ad.deadband_deg * s,
            ad.backlash_deg * s,
        )
        self.servos = Servos(params, self.dt)
        self.servos.reset(np.asarray(u_deg, dtype=float))
        self._build_filters()
        self.gust = (
            GustVane(cfg.gust, self.dt, self.rng["strouhal"], stall=True)
            if cfg.gust.enabled
            else None
        )
        self.balance = BalanceModel(
            cfg, self.dt, self.dt_out, self.rng["balance_white"], self.rng["balance_colored"]
        )
        self.env = Environment(cfg, self.dt_out, self.n_sub, self.rng)
        npts, n = len(self.points_body), self.airframe.n
        a0, b0 = np.radians([[rig_alpha_deg]]), np.radians([[rig_beta_deg]])
        rho0 = np.array([air_density_kgm3(cfg.air.static_pa, cfg.air.temp_c)])
        self._last = None  # the arrays of the last block; None: at rest after reset
        self._rest = dict(
            alpha=a0[0],
            beta=b0[0],
            rho=rho0,
            a_g=np.zeros((1, n)),
            g=np.zeros((1, n)),
            a_loc=np.repeat(a0, npts, 1),
            b_loc=np.repeat(b0, npts, 1),
            applied=np.array(self.servos.surface),
            load=np.zeros(6),
        )

    def _build_filters(self) -> None:
        cfg, n = self.config, self.airframe.n
        # channels: motion angle (Wagner poles 1, 2), then gust angle and q ratio (Kussner 1, 2)
        (_, w1), (_, w2) = P.WAGNER
        (_, k1), (_, k2) = P.KUSSNER
        tau = [P.CHORD_M / (2 * self.speed_mps * b) for b in (w1, w2, k1, k1, k2, k2)]
        self.unsteady = FilterBank(*first_order_lag(np.repeat(tau, n), self.dt), 6 * n)
        sd = cfg.sensor_dynamics
        self.tubing = None
        if sd.enabled and sd.strength > 0:
            taus = np.array([*sd.probe_tau_s, *sd.tap_tau_s]) * sd.strength
            self.tubing = FilterBank(*first_order_lag(taus, self.dt), 17)
            self.tubing_delay = sd.delay_s * sd.strength
            self.tubing_history = History(17, self.dt, self.tubing_delay + 2 * self.dt)
        self.turbulence = ar1(cfg.freestream.time_s, self.dt, 3)
        self.sensor_colored = ar1(cfg.sensors.colored_time_s, self.dt_out, 17)

    @property
    def last(self) -> dict:
        """Flow state of the last physics step (what :meth:`true_affine_terms` linearizes at)."""
        if self._last is None:
            return self._rest
        alpha, beta, rho, a_g, g, a_loc, b_loc, applied, load, zero = self._last
        return dict(
            alpha=alpha[-1:],
            beta=beta[-1:],
            rho=rho[-1:],
            a_g=a_g[-1:],
            g=g[-1:],
            a_loc=a_loc[-1:],
            b_loc=b_loc[-1:],
            applied=applied[-1],
            load=_last_row(load) + _last_row(zero),
        )

    @property
    def time_s(self) -> float:
        """Time of the last output sample since :meth:`reset` [s]."""
        return self.out_index * self.dt_out

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the output columns, in order."""
        return COLUMNS

    def true_affine_terms(self, *, aero_only: bool = False, step_deg: float = 0.25):
        """Noise-free quasi-steady wrench at the current flow, linearized in the deflection.

        Returns ``(A, B)`` with ``wrench ~ A + B @ d`` for applied deflections d (4,) [deg]:
        A (6,) [N, N m] and B (6, 4) [N/deg, N m/deg], by central differences of ``step_deg``
        about the current applied deflection, with the flow (rig attitude, gust field,
        turbulence) of the last physics step and no unsteady lag. Unless ``aero_only``, A also
        holds the undeclared loads and zero shifts the balance sees at that instant.
        """
        L, af = self.last, self.airframe
        base = np.asarray(L["applied"], dtype=float)
        rows = np.repeat(base[None, :], 9, axis=0)
        for i in range(4):
            rows[1 + 2 * i, i] += step_deg
            rows[2 + 2 * i, i] -= step_deg
        eff = self._effective(rows)
        flap = af.flap_angle(eff)
        one = np.ones(9)
        alpha, beta, rho = L["alpha"] * one, L["beta"] * one, L["rho"] * one
        V, s = self.speed_mps, slice(0, af.n)
        a_loc, b_loc = np.repeat(L["a_loc"], 9, 0), np.repeat(L["b_loc"], 9, 0)
        q_motion = 0.5 * rho * V * V * np.cos(beta) ** 2
        flow = StripFlow(
            af.geometric_alpha(alpha, beta) + flap * af.flap_alpha_gain + L["a_g"],
            a_loc[:, s],
            b_loc[:, s],
            q_motion[:, None] * (1 + L["g"]),
            flap,
            a_loc[:, self.tail],
            b_loc[:, self.fin],
            0.5 * rho * V * V,
            alpha,
            beta,
            np.radians(eff[:, 2]),
            np.radians(eff[:, 3]),
        )
        w = af.wrench(flow)
        B = np.stack([(w[1 + 2 * i] - w[2 + 2 * i]) / (2 * step_deg) for i in range(4)], axis=1)
        A = w[0] - B @ base
        if not aero_only:
            A = A + L["load"]
        return A, B

    # ------------------------------------------------------------------ stepping
    def step(
        self,
        u_cmd_deg,
        *,
        rig_alpha_deg: float | None = None,
        rig_beta_deg: float | None = None,
        gust_yaw_deg: float | None = None,
        gust_x_m: float | None = None,
    ) -> dict[str, float]:
        """Apply the command (4,) [deg] for one output period; return the sample at its end.

        Rig and vane values that are None keep their previous value.
        """
        held = self.prev_slow
        slow = np.array(
            [
                [
                    held[i] if v is None else v
                    for i, v in enumerate((rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m))
                ]
            ],
            dtype=float,
        )
        u = np.asarray(u_cmd_deg, dtype=float)
        if u.shape != (4,):
            raise DimensionError(f"u_cmd_deg must have shape (4,), got {u.shape}")
        row = self._advance(u[None, :], slow)[0]
        return dict(zip(COLUMNS, row.tolist(), strict=True))

    def advance(
        self, u_cmd_deg, rig_alpha_deg, rig_beta_deg, gust_yaw_deg=0.0, gust_x_m=0.0
    ) -> dict[str, np.ndarray]:
        """Advance n output samples; commands (n, 4) [deg], rig and vane values (n,) or scalars.

        Returns every column of :data:`COLUMNS` as an (n,) array.
        """
        u = np.asarray(u_cmd_deg, dtype=float)
        if u.ndim != 2 or u.shape[1] != 4:
            raise DimensionError(f"u_cmd_deg must have shape (n, 4), got {u.shape}")
        slow = np.empty((len(u), 4))
        for i, v in enumerate((rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m)):
            slow[:, i] = v
        table = np.empty((len(u), len(COLUMNS)))
        for a in range(0, len(u), MAX_BLOCK_SAMPLES):
            b = a + MAX_BLOCK_SAMPLES
            table[a:b] = self._advance(u[a:b], slow[a:b])
        return dict(zip(COLUMNS, table.T, strict=True))

    def _advance(self, u: np.ndarray, slow: np.ndarray) -> np.ndarray:
        if not np.isfinite(u.sum() + slow.sum()):
            raise DimensionError("commands, rig and vane inputs must be finite")
        env = self.env.advance(self.out_index, len(u))
        table = self._physics(u, slow, env)
        self.k += len(u) * self.n_sub
        self.out_index += len(u)
        return table

    def _inputs(self, u: np.ndarray, slow: np.ndarray):
        """Commands held and rig/vane inputs ramped over each output period (physics clock)."""
        ns = self.n_sub
        prev = np.concatenate([self.prev_slow[None, :], slow[:-1]])
        self.prev_slow = slow[-1].copy()
        stage_rate = (slow[:, 3] - prev[:, 3]) / self.dt_out
        if ns == 1:
            return u, slow, stage_rate
        frac = np.arange(1, ns + 1)[None, :, None] / ns
        slow_p = (prev[:, None, :] + (slow - prev)[:, None, :] * frac).reshape(-1, 4)
        return np.repeat(u, ns, axis=0), slow_p, np.repeat(stage_rate, ns)

    def _physics(self, u: np.ndarray, slow: np.ndarray, env: dict) -> np.ndarray:
        cfg, af, ns, V = self.config, self.airframe, self.n_sub, self.speed_mps
        n = len(u)
        t_out = (self.out_index + 1 + np.arange(n)) * self.dt_out
        density = air_density_kgm3(cfg.air.static_pa, env["air_temp_c"])
        rho = density if ns == 1 else np.repeat(density, ns)
        cmd, slow_p, stage_rate = self._inputs(u, slow)
        alpha, beta = np.radians(slow_p[:, 0]), np.radians(slow_p[:, 1])
        applied = self.servos.run(cmd)
        eff = self._effective(applied)
        flap = af.flap_angle(eff)
        a_loc, b_loc, q_loc, static, speed = self._local_flow(alpha, beta, rho, slow_p, stage_rate)

        s = slice(0, af.n)
        q_inf = 0.5 * V * V * rho
        q_motion = q_inf * np.cos(beta) ** 2
        a_m = af.geometric_alpha(alpha, beta) + flap * af.flap_alpha_gain
        a_g = (a_loc[:, s] - alpha[:, None]) + af.dihedral_gain * (
            np.sin(b_loc[:, s]) - np.sin(beta)[:, None]
        )
        g = q_loc[:, s] * np.cos(b_loc[:, s]) ** 2 / q_motion[:, None] - 1.0
        a_dyn, g_dyn = self._unsteady(a_m, a_g, g)
        flow = StripFlow(
            a_dyn,
            a_loc[:, s],
            b_loc[:, s],
            q_motion[:, None] * (1 + g_dyn),
            flap,
            a_loc[:, self.tail],
            b_loc[:, self.fin],
            q_inf,
            alpha,
            beta,
            np.radians(eff[:, 2]),
            np.radians(eff[:, 3]),
        )
        wrench, alpha_eff, cl = af.loads(flow)
        self._last = (alpha, beta, rho, a_g, g, a_loc, b_loc, applied, env["load"], env["zero"])

        pi = self.probe_idx
        a_p, b_p = a_loc[:, pi], b_loc[:, pi]
        if cfg.probes.upwash:
            a_p = a_p + cl @ self.upwash_weights
        p_probe = self.probe_model.pressures(a_p, b_p, q_loc[:, pi], static[:, pi])
        ts = self.tap_model.strip
        flap_gain = flap[:, ts] * af.gain[ts]
        attached = separation(alpha_eff[:, ts]) if cfg.airframe.stall else 1.0
        p_tap = self.tap_model.pressures(
            alpha_eff[:, ts] - flap_gain * P.FLAP_TAU,
            flap_gain,
            attached,
            flow.q_pa[:, ts],
            static[:, ts],
        )
        pressures = self._sense(np.concatenate([p_probe, p_tap], axis=1), t_out)
        measured = self.balance.measure(wrench + env["load"], self.k, t_out, env["zero"])

        last = slice(ns - 1, None, ns)
        table = np.empty((n, len(COLUMNS)))
        put = SLOTS
        table[:, put["t"]] = t_out
        table[:, put["pressures"]] = pressures
        table[:, put["controls"]] = u
        table[:, put["wrench"]] = measured
        table[:, put["speed"]] = V
        table[:, put["slow"]] = slow
        table[:, put["density"]] = density
        table[:, put["temp"]] = env["air_temp_c"]
        table[:, put["rpm"]] = env["motor_rpm"]
        table[:, put["applied"]] = applied[last]
        table[:, put["true_wrench"]] = wrench[last]
        probe_flow = table[:, put["probe_flow"]]
        probe_flow[:, 0::3] = speed[last][:, pi]
        probe_flow[:, 1::3] = np.degrees(a_p[last])
        probe_flow[:, 2::3] = np.degrees(b_p[last])
        return table

    def _effective(self, applied_deg: np.ndarray) -> np.ndarray:
        """Effective deflections [deg]: physical fading, then the control-nonlinearity family."""
        cfg = self.config
        eff = (
            fade(applied_deg, cfg.airframe.fading_scale_deg)
            if cfg.airframe.fading
            else applied_deg
        )
        return control_nonlinearity(eff, cfg.control_nonlinearity)

    def _local_flow(self, alpha, beta, rho, slow_p, stage_rate):
        """Local wind at every point: angles [rad], q and static change [Pa], speed [m/s].

        Points are the strips, tail, fin and probe heads (:attr:`points_body`); the gust field
        and the tunnel turbulence are perturbations of the air velocity in tunnel axes. Arrays
        are (m, points), or (m, 1) when the flow is the same at every point.
        """
        cfg, V, m = self.config, self.speed_mps, len(alpha)
        if m == 1:  # one step: the rotation in floats
            a, b = float(alpha[0]), float(beta[0])
            ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        else:
            ca, sa, cb, sb = (
                np.cos(alpha)[:, None],
                np.sin(alpha)[:, None],
                np.cos(beta)[:, None],
                np.sin(beta)[:, None],
            )
        cacb, casb, sacb, sasb = ca * cb, ca * sb, sa * cb, sa * sb
        rx, ry, rz = np.full((m, 1), V), np.zeros((m, 1)), 0.0
        static = np.zeros((m, 1))
        if self.gust is not None:
            xb, yb, zb = self._points_xyz
            x_t = cacb * xb + sb * yb + sacb * zb
            y_t = cb * yb - casb * xb - sasb * zb
            u, v, deficit = self.gust.advance(
                self.k, V, np.radians(slow_p[:, 2]), slow_p[:, 3], stage_rate, x_t, y_t
            )
            rx, ry = V - u, -v
            static = 0.5 * rho[:, None] * (V * V - (rx * rx + ry * ry))
            rx = rx - deficit
        if cfg.freestream.turbulence:
            turb = self.turbulence.run(self.rng["turbulence"].standard_normal((m, 3)))
            turb *= cfg.freestream.intensity * V
            rx, ry, rz = rx - turb[:, :1], ry - turb[:, 1:2], -turb[:, 2:]
        wx = cacb * rx - casb * ry - sa * rz
        wy = sb * rx + cb * ry
        wz = sacb * rx - sasb * ry + ca * rz
        xz2 = wx * wx + wz * wz
        speed2 = xz2 + wy * wy
        speed = np.sqrt(speed2)
        a_loc = np.arctan2(wz, wx)
        b_loc = np.arctan2(wy, np.sqrt(xz2))
        q_loc = 0.5 * rho[:, None] * speed2
        if a_loc.shape[1] == 1:
            shape = (m, len(self.points_body))
            return tuple(np.broadcast_to(x, shape) for x in (a_loc, b_loc, q_loc, static, speed))
        return a_loc, b_loc, q_loc, static, speed

    def _unsteady(self, a_m: np.ndarray, a_g: np.ndarray, g: np.ndarray):
        """Wagner lag on the motion angle, Kussner lag on the gust angle and q ratio."""
        if not self.config.airframe.unsteady:
            return a_m + a_g, g
        n = self.airframe.n
        y = self.unsteady.run(np.concatenate([a_m, a_m, a_g, g, a_g, g], axis=1))
        (w1, _), (w2, _) = P.WAGNER
        (k1, _), (k2, _) = P.KUSSNER
        a_dyn = (1 - w1 - w2) * a_m + w1 * y[:, :n] + w2 * y[:, n : 2 * n]
        a_dyn += k1 * y[:, 2 * n : 3 * n] + k2 * y[:, 4 * n : 5 * n]
        g_dyn = k1 * y[:, 3 * n : 4 * n] + k2 * y[:, 5 * n :]
        return a_dyn, g_dyn

    def _sense(self, pressures: np.ndarray, t_out: np.ndarray) -> np.ndarray:
        """Tubing, sampling, noise and quantization of the 17 pressure channels."""
        sc = self.config.sensors
        if self.tubing is not None:
            lagged = self.tubing.run(pressures)
            self.tubing_history.extend(lagged, self.k + 1)
            sampled = self.tubing_history.read(t_out - self.tubing_delay)
        else:
            sampled = pressures[self.n_sub - 1 :: self.n_sub]
        if sc.noise:
            n = len(t_out)
            white = self.rng["sensor_white"].standard_normal((n, 17)) * sc.noise_pa
            colored = self.sensor_colored.run(self.rng["sensor_colored"].standard_normal((n, 17)))
            sampled = sampled + white + colored * sc.colored_noise_pa
        if sc.quantization:
            sampled = np.round(sampled / sc.lsb_pa) * sc.lsb_pa
        return sampled

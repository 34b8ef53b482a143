"""The gust vane: a vertical wing upstream and to the right of the model, and its flow field.

The vane (1.2 m span, 0.25 m chord, pivot at its quarter chord 0.7 m upstream and 0.7 m right of
the model centre) yaws by ``gust_yaw_deg`` (positive: leading edge to the right) and translates
across the stream on a stage by ``gust_x_m`` (positive: toward the model, i.e. to the left). It
is long compared with its distance to the wing, so its field is taken as two-dimensional in the
horizontal plane of the tunnel (X upstream, Y right); by symmetry about its mid-span it induces
no vertical velocity at the wing. The field at a point is the sum of

- the bound vortex, Gamma_b = 0.5 V c_v CL_v(psi_eff) (steady shear across the model);
- shed vortices: every change of Gamma_b leaves -dGamma at the trailing edge (Kelvin), released
  every ``release_spacing_m`` of travel (or less often while the change is small) and
  convected at V;
- past about 25 deg, bluff-body shedding at St = f c_v sin(psi) / V of about 0.15: vortices of
  alternating sign from the two edges, strength ``shedding_strength`` V c_v |sin psi|, with a
  slowly wandering Strouhal number;
- the viscous wake: a Gaussian velocity deficit behind the trailing edge [Schl].

Shed vortices are Lamb-Oseen vortices with a core that grows with age. Only those inside a
window (from the vane to ``WAKE_WINDOW_END_X_M`` behind the tail, with a taper) are summed, so
the cost per step is bounded and does not grow with the run's length (no O(N^2) history).
"""

from __future__ import annotations

import math

import numpy as np

from . import params as P
from .filters import ar1

_TWO_PI = 2 * np.pi
_NO_ROWS = np.zeros((0, 6))  # an empty vortex table: X0, Y0, t0, Gamma, speed, core
_CHUNK = 64  # physics steps per dense evaluation of the vortex field
_PRUNE_EVERY = 32  # new rows between prunings of vortices that left the window


def vane_coefficients(psi_eff, *, stall: bool = True, xp=np):
    """Vane lift and drag coefficients at incidence ``psi_eff`` [rad] (arrays with ``xp``
    numpy, floats with ``math``).

    Attached: the finite-span slope 2 pi AR / (AR + 2); separated: a flat plate with normal
    force CN = 1.9 sin(psi), CL = CN cos(psi), CD = CN sin(psi); a logistic blend at 14 deg.
    """
    attached_cl = P.VANE_LIFT_SLOPE * psi_eff
    attached_cd = P.VANE_CD0 + attached_cl**2 / (np.pi * P.VANE_SPAN_M / P.VANE_CHORD_M * 0.9)
    if not stall:
        return attached_cl, attached_cd
    z = (abs(psi_eff) - P.VANE_STALL_RAD) / (1.5 * P.DEG)
    share = 1.0 / (1.0 + xp.exp(min(z, 60.0) if xp is math else np.minimum(z, 60.0)))
    cn = P.VANE_FLAT_PLATE_CN * xp.sin(psi_eff)
    cl = share * attached_cl + (1 - share) * cn * xp.cos(psi_eff)
    cd = share * attached_cd + (1 - share) * (P.VANE_CD0 + abs(cn * xp.sin(psi_eff)))
    return cl, cd


def lamb_oseen(dx: np.ndarray, dy: np.ndarray, gamma: np.ndarray, core_m: np.ndarray):
    """Velocity (u_X, u_Y) at offsets (dx, dy) from vortices of circulation ``gamma``.

    Counter-clockwise positive in the (X, Y) plane; ``(1 - exp(-r^2 / rc^2)) / r^2`` tends to
    ``1 / rc^2`` at the centre, where the velocity is zero.
    """
    r2 = dx * dx + dy * dy
    k = gamma * (-np.expm1(-r2 / (core_m * core_m)) / ((r2 + 1e-20) * _TWO_PI))
    return -k * dy, k * dx


def smoothstep(x: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, a cubic with zero slope at both ends in between."""
    x = np.minimum(np.maximum(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


class GustVane:
    """Vane state and the windowed shed-vortex table, advanced block by block.

    Parameters
    ----------
    cfg : the ``gust`` config section; ``dt_s`` physics step [s]; ``rng`` generator for the
        Strouhal wander.
    """

    def __init__(self, cfg, dt_s: float, rng: np.random.Generator, *, stall: bool = True) -> None:
        self.cfg = cfg
        self.dt = dt_s
        self.rng = rng
        self.stall = stall
        self.wander = ar1(max(cfg.strouhal_wander_s, dt_s), dt_s, 1)
        self.reset()

    def reset(self) -> None:
        self.table = np.zeros((0, 6))  # X0, Y0, t0, Gamma, convection speed, core
        self.pruned = 0  # table length after the last pruning
        self.gamma_last = None
        self.last_release = 0
        self.phase = 0.0
        self.wander.reset(zero=True)

    # geometry -------------------------------------------------------------------------
    @staticmethod
    def edges(psi: np.ndarray, stage_m: np.ndarray):
        """Pivot, leading-edge and trailing-edge (X, Y) per step, each a pair of (n,) arrays."""
        px, py = P.VANE_PIVOT_M[0], P.VANE_PIVOT_M[1] - stage_m
        cx, cy = np.cos(psi) * P.VANE_CHORD_M, np.sin(psi) * P.VANE_CHORD_M
        return (px, py), (px + 0.25 * cx, py + 0.25 * cy), (px - 0.75 * cx, py - 0.75 * cy)

    def advance(
        self,
        k0: int,
        speed_mps: float,
        psi: np.ndarray,
        stage_m: np.ndarray,
        stage_rate_mps: np.ndarray,
        x_m: np.ndarray,
        y_m: np.ndarray,
    ):
        """Field at points (X, Y) = (x_m, y_m), each (n, Pn) [m], for physics steps k0+1 .. k0+n.

        Returns ``(u, v, deficit)``, each (n, Pn): the potential velocity perturbation of the
        air along X and Y [m/s] and the wake deficit along X [m/s] (positive: slower air).
        """
        cfg, n, V = self.cfg, len(psi), speed_mps
        steps = np.arange(k0 + 1, k0 + 1 + n)
        t = steps * self.dt
        if n == 1:  # one step: the vane's scalars in floats
            cl, cd = vane_coefficients(
                float(psi[0]) + math.atan(float(stage_rate_mps[0]) / V), stall=self.stall, xp=math
            )
            cl, cd = np.array([cl]), np.array([cd])
        else:
            psi_eff = psi + np.arctan(stage_rate_mps / V)
            cl, cd = vane_coefficients(psi_eff, stall=self.stall)
        gamma_b = 0.5 * V * P.VANE_CHORD_M * cl
        pivot, lead, trail = self.edges(psi, stage_m)
        new = [self._attached_releases(steps, t, gamma_b, trail, V)] if cfg.shed_vortices else []
        if cfg.shedding:
            new.append(self._bluff_releases(t, psi, lead, trail, V))
        new = [rows for rows in new if len(rows)]
        if new:  # in release order (stable: attached before bluff at one step), as step by step
            new = np.concatenate(new) if len(new) > 1 else new[0]
            table = np.concatenate([self.table, new[np.argsort(new[:, 2], kind="stable")]])
        else:
            table = self.table
        u, v = np.zeros(x_m.shape), np.zeros(x_m.shape)
        if cfg.bound_vortex:
            bu, bv = lamb_oseen(
                x_m - pivot[0], y_m - pivot[1][:, None], gamma_b[:, None], cfg.core_radius_m
            )
            u += bu
            v += bv
        if len(table):
            for lo in range(0, n, _CHUNK):
                sl = slice(lo, lo + _CHUNK)
                self._field(u[sl], v[sl], table, t[sl], x_m[sl], y_m[sl])
            self.table = table
            if len(table) > self.pruned + _PRUNE_EVERY:  # dead rows weigh zero: prune lazily
                alive = table[:, 0] - table[:, 4] * (t[-1] - table[:, 2]) > P.WAKE_WINDOW_END_X_M
                self.table = table[alive]
                self.pruned = len(self.table)
        deficit = self._wake(x_m, y_m, trail, cd, V) if cfg.wake else 0.0
        return u, v, deficit

    # releases ---------------------------------------------------------------------------
    def _attached_releases(self, steps, t, gamma_b, trail, V) -> np.ndarray:
        """Shed -dGamma at the trailing edge: checked every ``release_spacing_m`` of travel,
        released once the change reaches ``release_min_circulation`` or after
        ``release_max_spacing_m`` (so slow sweeps shed few, weak vortices and fast ones many)."""
        cfg = self.cfg
        every = max(1, int(round(cfg.release_spacing_m / (V * self.dt))))
        longest = max(every, int(round(cfg.release_max_spacing_m / (V * self.dt))))
        if self.gamma_last is None:
            self.gamma_last, self.last_release = float(gamma_b[0]), int(steps[0])
        first = int(-steps[0] % every)  # block index of the first step divisible by `every`
        picked = []
        last, since = self.gamma_last, self.last_release
        for i in range(first, len(steps), every):
            g, k = float(gamma_b[i]), int(steps[i])
            change = g - last
            if change != 0.0 and (
                abs(change) >= cfg.release_min_circulation or k - since >= longest
            ):
                picked.append((i, -change))
                last, since = g, k
        self.gamma_last, self.last_release = last, since
        if not picked:
            return _NO_ROWS
        idx = np.array([p[0] for p in picked])
        strength = np.array([p[1] for p in picked])
        return np.column_stack(
            [
                trail[0][idx],
                trail[1][idx],
                t[idx],
                strength,
                np.full(len(idx), V),
                np.full(len(idx), cfg.core_radius_m),
            ]
        )

    def _bluff_releases(self, t, psi, lead, trail, V) -> np.ndarray:
        """Bluff-body shedding: a vortex from alternate edges at every half period.

        The shedding phase advances only while |psi| is inside or above the onset band (the
        Strouhal wander filter runs always), so the releases do not depend on how the run is cut
        into blocks.
        """
        cfg = self.cfg
        jitter = self.wander.run(self.rng.standard_normal((len(t), 1)))[:, 0]
        apsi = np.abs(psi)
        low = np.radians(cfg.shedding_onset_deg - 5.0)
        active = apsi > low
        if not active.any():
            return _NO_ROWS
        width = P.VANE_CHORD_M * np.sin(apsi)
        freq = (
            cfg.strouhal
            * V
            * (1.0 + cfg.strouhal_jitter * jitter)
            / np.maximum(width, 0.02 * P.VANE_CHORD_M)
        )
        phase = np.cumsum(np.concatenate([[self.phase], _TWO_PI * self.dt * freq * active]))
        count = np.floor(phase / np.pi)
        self.phase = float(phase[-1])
        idx = np.flatnonzero(np.diff(count) > 0)
        amp = smoothstep((apsi[idx] - low) / np.radians(10.0))
        keep = amp > 0
        idx, amp = idx[keep], amp[keep]
        if len(idx) == 0:
            return _NO_ROWS
        odd = (count[idx + 1] % 2).astype(bool)
        # the edge on the +Y side sheds counter-clockwise (positive) vorticity
        from_lead = odd == (lead[1][idx] >= trail[1][idx])
        rows = np.empty((len(idx), 6))
        rows[:, 0] = np.minimum(lead[0][idx], trail[0][idx]) - 0.5 * width[idx]
        rows[:, 1] = np.where(from_lead, lead[1][idx], trail[1][idx])
        rows[:, 2] = t[idx]
        rows[:, 3] = np.where(odd, 1.0, -1.0) * amp * cfg.shedding_strength * V * width[idx]
        rows[:, 4] = cfg.shedding_convection * V
        rows[:, 5] = cfg.core_radius_m
        return rows

    # field ------------------------------------------------------------------------------
    def _field(self, u, v, table: np.ndarray, t: np.ndarray, x_m: np.ndarray, y_m: np.ndarray):
        """Add the field of the shed vortices at the points (c, Pn) into ``u``, ``v``.

        A row not yet released or past the window weighs exactly zero, so a run advanced in one
        block and sample by sample adds the same terms in the same (release) order. The sum is
        in single precision: it is memory-bound, and 1e-7 of the induced speed is far below the
        noise.
        """
        live = (table[:, 2] <= t[-1] + 1e-9 * self.dt) & (
            table[:, 0] - table[:, 4] * (t[0] - table[:, 2]) > P.WAKE_WINDOW_END_X_M
        )
        if not live.any():
            return
        x0, y0, t0, gam, uc, core = table[live].astype(np.float32).T[:, :, None]
        age = (t[None, :] - table[live, 2:3]).astype(np.float32)
        xv = x0 - uc * age
        ramp = np.minimum(np.maximum((xv - P.WAKE_WINDOW_END_X_M) / P.WAKE_TAPER_M, 0.0), 1.0)
        weight = (gam * (age >= 0)) * ramp
        rc = np.sqrt(core * core + (4 * self.cfg.core_growth_m2s) * np.maximum(age, 0.0))
        du, dv = lamb_oseen(
            x_m.astype(np.float32) - xv[..., None],
            y_m.astype(np.float32) - y0[..., None],
            weight[..., None],
            rc[..., None],
        )
        u += du.sum(axis=0)
        v += dv.sum(axis=0)

    def _wake(self, x_m, y_m, trail, cd: np.ndarray, V: float) -> np.ndarray:
        """Plane-wake deficit behind the trailing edge [Schl], capped at half the speed in the
        near wake, with a virtual origin two chords upstream of the trailing edge."""
        dist = trail[0][:, None] - x_m
        x_eff = np.maximum(dist, 0.0) + 2 * P.VANE_CHORD_M
        cdc = (cd * P.VANE_CHORD_M)[:, None]
        depth = np.minimum(0.98 * np.sqrt(cdc / x_eff), 0.5)
        half = 0.25 * np.sqrt(x_eff * cdc) + 0.025 * P.VANE_CHORD_M
        lateral = (y_m - trail[1][:, None]) / half
        behind = np.minimum(np.maximum(dist / 0.1 + 0.5, 0.0), 1.0)
        return self.cfg.wake_strength * V * depth * np.exp(-0.693 * lateral * lateral) * behind

"""The gust vane: a vertical wing upstream and to the right of the model, and its flow field.

The vane (1.2 m span, 0.25 m chord, pivot at its quarter chord 0.7 m upstream and 0.7 m right of
the model centre) yaws by ``gust_yaw_deg`` (positive: leading edge to the right) and translates
across the stream on a stage by ``gust_x_m`` (positive: toward the model, i.e. to the left). It
is long compared with its distance to the wing, so its field is taken as two-dimensional in the
horizontal plane of the tunnel (X upstream, Y right); by symmetry about its mid-span it induces
no vertical velocity at the wing. The field at a point is the sum of

- the bound vortex, Gamma_b = 0.5 V c_v CL_v(psi_eff) (steady shear across the model);
- shed vortices: every change of Gamma_b leaves -dGamma at the trailing edge (Kelvin), released
  every ``release_spacing_m`` of travel and convected at V;
- past about 25 deg, bluff-body shedding at St = f c_v sin(psi) / V of about 0.15: vortices of
  alternating sign from the two edges, strength ``shedding_strength`` V c_v |sin psi|, with a
  slowly wandering Strouhal number;
- the viscous wake: a Gaussian velocity deficit behind the trailing edge [Schl].

Shed vortices are Lamb-Oseen vortices with a core that grows with age. Only those inside a
window (from the vane to ``WAKE_WINDOW_END_X_M`` behind the tail, with a taper) are summed, so
the cost per step is bounded and does not grow with the run's length (no O(N^2) history).
"""

from __future__ import annotations

import numpy as np

from . import params as P
from .filters import ar1

_TWO_PI = 2 * np.pi
_CHUNK = 64  # physics steps per dense evaluation of the vortex field


def vane_coefficients(psi_eff: np.ndarray, *, stall: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Vane lift and drag coefficients at incidence ``psi_eff`` [rad].

    Attached: the finite-span slope 2 pi AR / (AR + 2); separated: a flat plate with normal
    force CN = 1.9 sin(psi), CL = CN cos(psi), CD = CN sin(psi); a logistic blend at 14 deg.
    """
    attached_cl = P.VANE_LIFT_SLOPE * psi_eff
    attached_cd = P.VANE_CD0 + attached_cl**2 / (np.pi * P.VANE_SPAN_M / P.VANE_CHORD_M * 0.9)
    if not stall:
        return attached_cl, attached_cd
    share = 1.0 / (
        1.0 + np.exp(np.clip((np.abs(psi_eff) - P.VANE_STALL_RAD) / (1.5 * P.DEG), -60, 60))
    )
    cn = P.VANE_FLAT_PLATE_CN * np.sin(psi_eff)
    cl = share * attached_cl + (1 - share) * cn * np.cos(psi_eff)
    cd = share * attached_cd + (1 - share) * (P.VANE_CD0 + np.abs(cn * np.sin(psi_eff)))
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
    x = np.clip(x, 0.0, 1.0)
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
        self.gamma_last = None
        self.last_release = 0
        self.phase = 0.0
        self.wander.reset(zero=True)

    # geometry -------------------------------------------------------------------------
    @staticmethod
    def edges(psi: np.ndarray, stage_m: np.ndarray):
        """Pivot, leading edge and trailing edge positions (X, Y) per step, each (n, 2)."""
        pivot = np.stack([np.full_like(psi, P.VANE_PIVOT_M[0]), P.VANE_PIVOT_M[1] - stage_m], 1)
        chord = np.stack([np.cos(psi), np.sin(psi)], 1) * P.VANE_CHORD_M
        return pivot, pivot + 0.25 * chord, pivot - 0.75 * chord

    def advance(
        self,
        k0: int,
        speed_mps: float,
        psi: np.ndarray,
        stage_m: np.ndarray,
        stage_rate_mps: np.ndarray,
        points: np.ndarray,
    ):
        """Field at ``points`` (n, Pn, 2) [m] for physics steps k0+1 .. k0+n.

        Returns ``(potential, deficit)``: (n, Pn, 2) potential velocity perturbation of the air
        (X, Y) [m/s] and (n, Pn) wake deficit along X [m/s] (positive: slower air).
        """
        cfg, n, V = self.cfg, len(psi), speed_mps
        steps = k0 + 1 + np.arange(n)
        t = steps * self.dt
        psi_eff = psi + np.arctan(stage_rate_mps / V)
        cl, cd = vane_coefficients(psi_eff, stall=self.stall)
        gamma_b = 0.5 * V * P.VANE_CHORD_M * cl
        pivot, lead, trail = self.edges(psi, stage_m)
        new = [self._attached_releases(steps, t, gamma_b, trail, V)] if cfg.shed_vortices else []
        if cfg.shedding:
            new.append(self._bluff_releases(t, psi, lead, trail, V))
        if new:  # in release order (stable: attached before bluff at one step), as step by step
            new = np.concatenate(new)
            table = np.concatenate([self.table, new[np.argsort(new[:, 2], kind="stable")]])
        else:
            table = self.table
        pot = np.zeros(points.shape)
        bound = (pivot, gamma_b) if cfg.bound_vortex else None
        for lo in range(0, n, _CHUNK):
            sl = slice(lo, lo + _CHUNK)
            self._field(pot[sl], table, t[sl], points[sl], bound and (bound[0][sl], bound[1][sl]))
        deficit = self._wake(points, trail, cd, V) if cfg.wake else np.zeros(points.shape[:2])
        keep = table[:, 0] - table[:, 4] * (t[-1] - table[:, 2]) > P.WAKE_WINDOW_END_X_M
        self.table = table[keep]
        return pot, deficit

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
        chances = np.flatnonzero(steps % every == 0)
        picked = []
        last, since = self.gamma_last, self.last_release
        candidates = (chances.tolist(), gamma_b[chances].tolist(), steps[chances].tolist())
        for i, g, k in zip(*candidates, strict=True):
            change = g - last
            if change != 0.0 and (
                abs(change) >= cfg.release_min_circulation or k - since >= longest
            ):
                picked.append((i, -change))
                last, since = g, k
        self.gamma_last, self.last_release = last, since
        if not picked:
            return np.zeros((0, 6))
        idx = np.array([p[0] for p in picked])
        strength = np.array([p[1] for p in picked])
        return np.column_stack(
            [
                trail[idx, 0],
                trail[idx, 1],
                t[idx],
                strength,
                np.full(len(idx), V),
                np.full(len(idx), cfg.core_radius_m),
            ]
        )

    def _bluff_releases(self, t, psi, lead, trail, V) -> np.ndarray:
        cfg = self.cfg
        width = P.VANE_CHORD_M * np.abs(np.sin(psi))
        jitter = self.wander.run(self.rng.standard_normal((len(t), 1)))[:, 0] * cfg.strouhal_jitter
        freq = cfg.strouhal * V * (1.0 + jitter) / np.maximum(width, 0.02 * P.VANE_CHORD_M)
        phase = np.cumsum(np.concatenate([[self.phase], _TWO_PI * freq * self.dt]))
        count = np.floor(phase / np.pi)
        self.phase = float(phase[-1])
        idx = np.flatnonzero(np.diff(count) > 0)
        onset = np.radians(cfg.shedding_onset_deg)
        amp = smoothstep((np.abs(psi[idx]) - onset + np.radians(5.0)) / np.radians(10.0))
        idx, amp = idx[amp > 0], amp[amp > 0]
        if len(idx) == 0:
            return np.zeros((0, 6))
        odd = (count[idx + 1] % 2).astype(bool)
        # the edge on the +Y side sheds counter-clockwise (positive) vorticity
        plus_is_lead = lead[idx, 1] >= trail[idx, 1]
        from_lead = odd == plus_is_lead
        edge = np.where(from_lead[:, None], lead[idx], trail[idx])
        sign = np.where(odd, 1.0, -1.0)
        gamma = sign * amp * cfg.shedding_strength * V * width[idx]
        x0 = np.minimum(lead[idx, 0], trail[idx, 0]) - 0.5 * width[idx]
        return np.column_stack(
            [
                x0,
                edge[:, 1],
                t[idx],
                gamma,
                np.full(len(idx), cfg.shedding_convection * V),
                np.full(len(idx), cfg.core_radius_m),
            ]
        )

    # field ------------------------------------------------------------------------------
    def _field(
        self, out: np.ndarray, table: np.ndarray, t: np.ndarray, points: np.ndarray, bound
    ) -> None:
        """Add the potential field of the bound and shed vortices at ``points`` (c, Pn, 2).

        Vortices are rows (bound first, then shed ones in release order); a row that is not yet
        released or has left the window weighs exactly zero, so a run advanced in one block and
        sample by sample adds the same terms in the same order.
        """
        live = (table[:, 2] <= t[-1] + 1e-9 * self.dt) & (
            table[:, 0] - table[:, 4] * (t[0] - table[:, 2]) > P.WAKE_WINDOW_END_X_M
        )
        x0, y0, t0, gam, uc, core = table[live].T[:, :, None]
        if len(x0) == 0 and bound is None:
            return
        age = t[None, :] - t0
        xv = x0 - uc * age
        weight = (
            gam
            * (age > -1e-9 * self.dt)
            * smoothstep((xv - P.WAKE_WINDOW_END_X_M) / P.WAKE_TAPER_M)
        )
        rc = np.sqrt(core * core + 4 * self.cfg.core_growth_m2s * np.maximum(age, 0.0))
        yv = np.broadcast_to(y0, xv.shape)
        if bound is not None:
            (pivot, gamma_b), r0 = bound, self.cfg.core_radius_m
            xv = np.concatenate([pivot[None, :, 0], xv])
            yv = np.concatenate([pivot[None, :, 1], yv])
            weight = np.concatenate([gamma_b[None, :], weight])
            rc = np.concatenate([np.full((1, len(t)), r0), rc])
        f4 = np.float32  # single precision: the sum is memory-bound; 1e-7 is far below noise
        pts = points.astype(f4)
        u, v = lamb_oseen(
            pts[None, ..., 0] - xv[..., None].astype(f4),
            pts[None, ..., 1] - yv[..., None].astype(f4),
            weight[..., None].astype(f4),
            rc[..., None].astype(f4),
        )
        out[..., 0] += u.sum(axis=0)
        out[..., 1] += v.sum(axis=0)

    def _wake(self, points: np.ndarray, trail: np.ndarray, cd: np.ndarray, V: float) -> np.ndarray:
        """Plane-wake deficit behind the trailing edge [Schl], capped in the near wake."""
        cfg = self.cfg
        dist = trail[:, None, 0] - points[..., 0]
        x_eff = np.maximum(dist, 0.0) + 2 * P.VANE_CHORD_M  # virtual origin two chords ahead
        cdc = (cd * P.VANE_CHORD_M)[:, None]
        depth = np.minimum(0.98 * np.sqrt(cdc / x_eff), 0.5)
        half = 0.25 * np.sqrt(x_eff * cdc) + 0.25 * P.VANE_CHORD_M * 0.1
        lateral = (points[..., 1] - trail[:, None, 1]) / half
        behind = smoothstep(dist / 0.1 + 0.5)
        return cfg.wake_strength * V * depth * np.exp(-0.693 * lateral * lateral) * behind

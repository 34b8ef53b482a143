"""A reference five-hole probe: potential flow about a sphere, for tests, examples and benchmarks.

.. math:: C_p(g) = 1 - k \\sin^2 g, \\qquad p_i = q\\, C_p(g_i) \\text{ (relative to static)},

with g_i the angle between port i's normal and the direction the flow comes from. Potential flow
gives k = 9/4; fitted to the real Aeroprobe files of shared/data/aeroprobe, k about 2.0 and a
cone angle of about 29 deg bring the rms error in Cp to about 0.02 (docs/references.md,
"Five-hole probe"). Ports follow tusk's conventions: 1 centre, 2 upper, 3 lower, 4 left,
5 right seen from behind; positive alpha (flow from below) raises port 3, positive beta (flow
from the right) raises port 5.

:func:`synthetic_calibration_runs` writes small calibration runs in the run format (holds at
grid points with moves between them, noise, optional upwash and a crude gust disturbance of
probe 0) so the in-vivo calibration can be exercised without the virtual tunnel.
"""

from __future__ import annotations

import numpy as np

from ..runs import PROBE_PORTS, RIG_ATTITUDE, TIME, TUNNEL_SPEED, Run

K_SPHERE = 2.0  # fitted to the Aeroprobe files (docs/references.md); potential flow: 9/4
CONE_DEG = 29.0  # [deg] outer port cone angle, same source
RHO_KGM3 = 1.2  # [kg/m^3] default air density of the synthetic runs


def port_normals(cone_deg: float = CONE_DEG) -> np.ndarray:
    """(5, 3) unit normals of ports 1..5 in body axes FRD (x forward, y right, z down)."""
    c, s = np.cos(np.radians(cone_deg)), np.sin(np.radians(cone_deg))
    return np.array([[1, 0, 0], [c, 0, -s], [c, 0, s], [c, -s, 0], [c, s, 0]], dtype=float)


def sphere_pressures_pa(
    alpha_deg, beta_deg, q_pa, *, k: float = K_SPHERE, cone_deg: float = CONE_DEG, cp_offsets=None
) -> np.ndarray:
    """(N, 5) port pressures relative to static [Pa] for flow angles [deg] and q [Pa].

    ``cp_offsets`` (5,) adds a per-port Cp offset (real probes differ by 0.01-0.02 in Cp at zero
    angle, docs/references.md).
    """
    a = np.radians(np.atleast_1d(np.asarray(alpha_deg, dtype=float)))
    b = np.radians(np.atleast_1d(np.asarray(beta_deg, dtype=float)))
    d = np.stack([np.cos(a) * np.cos(b), np.sin(b), np.sin(a) * np.cos(b)], axis=-1)
    cos_g = np.clip(d @ port_normals(cone_deg).T, -1.0, 1.0)
    cp = 1.0 - k * (1.0 - cos_g**2)
    if cp_offsets is not None:
        cp = cp + np.asarray(cp_offsets, dtype=float)
    return np.asarray(q_pa, dtype=float).reshape(-1, 1) * cp


def synthetic_calibration_runs(
    *,
    speeds_mps=(8.0, 10.0, 12.0),
    angles_deg=(-10, -5, 0, 5, 10),
    hold_s: float = 1.0,
    move_s: float = 0.3,
    rate_hz: float = 50.0,
    noise_pa: float = 0.5,
    upwash=(0.1, 0.1),
    gust: bool = False,
    gust_amplitude_deg: float = 3.0,
    seed: int = 0,
) -> list[Run]:
    """One calibration run per speed: the rig visits the alpha x beta grid, holding each point.

    Parameters
    ----------
    speeds_mps : tunnel speeds, one run each.
    angles_deg : grid values of both alpha and beta.
    hold_s, move_s : hold and move durations [s]; moves interpolate the attitude linearly.
    rate_hz : sample rate [Hz].
    noise_pa : rms sensor noise per port [Pa].
    upwash : per-probe fraction of rig alpha added at the probe (wing upwash, about 10 %).
    gust : add a gust disturbance: probe 0 sees a flow-angle oscillation of
        ``gust_amplitude_deg`` (it sits near the vane), probe 1 a fifth of it.
    seed : noise and probe asymmetry seed.
    """
    rng = np.random.default_rng(seed)
    offsets = [rng.normal(0.0, 0.01, 5) for _ in range(2)]
    grid = [(a, b) for a in angles_deg for b in angles_deg]
    dt = 1.0 / rate_hz
    runs = []
    for speed in speeds_mps:
        alpha, beta = [], []
        prev = grid[0]
        for point in grid:
            n_move = int(round(move_s * rate_hz))
            frac = np.arange(1, n_move + 1) / max(n_move, 1)
            alpha += list(prev[0] + (point[0] - prev[0]) * frac)
            beta += list(prev[1] + (point[1] - prev[1]) * frac)
            n_hold = int(round(hold_s * rate_hz))
            alpha += [float(point[0])] * n_hold
            beta += [float(point[1])] * n_hold
            prev = point
        alpha, beta = np.array(alpha), np.array(beta)
        t = np.arange(len(alpha)) * dt
        q = 0.5 * RHO_KGM3 * speed**2
        data = {TIME: t}
        for probe in (0, 1):
            a_local = alpha * (1.0 + upwash[probe])
            b_local = beta.copy()
            if gust:
                amp = gust_amplitude_deg * (1.0 if probe == 0 else 0.2)
                a_local = a_local + amp * np.sin(2 * np.pi * 1.3 * t)
                b_local = b_local + 0.5 * amp * np.sin(2 * np.pi * 0.7 * t + 1.0)
            p = sphere_pressures_pa(a_local, b_local, q, cp_offsets=offsets[probe])
            p = p + rng.normal(0.0, noise_pa, p.shape)
            for i in range(5):
                data[PROBE_PORTS[5 * probe + i]] = p[:, i]
        data[TUNNEL_SPEED] = np.full(len(t), float(speed))
        data[RIG_ATTITUDE[0]] = alpha
        data[RIG_ATTITUDE[1]] = beta
        data["air_density_kgm3"] = np.full(len(t), RHO_KGM3)
        data["gust_yaw_deg"] = 20.0 * np.sin(2 * np.pi * 0.5 * t) if gust else np.zeros(len(t))
        name = f"cal_v{int(round(speed)):02d}_{'gust' if gust else 'clean'}"
        runs.append(
            Run(
                data,
                {
                    "role": "calibration",
                    "tunnel_speed_mps": float(speed),
                    "gust": gust,
                    "name": name,
                    "sample_rate_hz": rate_hz,
                },
            )
        )
    return runs

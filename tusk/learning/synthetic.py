"""A small analytic campaign, independent of the virtual tunnel, for tests and benchmarks.

The plant is exactly control-affine, y = A(o) + B(o) u, with strip-like lift per wing half
(geometry and derivatives of the Ultra Stick 25e, docs/references.md, from UASLab/OpenFlight
``UltraStick25e_config.m``), a gust that raises the local angle of attack of the right wing only,
and seven wing taps on the right wing that respond to the local angle *and* to the right
flaperon directly: the confounding the paper describes, which lets an unconstrained affine model
explain part of the right flaperon's effect through the taps. Without gust the flaperon columns
of B are exact mirrors (r = B[:, la] + s B[:, ra] = 0); the gust breaks that a little, as a real
tunnel does.

The probes follow a linear five-hole model, ``p1 = q``, ``p2, p3 = q (1/2 +- k alpha)``,
``p4, p5 = q (1/2 -+ k beta)`` with ``k`` per degree, and :class:`LinearProbeCalibration` is its
exact inverse, so tests can stand in for a fitted calibration with it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..persist import load_arrays, save_arrays
from ..runs import CONTROLS, DENSITY, PROBE_PORTS, TAPS, TIME, TUNNEL_SPEED, WRENCH, Campaign, Run

CALIBRATION_KIND = "tusk.synthetic-probe-calibration"
K_PER_DEG = 0.02
RHO_KGM3 = 1.2

# Ultra Stick 25e (docs/references.md: UASLab/OpenFlight UltraStick25e_config.m), per radian.
S_M2, SPAN_M, CHORD_M = 0.3097, 1.27, 0.25
CL0, CL_ALPHA, CL_FLAPERON, CL_DE = 0.1086, 4.58, 0.608, 0.0983
CD0, K_DRAG = 0.0434, 0.0815
CM0, CM_ALPHA, CM_DE = -0.0278, -0.723, -0.849
CY_BETA, CY_DR, CL_BETA, CN_BETA, CN_DR = -0.489, 0.191, -0.0545, 0.0723, -0.181
Y_ARM_M, X_ARM_M, YAW_ARM_M = 0.35, 0.05, 0.05  # flaperon lift: roll, pitch, adverse-yaw arms

# Tap pressure coefficients: Cp = a + b alpha_R + c delta_R (alpha, delta in rad), right wing.
_TAP_A = np.array([-0.9, -0.5, -0.2, 0.4, -0.8, -0.45, 0.35])
_TAP_B = np.array([-5.0, -2.5, -1.0, 2.5, -4.5, -2.2, 2.2])
_TAP_C = np.array([-0.6, -0.9, -1.3, 0.7, -0.5, -0.8, 0.6])


class LinearProbeCalibration:
    """Exact inverse of the synthetic probe model: ``flow(p (N, 10), rho (N,)) -> (N, 6)``."""

    def __init__(self, k_per_deg: float = K_PER_DEG) -> None:
        self.k_per_deg = float(k_per_deg)

    def flow(self, pressures_pa: np.ndarray, rho_kgm3: np.ndarray) -> np.ndarray:
        p = np.asarray(pressures_pa, dtype=float).reshape(-1, 10)
        rho = np.broadcast_to(np.asarray(rho_kgm3, dtype=float), (len(p),))
        out = np.empty((len(p), 6))
        for j in (0, 1):
            p1, p2, p3, p4, p5 = p[:, 5 * j : 5 * j + 5].T
            q = np.maximum(p1, 1e-9)
            out[:, 3 * j] = np.sqrt(2.0 * q / rho)
            out[:, 3 * j + 1] = (p2 - p3) / (2 * self.k_per_deg * q)
            out[:, 3 * j + 2] = (p5 - p4) / (2 * self.k_per_deg * q)
        return out

    def save(self, path: str | Path) -> Path:
        return save_arrays(
            path, {"k_per_deg": np.array([self.k_per_deg])}, {}, kind=CALIBRATION_KIND
        )


def load_linear_calibration(path: str | Path) -> LinearProbeCalibration:
    arrays, _ = load_arrays(path, kind=CALIBRATION_KIND)
    return LinearProbeCalibration(float(arrays["k_per_deg"][0]))


def _probe(q: np.ndarray, alpha_deg: np.ndarray, beta_deg: np.ndarray) -> np.ndarray:
    k = K_PER_DEG
    return np.column_stack(
        [
            q,
            q * (0.5 + k * alpha_deg),
            q * (0.5 - k * alpha_deg),
            q * (0.5 - k * beta_deg),
            q * (0.5 + k * beta_deg),
        ]
    )


def _smooth(rng: np.random.Generator, t: np.ndarray, amplitude: float, f_hz=(0.05, 0.4), n=3):
    """A sum of ``n`` sinusoids with random frequencies and phases, peak about ``amplitude``."""
    f = rng.uniform(*f_hz, size=n)
    phase = rng.uniform(0, 2 * np.pi, size=n)
    return amplitude / n * np.sin(2 * np.pi * f[None, :] * t[:, None] + phase).sum(axis=1) * 1.5


def plant(V_mps, alpha_deg, beta_deg, gust_deg, u_deg, *, tap_confounding: float = 1.0):
    """The synthetic plant: wrench (N, 6) and wing taps (N, 7) [Pa], and its exact A and B.

    Returns ``(y, taps, A, B)`` with y = A + B u exactly.
    """
    q = 0.5 * RHO_KGM3 * np.asarray(V_mps) ** 2
    a_l, a_r = np.radians(alpha_deg), np.radians(alpha_deg + gust_deg)
    beta = np.radians(beta_deg)
    cl_l = CL0 + CL_ALPHA * a_l - 1.5 * a_l**3
    cl_r = CL0 + CL_ALPHA * a_r - 1.5 * a_r**3
    half = 0.5 * q * S_M2
    lift_l, lift_r = half * cl_l, half * cl_r
    cl_avg = 0.5 * (cl_l + cl_r)
    A = np.column_stack(
        [
            -q * S_M2 * (CD0 + K_DRAG * (cl_avg - 0.23) ** 2),
            q * S_M2 * CY_BETA * beta,
            -(lift_l + lift_r),
            q * S_M2 * SPAN_M * CL_BETA * beta + (lift_l - lift_r) * Y_ARM_M,
            q * S_M2 * CHORD_M * (CM0 + CM_ALPHA * 0.5 * (a_l + a_r)),
            q * S_M2 * SPAN_M * CN_BETA * beta,
        ]
    )
    deg = np.pi / 180
    # lift per degree of trailing-edge-down flaperon on each side, fading with local alpha
    dl_l = half * CL_FLAPERON * deg * (1 - 0.8 * a_l**2)
    dl_r = half * CL_FLAPERON * deg * (1 - 0.8 * a_r**2)

    def effect(dl, cl, side):  # wrench per unit TE-down deflection of one side
        cx = 2 * K_DRAG * (cl - 0.23) * dl  # induced drag of the extra lift
        return np.column_stack(
            [
                -cx,
                -side * 0.02 * dl,
                -dl,
                side * Y_ARM_M * dl,
                -X_ARM_M * dl,
                -side * YAW_ARM_M * dl,
            ]
        )

    n = len(q)
    B = np.zeros((n, 6, 4))
    B[:, :, 0] = effect(dl_l, cl_l, +1)  # d_la > 0: left trailing edge down
    B[:, :, 1] = -effect(dl_r, cl_r, -1)  # d_ra > 0: right trailing edge up
    B[:, 2, 2] = -q * S_M2 * CL_DE * deg
    B[:, 4, 2] = q * S_M2 * CHORD_M * -abs(CM_DE) * deg
    B[:, 1, 3] = q * S_M2 * CY_DR * deg
    B[:, 5, 3] = q * S_M2 * SPAN_M * CN_DR * deg
    u = np.asarray(u_deg, dtype=float)
    y = A + np.einsum("nij,nj->ni", B, u)
    delta_r = np.radians(-u[:, 1])  # right trailing-edge-down deflection
    taps = q[:, None] * (
        _TAP_A + _TAP_B * a_r[:, None] + tap_confounding * _TAP_C * delta_r[:, None]
    )
    return y, taps, A, B


def synthetic_run(
    rng: np.random.Generator,
    *,
    speed_mps: float,
    role: str,
    stage: str = "I",
    duration_s: float = 30.0,
    rate_hz: float = 50.0,
    name: str,
    tap_confounding: float = 1.0,
    u_amplitude_deg: float = 15.0,
) -> Run:
    """One run of the synthetic plant (stage I: alpha, beta, gust sweep; II: holds, gust on)."""
    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    n = len(t)
    if stage == "II":
        alpha = np.full(n, rng.uniform(-6, 8)) + _smooth(rng, t, 0.3, (0.5, 2.0))
        beta = np.full(n, rng.uniform(-5, 5)) + _smooth(rng, t, 0.3, (0.5, 2.0))
    else:
        alpha = 1.0 + _smooth(rng, t, 7.0)
        beta = _smooth(rng, t, 5.0)
    gust = _smooth(rng, t, 2.5, (0.2, 1.5))
    V = speed_mps * (1 + 0.01 * _smooth(rng, t, 1.0, (0.1, 1.0)))
    u = np.column_stack([_smooth(rng, t, u_amplitude_deg, (0.1, 1.0), n=4) for _ in CONTROLS])
    y, taps, _, _ = plant(V, alpha, beta, gust, u, tap_confounding=tap_confounding)
    q = 0.5 * RHO_KGM3 * V**2
    p0 = _probe(q, alpha + 0.6 * gust, beta)  # probe 0, right tip, sees part of the gust
    p1 = _probe(q, alpha, beta)
    noise = lambda shape, s: rng.normal(0.0, s, size=shape)  # noqa: E731
    data = {TIME: t}
    pressures = np.hstack([p0, p1]) + noise((n, 10), 0.3)
    data.update({c: pressures[:, i] for i, c in enumerate(PROBE_PORTS)})
    data.update({c: taps[:, i] + noise(n, 0.5) for i, c in enumerate(TAPS)})
    data.update({c: u[:, i] for i, c in enumerate(CONTROLS)})
    y_noise = np.array([0.05, 0.05, 0.08, 0.005, 0.005, 0.005])
    data.update({c: y[:, i] + noise(n, y_noise[i]) for i, c in enumerate(WRENCH)})
    data[TUNNEL_SPEED] = np.full(n, float(speed_mps))
    data[DENSITY] = np.full(n, RHO_KGM3)
    meta = {"name": name, "role": role, TUNNEL_SPEED: speed_mps, "stage": stage}
    return Run(data, meta)


def synthetic_campaign(
    *,
    seed: int = 0,
    n_training: int = 8,
    speeds=(7, 9, 10, 14),
    train_speed_mps: float = 10.0,
    duration_s: float = 30.0,
    rate_hz: float = 50.0,
    tap_confounding: float = 1.0,
) -> Campaign:
    """Training runs at ``train_speed_mps`` and one stage I and one stage II validation run per
    speed in ``speeds``. No calibration runs: use :class:`LinearProbeCalibration`."""
    rng = np.random.default_rng(seed)
    kw = dict(duration_s=duration_s, rate_hz=rate_hz, tap_confounding=tap_confounding)
    runs = [
        synthetic_run(
            rng,
            speed_mps=train_speed_mps,
            role="training",
            stage="I" if i % 2 == 0 else "II",
            name=f"train_{i:03d}",
            **kw,
        )
        for i in range(n_training)
    ]
    for v in speeds:
        for stage in ("I", "II"):
            runs.append(
                synthetic_run(
                    rng,
                    speed_mps=v,
                    role="validation",
                    stage=stage,
                    name=f"val_v{v:02d}_stage{stage}",
                    **kw,
                )
            )
    return Campaign("synthetic", runs, {"conventions": "tusk-1", "seed": seed})

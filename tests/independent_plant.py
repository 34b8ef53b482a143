"""A small independent plant: runs in tusk's run format with one undeclared effect injected.

Its own aerodynamics (not the virtual tunnel's): a rigid wing-body on a balance with lift, drag,
side force and three moments from a few coefficients (chosen here, loosely those of a small
trainer, deliberately not the reference table), a soft cubic lift curve, five-hole probes from a
sphere-like pressure law, seven wing taps that also see the right flaperon, an AR(1)-coloured
balance with a 60 Hz first-order bandwidth, and random smooth flow and command histories. The
clean plant is affine in the controls; every effect below is what the diagnosis must find:

=====================  ====================================================================
family                 injected as
=====================  ====================================================================
actuator-dynamics      applied = backlash(lag(rate_limit(delay(command))))
sensor-dynamics        first-order tubing lag on every probe port (per-port spread +-30 %)
measurement-delay      the wrench columns shifted later by ``wrench_delay_s``
control-nonlinearity   effective deflection d (1 - c (d / 20 deg)^2)
unused-channel         ``motor_rpm`` column loading Fx (and Tz) by k (rpm / 1000)^2
periodic               a sinusoid on Fz, Tx and Ty, random phase per run
drift                  a linear tare drift per run and channel, random sign
=====================  ====================================================================

The truth goes into each run's sidecar under ``truth`` (the diagnosis never reads metadata).
Used by the tests and by ``benchmarks/diagnose_study.py``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

from tusk import runs
from tusk.effects import EFFECT_FAMILIES

FS_HZ = 200.0
S_M2, SPAN_M, CHORD_M = 0.28, 1.2, 0.24  # this plant's own geometry
RHO_KGM3 = 1.19
FAMILIES = EFFECT_FAMILIES


@dataclass
class Effects:
    """Effect parameters; the defaults are the clean plant."""

    servo_delay_s: float = 0.0
    servo_lag_s: float = 0.0
    servo_rate_dps: float = np.inf
    servo_backlash_deg: float = 0.0
    tubing_lag_s: float = 0.0
    wrench_delay_s: float = 0.0
    softening: float = 0.0  # effectiveness lost at 20 deg
    rpm_load_n: float = 0.0  # Fx load per (krpm)^2 [N]
    periodic_hz: float = 0.0
    periodic_n: float = 0.0  # amplitude on Fz [N]; Tx, Ty get scaled copies
    drift_n_per_s: float = 0.0  # Fz drift rate [N/s]; other channels scaled


def effect(family: str, strength: float = 1.0, *, seed: int = 0) -> Effects:
    """An :class:`Effects` with ``family`` at ``strength`` (1: clear, 0.5: weaker).

    The exact parameter is jittered by ``seed`` so that the diagnosis cannot learn a value.
    """
    rng = np.random.default_rng(10_000 + seed)
    j = rng.uniform(0.8, 1.25)
    s = strength * j
    if family == "none":
        return Effects()
    if family == "actuator-dynamics":
        return Effects(servo_delay_s=0.012 * s, servo_lag_s=0.045 * s)
    if family == "actuator-rate":
        return Effects(servo_rate_dps=120.0 / s)
    if family == "actuator-backlash":
        return Effects(servo_backlash_deg=2.0 * s)
    if family == "sensor-dynamics":
        return Effects(tubing_lag_s=0.030 * s)
    if family == "measurement-delay":
        return Effects(wrench_delay_s=0.040 * s)
    if family == "control-nonlinearity":
        return Effects(softening=min(0.35 * s, 0.6))
    if family == "unused-channel":
        return Effects(rpm_load_n=0.02 * s)
    if family == "periodic":
        return Effects(periodic_hz=float(rng.uniform(4.0, 11.0)), periodic_n=0.3 * s)
    if family == "drift":
        return Effects(drift_n_per_s=0.05 * s)
    raise ValueError(f"unknown family {family!r}; families are {FAMILIES}")


def _smooth_noise(rng, n, cutoff_hz, scale):
    b, a = signal.butter(2, cutoff_hz / (FS_HZ / 2))
    x = signal.filtfilt(b, a, rng.normal(size=n + 400))[200:-200]
    return scale * x / (x.std() + 1e-12)


def _commands(rng, n):
    """Four command histories [deg]: held random steps blended with smooth noise."""
    u = np.empty((n, 4))
    for j in range(4):
        holds = np.cumsum(rng.uniform(0.15, 0.8, size=n // 20 + 2) * FS_HZ).astype(int)
        levels = rng.uniform(-16, 16, size=len(holds))
        which = np.searchsorted(holds, np.arange(n), side="right")
        steps = levels[which.clip(max=len(levels) - 1)]
        b, a = signal.butter(1, 6.0 / (FS_HZ / 2))
        u[:, j] = 0.7 * signal.lfilter(b, a, steps) + _smooth_noise(rng, n, 1.5, 4.0)
    return u.clip(-22, 22)


def _servo(u_cmd, e: Effects):
    """This plant's own servo: delay, rate limit, first-order lag, backlash (a loop)."""
    n = len(u_cmd)
    dt = 1.0 / FS_HZ
    shift = e.servo_delay_s * FS_HZ
    idx = np.arange(n) - shift
    x = np.column_stack([np.interp(idx, np.arange(n), u_cmd[:, j]) for j in range(4)])
    out = np.empty_like(x)
    pos = x[0].copy()
    lagged = x[0].copy()
    shaft = x[0].copy()
    alpha = 1.0 - np.exp(-dt / e.servo_lag_s) if e.servo_lag_s > 0 else 1.0
    half = 0.5 * e.servo_backlash_deg
    for k in range(n):
        step = np.clip(x[k] - pos, -e.servo_rate_dps * dt, e.servo_rate_dps * dt)
        pos = pos + step
        lagged = lagged + alpha * (pos - lagged)
        shaft = np.where(
            lagged - shaft > half,
            lagged - half,
            np.where(shaft - lagged > half, lagged + half, shaft),
        )
        out[k] = shaft
    return out


def _probe_pressures(q, alpha_deg, beta_deg, rng, asym):
    """Five ports: centre, upper, lower, left, right; Cp = 1 - 2.1 sin^2(gamma)."""
    cone = np.deg2rad(32.0)
    a, b = np.deg2rad(alpha_deg), np.deg2rad(beta_deg)
    normals = [(0, 0), (cone, 0), (-cone, 0), (0, -cone), (0, cone)]
    cols = []
    for i, (na, nb) in enumerate(normals):
        cosg = np.cos(a - na) * np.cos(b - nb)
        cp = 1.0 - 2.1 * (1.0 - cosg**2) + asym[i]
        p = q * cp + rng.normal(scale=0.5, size=len(q))
        cols.append(np.round(p / 0.05) * 0.05)
    return cols


def _lag_columns(cols, tau_s):
    out = []
    for c, tau in zip(cols, tau_s, strict=True):
        if tau <= 0:
            out.append(c)
            continue
        a = np.exp(-1.0 / (FS_HZ * tau))
        out.append(signal.lfilter([1 - a], [1, -a], c, zi=[a * c[0]])[0])
    return out


def simulate_run(
    e: Effects,
    *,
    seed: int,
    duration_s: float = 16.0,
    role: str = "validation",
    speed_mps: float | None = None,
) -> runs.Run:
    """One run of the plant with effects ``e``; deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS_HZ)
    t = np.arange(n) / FS_HZ
    v = speed_mps if speed_mps is not None else rng.uniform(8.0, 13.0)
    speed = v * (1.0 + 0.01 * _smooth_noise(rng, n, 0.3, 1.0))
    alpha = rng.uniform(-2, 5) + _smooth_noise(rng, n, 0.5, 3.5)
    beta = _smooth_noise(rng, n, 0.4, 3.0)
    gust = _smooth_noise(rng, n, 4.0, 1.5)  # right-wing upwash [deg]
    q = 0.5 * RHO_KGM3 * speed**2
    u_cmd = _commands(rng, n)
    d = (
        _servo(u_cmd, e)
        if (
            e.servo_delay_s
            or e.servo_lag_s
            or np.isfinite(e.servo_rate_dps)
            or e.servo_backlash_deg
        )
        else u_cmd.copy()
    )
    if e.softening:
        d = d * (1.0 - e.softening * (d / 20.0) ** 2)
    la, ra, el, ru = (np.deg2rad(d[:, j]) for j in range(4))
    a_r, b_r, g_r = np.deg2rad(alpha), np.deg2rad(beta), np.deg2rad(gust)
    a_right = a_r + 0.5 * g_r
    cl = 0.12 + 4.1 * a_r - 6.0 * a_r**3 + 0.9 * g_r + 0.52 * (la + ra) + 0.28 * el * (1 - 2 * a_r)
    cd = 0.045 + 0.075 * (0.12 + 4.1 * a_r) ** 2 + 0.02 * (la - ra)
    cy = -0.45 * b_r - 0.3 * b_r * np.abs(b_r) + 0.17 * ru
    cl_roll = -0.06 * b_r + 0.11 * (la + ra) * (1 - 3 * a_right**2) + 0.05 * g_r + 0.01 * ru
    cm = -0.03 - 0.65 * a_r - 0.78 * el + 0.04 * (la + ra) - 0.1 * g_r
    cn = 0.07 * b_r - 0.16 * ru + 0.03 * (la - ra) + 0.02 * g_r
    qs = q * S_M2
    y = np.column_stack(
        [-qs * cd, qs * cy, -qs * cl, qs * SPAN_M * cl_roll, qs * CHORD_M * cm, qs * SPAN_M * cn]
    )
    rpm = 5500 + _smooth_noise(rng, n, 0.4, 1800.0)
    if e.rpm_load_n:
        load = e.rpm_load_n * (rpm / 1000.0) ** 2
        y[:, 0] += load
        y[:, 5] += 0.05 * load
    if e.periodic_n:
        phase = rng.uniform(0, 2 * np.pi)
        wave = np.sin(2 * np.pi * e.periodic_hz * t + phase)
        y[:, 2] += e.periodic_n * wave
        y[:, 3] += 0.02 * e.periodic_n * wave
        y[:, 4] += 0.015 * e.periodic_n * wave
    if e.drift_n_per_s:
        signs = rng.choice([-1.0, 1.0], size=6) * rng.uniform(0.6, 1.0, size=6)
        scale = np.array([0.3, 0.3, 1.0, 0.05, 0.03, 0.03])
        y += e.drift_n_per_s * t[:, None] * signs * scale
    # balance: 60 Hz bandwidth, AR(1)-coloured noise plus white noise
    a_bal = np.exp(-2 * np.pi * 60.0 / FS_HZ)
    y = signal.lfilter([1 - a_bal], [1, -a_bal], y, axis=0, zi=a_bal * y[:1])[0]
    noise_sd = np.array([0.02, 0.02, 0.04, 0.004, 0.003, 0.002])
    ar = signal.lfilter([1.0], [1.0, -0.93], rng.normal(size=(n, 6)), axis=0)
    ar *= np.sqrt(1 - 0.93**2)
    y = y + noise_sd * (ar + 0.5 * rng.normal(size=(n, 6)))
    if e.wrench_delay_s:
        y = np.column_stack([np.interp(t - e.wrench_delay_s, t, y[:, c]) for c in range(6)])
    # sensors
    probe_rng = np.random.default_rng(7)  # one physical pair of probes for every run
    asym = probe_rng.normal(scale=0.015, size=(2, 5))
    p0 = _probe_pressures(q, 1.1 * alpha + 0.8 * gust, beta, rng, asym[0])
    p1 = _probe_pressures(q, 1.1 * alpha, beta, rng, asym[1])
    ports = p0 + p1
    if e.tubing_lag_s:
        spread = np.random.default_rng(8).uniform(0.7, 1.3, size=10)
        ports = _lag_columns(ports, e.tubing_lag_s * spread)
    taps_a = np.array([-1.2, -0.9, -0.4, 0.6, -1.0, -0.7, 0.5])
    taps_b = np.array([-5.0, -2.5, -1.0, 2.8, -4.5, -2.2, 2.5])
    taps_c = np.array([-0.4, -0.9, -1.6, 0.7, -0.3, -0.8, 0.6])
    a_tip, a_mid = a_right + 0.1 * g_r, a_right
    taps = []
    for i in range(7):
        a_loc = a_tip if i < 4 else a_mid
        cp = taps_a[i] * 0.3 + taps_b[i] * a_loc + taps_c[i] * ra
        taps.append(q * cp + rng.normal(scale=0.6, size=n))
    data = {runs.TIME: t}
    data.update(zip(runs.PROBE_PORTS, ports, strict=True))
    data.update(zip(runs.TAPS, taps, strict=True))
    data.update(zip(runs.CONTROLS, u_cmd.T, strict=True))
    data.update(zip(runs.WRENCH, y.T, strict=True))
    data[runs.TUNNEL_SPEED] = np.round(speed, 2)
    data[runs.RIG_ATTITUDE[0]] = alpha
    data[runs.RIG_ATTITUDE[1]] = beta
    data[runs.DENSITY] = np.full(n, RHO_KGM3)
    data["motor_rpm"] = np.round(rpm)
    truth = {
        k: (None if isinstance(v, float) and not np.isfinite(v) else v)
        for k, v in asdict(e).items()
    }
    meta = {
        "role": role,
        "tunnel_speed_mps": round(float(v), 2),
        "seed": seed,
        "truth": truth,
        "sample_rate_hz": FS_HZ,
    }
    return runs.run_from_arrays(data, meta)


def simulate_campaign(
    e: Effects, *, seed: int = 0, n_train: int = 6, n_diag: int = 6, duration_s: float = 16.0
) -> runs.Campaign:
    """``n_train`` training runs and ``n_diag`` validation runs, all with effects ``e``."""
    out = []
    for i in range(n_train + n_diag):
        role = "training" if i < n_train else "validation"
        run = simulate_run(e, seed=1000 * seed + i, duration_s=duration_s, role=role)
        run.meta["name"] = f"{role[:5]}_{i:03d}"
        out.append(run)
    return runs.Campaign("independent", out, {"conventions": runs.CONVENTIONS})

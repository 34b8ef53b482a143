"""Input schedules for tunnel runs: rig motions, vane motions, control-surface excitation.

All schedules are sampled at the output rate and drawn from an explicit generator, so a run is
fully determined by its seed. The rig is a two-axis mechanism with its own dynamics: setpoints
pass through a rate limit and a well-damped second-order response (:func:`rig_response`), and
the run records the attitude it actually reached.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

RIG_RATE_DPS = 20.0  # rig slew rate [deg/s]
RIG_MODE_HZ = 1.5  # closed-loop bandwidth of the rig's position control [Hz]
RIG_DAMPING = 0.75


def rate_limit(x: np.ndarray, dt_s: float, rate: float, x0: float | None = None) -> np.ndarray:
    """Follow ``x`` with at most ``rate * dt_s`` change per sample."""
    out = np.empty(len(x))
    y = float(x[0] if x0 is None else x0)
    step = rate * dt_s
    for i, v in enumerate(x.tolist()):
        y += min(max(v - y, -step), step)
        out[i] = y
    return out


def rig_response(
    setpoint_deg: np.ndarray,
    dt_s: float,
    *,
    rate_dps: float = RIG_RATE_DPS,
    mode_hz: float = RIG_MODE_HZ,
    damping: float = RIG_DAMPING,
) -> np.ndarray:
    """Attitude [deg] reached by the rig for a setpoint schedule, at rest at its first value."""
    ref = rate_limit(np.asarray(setpoint_deg, dtype=float), dt_s, rate_dps)
    w = 2 * np.pi * mode_hz
    k = 2 / dt_s
    a0 = k * k + 2 * damping * w * k + w * w
    b = np.array([w * w, 2 * w * w, w * w]) / a0
    a = np.array([1.0, 2 * (w * w - k * k) / a0, (k * k - 2 * damping * w * k + w * w) / a0])
    zi = _steady_zi(b, a, ref[0])
    return lfilter(b, a, ref, zi=zi)[0]


def _steady_zi(b: np.ndarray, a: np.ndarray, x0: float) -> np.ndarray:
    y0 = x0 * b.sum() / a.sum()
    z1 = b[2] * x0 - a[2] * y0
    return np.array([z1 + b[1] * x0 - a[1] * y0, z1])


def hold_grid(
    points: list[tuple[float, float]], dt_s: float, *, hold_s: float, settle_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Setpoints (n, 2) for a list of (alpha, beta) held ``hold_s`` each, and a settled flag.

    The flag is 1 from ``settle_s`` after each setpoint change until the next one.
    """
    per = int(round(hold_s / dt_s))
    settle = int(round(settle_s / dt_s))
    set_points = np.repeat(np.asarray(points, dtype=float), per, axis=0)
    flag = np.tile((np.arange(per) >= settle).astype(float), len(points))
    index = np.repeat(np.arange(len(points), dtype=float), per)
    return set_points, flag, index


def serpentine(alphas, betas) -> list[tuple[float, float]]:
    """Grid points ordered row by row, alternating direction, to keep rig moves short."""
    out = []
    for i, a in enumerate(alphas):
        row = betas if i % 2 == 0 else betas[::-1]
        out += [(float(a), float(b)) for b in row]
    return out


def smooth_random(
    rng: np.random.Generator, n: int, dt_s: float, lo: float, hi: float, *, corner_hz: float
) -> np.ndarray:
    """A smooth random excursion within [lo, hi]: low-passed noise, rescaled to the range."""
    white = rng.standard_normal(n + 400)
    p = np.exp(-2 * np.pi * corner_hz * dt_s)
    x = lfilter([1 - p], [1, -p], lfilter([1 - p], [1, -p], white))[400:]
    x = (x - x.mean()) / (np.abs(x - x.mean()).max() + 1e-12)
    return lo + (hi - lo) * 0.5 * (1 + x)


def random_steps(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    amplitude: float,
    *,
    hold_s: tuple[float, float] = (0.3, 1.5),
) -> np.ndarray:
    """Piecewise-constant levels uniform in +-amplitude, each held a random time."""
    out = np.empty(n)
    i = 0
    while i < n:
        k = max(1, int(rng.uniform(*hold_s) / dt_s))
        out[i : i + k] = rng.uniform(-amplitude, amplitude)
        i += k
    return out


def multisine(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    amplitude: float,
    *,
    band_hz: tuple[float, float] = (0.1, 3.0),
    tones: int = 8,
) -> np.ndarray:
    """Sum of ``tones`` sines with random phases in a band, peak-scaled to ``amplitude``."""
    t = np.arange(n) * dt_s
    freqs = np.exp(rng.uniform(np.log(band_hz[0]), np.log(band_hz[1]), tones))
    phases = rng.uniform(0, 2 * np.pi, tones)
    x = np.sin(2 * np.pi * freqs[None, :] * t[:, None] + phases).sum(axis=1)
    return amplitude * x / (np.abs(x).max() + 1e-12)


def chirp(n: int, dt_s: float, amplitude: float, f0_hz: float, f1_hz: float) -> np.ndarray:
    """Linear frequency sweep from ``f0_hz`` to ``f1_hz``."""
    t = np.arange(n) * dt_s
    dur = max(n * dt_s, dt_s)
    return amplitude * np.sin(2 * np.pi * (f0_hz * t + 0.5 * (f1_hz - f0_hz) * t * t / dur))


def control_excitation(
    rng: np.random.Generator,
    n: int,
    dt_s: float,
    *,
    amplitude: float,
    segment_s: tuple[float, float] = (4.0, 10.0),
) -> np.ndarray:
    """Commands (n, 4) [deg] exercising every surface over its range, independently.

    Each channel is a sequence of segments, each a random-step train, a multisine, a chirp or
    a hold at a random trim, with its own amplitude up to ``amplitude``; the first segment of
    each channel is a full-amplitude step train, so every run covers the whole range.
    """
    out = np.zeros((n, 4))
    for ch in range(4):
        i = 0
        while i < n:
            k = min(n - i, max(2, int(rng.uniform(*segment_s) / dt_s)))
            first = i == 0
            amp = amplitude * (1.0 if first else rng.uniform(0.3, 1.0))
            kind = 0 if first else rng.choice(4, p=[0.4, 0.3, 0.2, 0.1])
            if kind == 0:
                seg = random_steps(rng, k, dt_s, amp)
            elif kind == 1:
                seg = multisine(rng, k, dt_s, amp)
            elif kind == 2:
                f0, f1 = sorted(rng.uniform(0.1, 4.0, 2))
                seg = chirp(k, dt_s, amp, f0, f1)
            else:
                seg = np.full(k, rng.uniform(-0.5, 0.5) * amp)
            out[i : i + k, ch] = seg
            i += k
    return np.clip(out, -amplitude, amplitude)


def vane_motion(
    rng: np.random.Generator, n: int, dt_s: float, *, yaw_deg: float, shedding: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Vane yaw [deg] and stage position [m]: oscillations, sweeps and holds, optionally with
    holds past the shedding onset (|yaw| 30-40 deg)."""
    t = np.arange(n) * dt_s
    freq = rng.uniform(0.3, 1.2)
    yaw = 0.5 * yaw_deg * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
    yaw += smooth_random(rng, n, dt_s, -0.5 * yaw_deg, 0.5 * yaw_deg, corner_hz=0.15)
    if shedding:
        holds = random_steps(rng, n, dt_s, 1.0, hold_s=(2.0, 5.0))
        bluff = np.where(np.abs(holds) > 0.55, np.sign(holds) * rng.uniform(30, 40), 0.0)
        yaw = np.where(bluff != 0, rate_limit(bluff, dt_s, 60.0), yaw)
    stage = smooth_random(rng, n, dt_s, 0.0, 0.15, corner_hz=0.1)
    return rate_limit(yaw, dt_s, 90.0), stage


def random_inputs(n: int, fs_hz: float, seed: int = 0):
    """A mixed schedule for tests and benchmarks: ``(u (n, 4), alpha, beta, yaw, stage)``.

    Every surface excited over +-20 deg, the rig sweeping alpha -4..10 and beta -6..6 deg, the
    vane sweeping to 40 deg with shedding holds; deterministic from ``seed``.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fs_hz
    u = control_excitation(rng, n, dt, amplitude=20.0)
    alpha = rig_response(smooth_random(rng, n, dt, -4.0, 10.0, corner_hz=0.1), dt)
    beta = rig_response(smooth_random(rng, n, dt, -6.0, 6.0, corner_hz=0.1), dt)
    yaw, stage = vane_motion(rng, n, dt, yaw_deg=40.0, shedding=True)
    return u, alpha, beta, yaw, stage

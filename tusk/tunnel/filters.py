"""Linear filters and delay lines that carry their state across blocks of samples.

Every dynamic element of the tunnel that is linear (unsteady lift, tubing, balance, turbulence,
coloured noise) is a :class:`FilterBank`: one biquad per channel in direct form II transposed,
the same recursion :func:`scipy.signal.lfilter` runs. A long block goes through ``lfilter``
(grouped by coefficients), a short block (a closed-loop step) through a small loop over time
that repeats the same arithmetic, so a run advanced sample by sample matches the same run
advanced in one block to rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

_SHORT_BLOCK = 16  # below this many samples the explicit loop beats lfilter's call overhead


def first_order_lag(tau_s, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Biquad rows (b, a) of ``y[k] = p y[k-1] + (1 - p) x[k]``, ``p = exp(-dt / tau)``.

    The exact step response of the lag ``tau dy/dt = x - y`` sampled at ``dt`` for an input
    that steps at the start of each interval. ``tau_s = 0`` gives a pass-through.
    """
    tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
    pole = np.where(tau > 0, np.exp(-dt_s / np.maximum(tau, 1e-300)), 0.0)
    zeros = np.zeros_like(pole)
    b = np.stack([1.0 - pole, zeros, zeros], axis=1)
    a = np.stack([np.ones_like(pole), -pole, zeros], axis=1)
    return b, a


def second_order_lowpass(
    freq_hz: float, damping: float, dt_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Biquad (b, a) of a unit-gain second-order low-pass (bilinear with pre-warping)."""
    w = 2 * np.pi * freq_hz
    k = w / np.tan(w * dt_s / 2)
    a0 = k * k + 2 * damping * w * k + w * w
    b = np.array([w * w, 2 * w * w, w * w]) / a0
    a = np.array([a0, 2 * (w * w - k * k), k * k - 2 * damping * w * k + w * w]) / a0
    return b[None, :], a[None, :]


class FilterBank:
    """Independent biquads on C channels, state carried between calls of :meth:`run`.

    Parameters
    ----------
    b, a : (C, 3) or (1, 3) coefficient rows (``a[:, 0] == 1``); one row applies to every
        channel.
    channels : number of channels C.
    """

    def __init__(self, b: np.ndarray, a: np.ndarray, channels: int) -> None:
        b = np.broadcast_to(np.asarray(b, dtype=float), (channels, 3)).copy()
        a = np.broadcast_to(np.asarray(a, dtype=float), (channels, 3)).copy()
        self.b, self.a = b, a
        self.channels = channels
        self.z = None  # (2, C) DF2T state; None until the first input sets steady state
        rows = np.concatenate([b, a], axis=1)
        _, group = np.unique(rows, axis=0, return_inverse=True)
        groups = [np.flatnonzero(group.ravel() == g) for g in range(group.max() + 1)]
        # a group of consecutive channels is filtered through a view, without copies
        self._groups = [
            slice(g[0], g[-1] + 1) if g[-1] - g[0] + 1 == len(g) else g for g in groups
        ]
        self._first_order = not (b[:, 1:].any() or a[:, 2].any())
        self._b0, self._b1, self._b2 = b[:, 0].copy(), b[:, 1].copy(), b[:, 2].copy()
        self._a1, self._a2 = a[:, 1].copy(), a[:, 2].copy()
        self._neg_a1 = -self._a1

    def reset(self, *, zero: bool = False) -> None:
        """Forget the state: the next input starts the filter at its steady state, or at rest
        (zero state) with ``zero=True`` (noise shapers)."""
        self.z = np.zeros((2, self.channels)) if zero else None

    def _steady_state(self, x0: np.ndarray) -> np.ndarray:
        """DF2T state that holds the output at the DC response to a constant ``x0``."""
        b, a = self.b, self.a
        gain = b.sum(axis=1) / a.sum(axis=1)
        y0 = gain * x0
        z1 = b[:, 2] * x0 - a[:, 2] * y0
        z0 = z1 + b[:, 1] * x0 - a[:, 1] * y0
        return np.stack([z0, z1])

    def run(self, x: np.ndarray) -> np.ndarray:
        """Filter a block ``x`` of shape (n, C); returns (n, C)."""
        if self.z is None:
            self.z = self._steady_state(x[0])
        if len(x) < _SHORT_BLOCK:
            return self._loop(x)
        if len(self._groups) == 1:
            y, self.z = lfilter(self.b[0], self.a[0], x, axis=0, zi=self.z)
            return y
        y = np.empty_like(x)
        for idx in self._groups:
            first = idx.start if isinstance(idx, slice) else idx[0]
            b, a = self.b[first], self.a[first]
            y[:, idx], zf = lfilter(b, a, x[:, idx], axis=0, zi=self.z[:, idx])
            self.z[:, idx] = zf
        return y

    def _loop(self, x: np.ndarray) -> np.ndarray:
        """The DF2T recursion of lfilter, sample by sample (same operations, same order)."""
        y = np.empty_like(x)
        z = self.z
        if self._first_order:  # z1 stays 0; z0 = 0 + x * 0 - y * a1 = y * (-a1) exactly
            b0, neg_a1, z0 = self._b0, self._neg_a1, z[0]
            for k in range(len(x)):
                yk = z0 + b0 * x[k]
                z0 = yk * neg_a1
                y[k] = yk
            z[0] = z0
            return y
        b0, b1, b2, a1, a2 = self._b0, self._b1, self._b2, self._a1, self._a2
        z0, z1 = z[0], z[1]
        for k in range(len(x)):
            xk = x[k]
            yk = z0 + b0 * xk
            z0 = z1 + xk * b1 - yk * a1
            z1 = xk * b2 - yk * a2
            y[k] = yk
        z[0], z[1] = z0, z1
        return y


def ar1(time_s: float, dt_s: float, channels: int) -> FilterBank:
    """Unit-variance AR(1) shaper for white noise, correlation time ``time_s``, at rest."""
    rho = float(np.exp(-dt_s / time_s))
    bank = FilterBank([[np.sqrt(1 - rho * rho), 0, 0]], [[1, -rho, 0]], channels)
    bank.reset(zero=True)
    return bank


class History:
    """The last samples of a multichannel signal on the physics clock, for delayed reads.

    ``read(t_s)`` interpolates linearly between the stored samples at times ``k dt``; a time
    before the first sample returns the first sample (the signal is taken as steady before).
    """

    def __init__(self, channels: int, dt_s: float, span_s: float) -> None:
        self.dt = dt_s
        self.keep = int(np.ceil(span_s / dt_s)) + 3
        self.values = np.zeros((0, channels))
        self.first_index = 0  # global physics index of values[0]

    def reset(self) -> None:
        self.values = self.values[:0]
        self.first_index = 0

    def extend(self, values: np.ndarray, first_index: int) -> None:
        """Append (n, C) samples whose first one is at global physics index ``first_index``."""
        if len(self.values) == 0:
            self.first_index = first_index - 1
            self.values = values[:1]
        self.values = np.concatenate([self.values, values])
        drop = len(self.values) - self.keep - len(values)
        if drop > 0:
            self.values = self.values[drop:]
            self.first_index += drop

    def read(self, t_s: np.ndarray) -> np.ndarray:
        """Values at times ``t_s`` (m,), linearly interpolated; returns (m, C)."""
        pos = np.asarray(t_s, dtype=float) / self.dt - self.first_index
        pos = np.minimum(np.maximum(pos, 0.0), len(self.values) - 1.0)
        lo = np.minimum(np.floor(pos).astype(int), len(self.values) - 2)
        lo = np.maximum(lo, 0)
        frac = (pos - lo)[:, None]
        hi = np.minimum(lo + 1, len(self.values) - 1)
        return self.values[lo] * (1.0 - frac) + self.values[hi] * frac

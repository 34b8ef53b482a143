"""The six-axis force balance: sting mode, sample clock, stream delay, zero and noise.

The load on the balance (aerodynamic wrench plus any undeclared load) passes through the
model-on-sting mode (a unit-gain second-order low-pass), is sampled by the balance's own clock
(the reading at an output instant is the latest balance sample), optionally delayed against the
other streams (the ``measurement_delay`` family), and gets its zero shift (drift, temperature)
and noise (white plus a coloured share, as a real transducer's is).
"""

from __future__ import annotations

import numpy as np

from .filters import FilterBank, History, ar1, second_order_lowpass

MAX_DELAY_S = 1.0


class BalanceModel:
    """Balance state, advanced block by block.

    Parameters
    ----------
    config : :class:`~tusk.tunnel.config.TunnelConfig`; ``dt_s`` physics step [s];
    ``dt_out_s`` output period [s]; ``rng_white``, ``rng_colored`` : generators for the noise.
    """

    def __init__(self, config, dt_s: float, dt_out_s: float, rng_white, rng_colored) -> None:
        bal = config.balance
        self.cfg = bal
        self.dt = dt_s
        md = config.measurement_delay
        self.delay_s = md.strength * md.delay_s if md.enabled else 0.0
        self.tick_s = 1.0 / bal.sample_rate_hz
        self.mode = (
            FilterBank(*second_order_lowpass(bal.mode_hz, bal.damping, dt_s), 6)
            if bal.bandwidth
            else None
        )
        self.history = History(6, dt_s, self.delay_s + self.tick_s + 4 * dt_s)
        std = np.asarray(bal.noise_std, dtype=float)
        self.white_std = std * np.sqrt(1.0 - bal.colored_share)
        self.colored_std = std * np.sqrt(bal.colored_share)
        self.rng_white, self.rng_colored = rng_white, rng_colored
        self.colored = ar1(bal.colored_time_s, dt_out_s, 6)
        self.reset()

    def reset(self) -> None:
        if self.mode is not None:
            self.mode.reset()
        self.history.reset()
        self.colored.reset(zero=True)

    def measure(
        self, load: np.ndarray, k0: int, t_out: np.ndarray, zero: np.ndarray
    ) -> np.ndarray:
        """Readings (n, 6) at output times ``t_out`` from physics-step loads (N, 6) from k0+1."""
        filtered = self.mode.run(load) if self.mode is not None else load
        self.history.extend(filtered, k0 + 1)
        ticks = np.floor(t_out / self.tick_s + 1e-9) * self.tick_s
        reading = self.history.read(ticks - self.delay_s) + zero
        if self.cfg.noise:
            reading = reading + self._noise(len(t_out))
        return reading

    def _noise(self, n: int) -> np.ndarray:
        white = self.rng_white.standard_normal((n, 6)) * self.white_std
        colored = self.colored.run(self.rng_colored.standard_normal((n, 6))) * self.colored_std
        return white + colored

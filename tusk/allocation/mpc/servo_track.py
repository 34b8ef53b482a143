"""The MPC's knowledge of the servos between ticks: the delay line and the estimated position.

Nothing measures the surfaces in the loop (the frames carry pressures, not servo positions), so
the MPC runs its servo model open loop on the commands it sent: :class:`ServoTrack` keeps the
commands of the last ``delay_s`` (piecewise constant over each tick, any tick length) and the
lagged, rate-limited servo position that they produce, sub-stepped at most
:data:`MAX_SUBSTEP_S` (the virtual tunnel's physics step) so the rate clip acts as in the servo.
"""

from __future__ import annotations

import math

import numpy as np

from ..servo import ServoModel

MAX_SUBSTEP_S = 0.0025  # [s], the tunnel's physics step


class ServoTrack:
    """The command history and the servo position estimate, for ``n`` identical servos."""

    def __init__(self, servo: ServoModel, n: int) -> None:
        self.servo = servo
        self.n = n
        self.reset(np.zeros(n))

    def reset(self, u_deg: np.ndarray) -> None:
        """Servos at rest at ``u_deg``, the delay line full of it; the clock at 0."""
        u = np.array(u_deg, dtype=float)
        self.t_s = 0.0
        self.x = u.copy()
        self._starts = [-math.inf]  # segment start times [s], increasing
        self._values = [u]  # the command held from each start

    def _command_at(self, t: float) -> np.ndarray:
        i = len(self._starts) - 1
        while i > 0 and self._starts[i] > t:
            i -= 1
        return self._values[i]

    def advance(self, u_deg: np.ndarray, dt_s: float) -> None:
        """Send ``u_deg`` for ``dt_s`` [s]: the servos move under the delayed commands."""
        self._starts.append(self.t_s)
        self._values.append(np.array(u_deg, dtype=float))
        t0, t1 = self.t_s, self.t_s + max(0.0, dt_s)
        delay, lag, rate = self.servo.delay_s, self.servo.lag_s, self.servo.rate_dps
        # breakpoints of the delayed command inside (t0, t1), then sub-steps of MAX_SUBSTEP_S
        cuts = [t0] + [s + delay for s in self._starts[1:] if t0 < s + delay < t1] + [t1]
        x = self.x
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            target = self._command_at(a - delay + 1e-12)
            m = max(1, math.ceil((b - a) / MAX_SUBSTEP_S - 1e-9))
            ell = (b - a) / m
            gain = 1.0 - math.exp(-ell / lag) if lag > 0 else 1.0
            step = rate * ell
            for _ in range(m):
                x = x + np.clip(gain * (target - x), -step, step)
        self.x = x
        self.t_s = t1
        # drop segments that ended before now - delay (keep the one in effect then)
        horizon = t1 - delay - 1e-12
        while len(self._starts) > 1 and self._starts[1] <= horizon:
            self._starts.pop(0)
            self._values.pop(0)

    def cell_inputs(self, h_s: float, n_cells: int) -> np.ndarray:
        """(n_cells, n): the part of the delayed command of cells ``[k h, (k + 1) h)`` from now
        that was already sent, averaged over the cell (the rest is the plan's)."""
        if n_cells == 0:
            return np.zeros((0, self.n))
        delay, now = self.servo.delay_s, self.t_s
        starts = self._starts
        ends = [*starts[1:], now]
        weights = [[0.0] * len(starts) for _ in range(n_cells)]  # floats: faster than numpy
        for k in range(n_cells):
            lo = now + k * h_s - delay
            hi = min(now + (k + 1) * h_s - delay, now)
            row = weights[k]
            for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
                a, b = (lo if lo > s else s), (hi if hi < e else e)
                if b > a:
                    row[i] = (b - a) / h_s
        return np.array(weights) @ np.array(self._values)

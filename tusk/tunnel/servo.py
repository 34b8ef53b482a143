"""Servo model: position limit, transport delay, deadband, rate-limited lag and backlash.

Per channel and physics step: the command is clamped to the position limit, delayed by a whole
number of steps, the motor moves toward it as a first-order lag (exact exponential step)
clipped to the rate limit unless the error is inside the deadband, and the surface follows the
motor through a backlash gap. Defaults are the UMN servo model (30 ms lag, 20 ms delay,
150 deg/s, +-25 deg, 1 deg hysteresis) with a hobby-servo deadband (0.2-1.4 deg).

The loop is plain Python over floats: four channels and a few floating-point operations per
step are faster so than through numpy, and the servo is the only nonlinear recursion.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ServoParams:
    """Servo parameters (already scaled by the effect strength).

    Attributes
    ----------
    limit_deg : position limit, symmetric [deg].
    dynamic : False: an ideal servo (only the position limit).
    delay_s, lag_s, rate_dps, deadband_deg, backlash_deg : the dynamics.
    """

    limit_deg: float
    dynamic: bool
    delay_s: float = 0.0
    lag_s: float = 0.0
    rate_dps: float = math.inf
    deadband_deg: float = 0.0
    backlash_deg: float = 0.0


class Servos:
    """Four servos [d_la, d_ra, d_el, d_ru] advanced block by block on the physics clock."""

    def __init__(self, params: ServoParams, dt_s: float) -> None:
        self.p = params
        self.dt = dt_s
        self.delay_steps = int(round(params.delay_s / dt_s)) if params.dynamic else 0
        self.decay = math.exp(-dt_s / params.lag_s) if params.lag_s > 0 else 0.0
        self.max_step = params.rate_dps * dt_s
        self.reset(np.zeros(4))

    def reset(self, position_deg) -> None:
        """Put every servo at rest at ``position_deg`` (4,), the delay line full of it."""
        lim = self.p.limit_deg
        pos = [min(max(float(v), -lim), lim) for v in position_deg]
        self.motor = list(pos)
        self.surface = list(pos)
        self.queue = [deque([v] * self.delay_steps) for v in pos]

    def run(self, command_deg: np.ndarray) -> np.ndarray:
        """Applied surface deflections (n, 4) [deg] for commands (n, 4) held per physics step."""
        lim = self.p.limit_deg
        cmd = np.minimum(np.maximum(command_deg, -lim), lim)
        if not self.p.dynamic:
            if len(cmd):
                self.motor = list(cmd[-1])
                self.surface = list(cmd[-1])
            return cmd
        out = np.empty_like(cmd)
        half_db = 0.5 * self.p.deadband_deg
        half_bl = 0.5 * self.p.backlash_deg
        gain = 1.0 - self.decay
        step = self.max_step
        columns = cmd.T.tolist()
        for ch in range(4):
            queue = self.queue[ch]
            motor, surface = self.motor[ch], self.surface[ch]
            col = columns[ch]
            res = [0.0] * len(col)
            for k, c in enumerate(col):
                if queue:
                    queue.append(c)
                    c = queue.popleft()
                err = c - motor
                if err > half_db or err < -half_db:
                    move = gain * err
                    if move > step:
                        move = step
                    elif move < -step:
                        move = -step
                    motor += move
                if motor - surface > half_bl:
                    surface = motor - half_bl
                elif surface - motor > half_bl:
                    surface = motor + half_bl
                res[k] = surface
            self.motor[ch], self.surface[ch] = motor, surface
            out[:, ch] = res
        return np.minimum(np.maximum(out, -lim), lim)

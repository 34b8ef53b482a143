"""The servo model on the MPC grid: what the commands of the horizon do to the surfaces.

On a grid of ``h = mpc.dt_s`` the servo of :class:`~tusk.allocation.servo.ServoModel` is a pure
delay ``delay_s = (D + phi) h`` followed by a first-order lag ``a = exp(-h / lag_s)`` (the rate
limit is a constraint, the backlash is left out: it is not linear). Over cell ``k`` (time
``[k h, (k + 1) h)`` from now) the lag is driven by the cell average of the delayed command,

.. math::

    v_k = \\varphi\\, c_{k-D-1} + (1 - \\varphi)\\, c_{k-D},
    \\qquad x_{k+1} = a\\, x_k + (1 - a)\\, v_k ,

where ``c_j`` for ``j >= 0`` are the planned commands and for ``j < 0`` the commands already
sent (the delay line). The lag is exact for an input held over the cell. The dynamics are the
same for every surface and linear, so the states (servo positions ``x_1..x_N`` and the delay
line) are eliminated: ``x = T c + x_free`` with a constant (N, N) matrix ``T`` per channel, and
the free response ``x_free`` from the current servo position ``x_0`` and the delay line, the
only per-tick quantities. The servo's rate limit bounds each predicted move,
``|x_{k+1} - x_k| = (1 - a) |v_k - x_k| <= rate h``, rows ``G c + g_free`` with a constant
``G``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..servo import MpcSettings, ServoModel


@dataclass(frozen=True, eq=False)
class ServoPrediction:
    """The constant prediction matrices of one (settings, servo) pair, per channel.

    Attributes
    ----------
    n_steps : horizon N.
    dt_s : grid step h [s].
    decay : the lag's ``a`` per grid step (0 without lag).
    T : (N, N) ``x_{1..N}`` from the planned commands ``c_0..c_{N-1}``.
    L_fixed : (N, K) ``x_{1..N}`` from the delay line's cell inputs ``v_0..v_{K-1}`` (the part
        of those cells' inputs already sent), ``K = ceil(delay / h)`` (0 without delay).
    decay_pow : (N,) ``a^k``, ``x_free = decay_pow x_0 + L_fixed v_fixed``.
    rate_rows : indices k of the cells whose move is constrained (those driven by a plan).
    G_rate : (len(rate_rows), N) the moves ``(1 - a)(v_k - x_k)`` from the plan.
    rate_step_deg : largest servo move per grid step (``inf``: no rate limit).
    """

    n_steps: int
    dt_s: float
    decay: float
    delay_s: float
    T: np.ndarray
    L_fixed: np.ndarray
    decay_pow: np.ndarray
    Sv: np.ndarray
    rate_rows: np.ndarray
    G_rate: np.ndarray
    rate_step_deg: float

    @property
    def n_fixed(self) -> int:
        """K: the cells whose input is (partly) the delay line."""
        return self.L_fixed.shape[1]

    @classmethod
    def build(cls, mpc: MpcSettings, servo: ServoModel) -> ServoPrediction:
        mpc.check_servo(servo)
        N, h = mpc.horizon, mpc.dt_s
        a = math.exp(-h / servo.lag_s) if servo.lag_s > 0 else 0.0
        D = int(math.floor(servo.delay_s / h + 1e-9))
        phi = max(0.0, servo.delay_s / h - D)
        if phi < 1e-9:
            phi = 0.0
        Sv = np.zeros((N, N))  # v_k from the plan c_j
        for k in range(N):
            if 0 <= k - D < N:
                Sv[k, k - D] += 1.0 - phi
            if 0 <= k - D - 1 < N:
                Sv[k, k - D - 1] += phi
        L = np.zeros((N, N))  # x_{k+1} (row k) from v_i
        for k in range(N):
            for i in range(k + 1):
                L[k, i] = (1.0 - a) * a ** (k - i)
        K = min(N, math.ceil(servo.delay_s / h - 1e-9)) if servo.delay_s > 0 else 0
        T = L @ Sv
        decay_pow = a ** np.arange(1, N + 1)
        # x_k from the plan, k = 0..N-1 (x_0 is fixed: zero row)
        X_prev = np.vstack([np.zeros((1, N)), T[:-1]])
        rows = np.flatnonzero(np.abs(Sv).sum(axis=1) > 0)
        G = (1.0 - a) * (Sv - X_prev)[rows]
        step = servo.rate_dps * h if math.isfinite(servo.rate_dps) else math.inf
        return cls(
            n_steps=N,
            dt_s=h,
            decay=a,
            delay_s=servo.delay_s,
            T=T,
            L_fixed=L[:, :K],
            decay_pow=decay_pow,
            Sv=Sv,
            rate_rows=rows,
            G_rate=G,
            rate_step_deg=step,
        )

    def free_response(self, x0: np.ndarray, v_fixed: np.ndarray) -> np.ndarray:
        """``x_free`` (N, n): positions for an all-zero plan, from ``x0`` (n,) and the delay
        line's cell inputs ``v_fixed`` (K, n)."""
        x = np.outer(self.decay_pow, x0)
        if self.n_fixed:
            x += self.L_fixed @ v_fixed
        return x

    def free_moves(self, x0: np.ndarray, v_fixed: np.ndarray, x_free: np.ndarray) -> np.ndarray:
        """The constrained moves for an all-zero plan (len(rate_rows), n)."""
        n = x0.shape[0]
        v = np.zeros((self.n_steps, n))
        v[: self.n_fixed] = v_fixed
        x_prev = np.vstack([x0[None, :], x_free[:-1]])
        return (1.0 - self.decay) * (v - x_prev)[self.rate_rows]

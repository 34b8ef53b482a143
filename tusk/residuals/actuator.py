"""Actuator dynamics: the applied deflection as a delayed, rate-limited, lagged, backlashed copy of
the command, and a lag-aware command that undoes it.

The chain, in this order: transport delay ``delay_s``; the motor follows the delayed command as
a first-order lag ``lag_s`` whose speed is clipped to the rate limit ``rate_dps`` (a position
loop with a saturated motor); the surface follows the motor through a backlash of total width
``backlash_deg`` (it moves only once the motor has taken up the play). Typical hobby servos:
20-30 ms delay and lag, 150-600 deg/s, 0.2-1 deg backlash (docs/references.md, "Servos").

:class:`~tusk.allocation.servo.ServoModel` (the project's one servo model) is what the diagnosis
estimates and what the controller and the MPC use; :func:`servo_response` simulates the applied
deflection of a command history; :class:`LagAwareCommander`
turns the deflection an allocator wants into the command that gets it applied one tick later.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from ..allocation.servo import ServoModel
from . import servo_kernel


def delayed(t: np.ndarray, x: np.ndarray, delay_s: float) -> np.ndarray:
    """x(t - delay) on the run's own time base, holding the first (last) value at the ends."""
    if delay_s == 0:
        return x.copy()
    x2 = x.reshape(len(x), -1)
    out = np.column_stack([np.interp(t - delay_s, t, x2[:, j]) for j in range(x2.shape[1])])
    return out.reshape(x.shape)


def first_order_lag(t: np.ndarray, x: np.ndarray, lag_s: float) -> np.ndarray:
    """First-order lag with time constant ``lag_s`` [s], started at rest at x[0] (axis 0)."""
    if lag_s <= 0:
        return x.copy()
    dt = float(np.median(np.diff(t)))
    a = np.exp(-dt / lag_s)
    zi = a * x[:1]
    return signal.lfilter([1 - a], [1, -a], x, axis=0, zi=zi)[0]


def rate_and_backlash(
    t: np.ndarray,
    x: np.ndarray,
    rates_dps: np.ndarray,
    backlashes_deg: np.ndarray,
    lags_s: np.ndarray | None = None,
    *,
    stride: int = 1,
) -> np.ndarray:
    """The servo's sequential stages for G parameter sets at once: the motor follows the
    (delayed) command as a first-order lag whose speed is clipped to the rate limit, and the
    surface follows the motor through the backlash play.

    Parameters
    ----------
    x : (N, m) input (already delayed).
    rates_dps, backlashes_deg : (G,) per parameter set (inf and 0 switch a stage off).
    lags_s : (G,) lag time constants (0: the motor jumps to the command, rate permitting).
    stride : keep every ``stride``-th output sample only (the servo still runs at every one).

    Returns
    -------
    (G, ceil(N / stride), m)
    """
    return rate_and_backlash_runs([t], [x], rates_dps, backlashes_deg, lags_s, stride=stride)[0]


def rate_and_backlash_runs(
    ts: list[np.ndarray],
    xs: list[np.ndarray],
    rates_dps,
    backlashes_deg,
    lags_s=None,
    *,
    stride: int = 1,
) -> list[np.ndarray]:
    """:func:`rate_and_backlash` for several runs in one pass (the runs side by side, the
    shorter ones padded with their last sample), which is what makes it fast: the loop over
    time is the only sequential part. Returns one (G, ceil(n_i / stride), m) array per run."""
    n_runs, m = len(xs), xs[0].shape[1]
    n_max = max(len(x) for x in xs)
    x_all = np.empty((n_max, n_runs, m))
    dt_all = np.empty((n_max, n_runs))
    for i, (t, x) in enumerate(zip(ts, xs, strict=True)):
        dt = np.diff(t, prepend=t[0] - np.median(np.diff(t)))
        x_all[: len(x), i], x_all[len(x) :, i] = x, x[-1]
        dt_all[: len(x), i], dt_all[len(x) :, i] = dt, dt[-1]
    uniform = bool(np.all(np.ptp(dt_all, axis=0) <= 1e-6 * np.max(dt_all, axis=0)))
    rates = np.asarray(rates_dps, float)[:, None, None]
    half = 0.5 * np.asarray(backlashes_deg, float)[:, None, None]
    lags = np.zeros(len(rates)) if lags_s is None else np.asarray(lags_s, float)

    def steps(dt):  # (G, R, 1) rate limit per step and lag gain
        a = np.where(
            lags[:, None] > 0, 1.0 - np.exp(-dt[None, :] / np.maximum(lags[:, None], 1e-12)), 1.0
        )
        limit = np.where(np.isfinite(rates), rates * dt[None, :, None], np.inf)
        return limit, a[:, :, None]

    g = len(rates)
    motor = np.broadcast_to(x_all[0], (g, n_runs, m)).copy()
    shaft = motor.copy()
    out = np.empty(((n_max + stride - 1) // stride, g, n_runs, m))
    limit, alpha = steps(dt_all[0])
    if uniform and servo_kernel.AVAILABLE:  # the same steps, compiled
        servo_kernel.stages(
            x_all,
            np.ascontiguousarray(np.broadcast_to(limit, (g, n_runs, 1))[..., 0]),
            np.ascontiguousarray(alpha[..., 0]),
            half[:, 0, 0].copy(),
            motor,
            shaft,
            out,
            stride,
        )
    else:
        maximum, minimum = np.maximum, np.minimum
        for k in range(n_max):
            if not uniform:
                limit, alpha = steps(dt_all[k])
            motor += minimum(maximum(alpha * (x_all[k] - motor), -limit), limit)
            # backlash: the surface stays put until the motor has taken up half the play
            shaft = minimum(maximum(shaft, motor - half), motor + half)
            if k % stride == 0:
                out[k // stride] = shaft
    return [
        out[: (len(x) + stride - 1) // stride, :, i].transpose(1, 0, 2) for i, x in enumerate(xs)
    ]


def servo_response(servo: ServoModel, t: np.ndarray, u_cmd: np.ndarray) -> np.ndarray:
    """Applied deflection (N, m) [deg] of ``servo`` for commands (N, m) [deg] at times t (N,)
    [s]: the delay, then the lag with its speed clipped to the rate limit, then the backlash."""
    u_cmd = np.asarray(u_cmd, dtype=float)
    x = delayed(t, u_cmd, servo.delay_s)
    if np.isfinite(servo.rate_dps) or servo.backlash_deg > 0:
        return rate_and_backlash(t, x, [servo.rate_dps], [servo.backlash_deg], [servo.lag_s])[0]
    return first_order_lag(t, x, servo.lag_s)


class LagAwareCommander:
    """Commands that make a lagged, delayed servo reach the wanted deflection sooner.

    A predictor of the servo (Smith-predictor style): the commands still in the delay line are
    run through the servo model to predict where the motor will be when this tick's command
    reaches it, x_p; the command is then x_p + k (u_want - x_p) with the lead factor
    k = min(1 / a, ``gain_limit``), a = 1 - exp(-dt / lag) (k = 1 / a would put the motor on
    the wanted value one tick after the command arrives). The motor's speed limit is in the
    model; backlash is not undone. The command is clipped to ``[lower, upper]``. The lead also
    amplifies the jitter of the wanted deflection, which is why the factor is capped.

    Parameters
    ----------
    actuator : the estimated :class:`~tusk.allocation.servo.ServoModel`.
    dt_s : control period [s].
    lower, upper : command limits [deg] (scalars or per-surface arrays).
    gain_limit : cap on the lead factor.
    """

    def __init__(
        self,
        actuator: ServoModel,
        dt_s: float,
        *,
        lower=-25.0,
        upper=25.0,
        gain_limit: float = 2.0,
        n_controls: int = 4,
    ) -> None:
        self.actuator = actuator
        self.dt_s = float(dt_s)
        self.lower, self.upper = lower, upper
        self.alpha = 1.0 - np.exp(-self.dt_s / actuator.lag_s) if actuator.lag_s > 0 else 1.0
        self.lead = min(1.0 / self.alpha, gain_limit)
        self.n_delay = int(round(actuator.delay_s / self.dt_s))
        self.limit = actuator.rate_dps * self.dt_s
        self.reset(np.zeros(n_controls))

    def reset(self, applied_deg) -> None:
        """Start at rest at a known deflection [deg], the delay line full of it."""
        self.state = np.asarray(applied_deg, dtype=float).copy()
        self.queue = [self.state.copy() for _ in range(self.n_delay)]

    def _move(self, x: np.ndarray, command: np.ndarray) -> np.ndarray:
        return x + np.clip(self.alpha * (command - x), -self.limit, self.limit)

    def step(self, u_want_deg) -> np.ndarray:
        """The command [deg] for this tick, given the deflection wanted."""
        want = np.asarray(u_want_deg, dtype=float)
        x_p = self.state
        for queued in self.queue:  # where the motor will be when this command arrives
            x_p = self._move(x_p, queued)
        command = np.clip(x_p + self.lead * (want - x_p), self.lower, self.upper)
        self.queue.append(command)
        self.state = self._move(self.state, self.queue.pop(0))
        return command


def lag_aware_commands(
    t: np.ndarray, u_want: np.ndarray, actuator: ServoModel, *, lower=-25.0, upper=25.0
) -> np.ndarray:
    """Offline: commands (N, m) so that ``actuator`` applies ``u_want`` (N, m) [deg].

    Inverts the lag exactly (c = u + lag du/dt) and the delay by advancing in time; clipped to
    the limits. For a recorded or planned trajectory; use :class:`LagAwareCommander` online.
    """
    u_want = np.asarray(u_want, dtype=float)
    ahead = delayed(t, u_want, -actuator.delay_s)
    c = ahead + actuator.lag_s * np.gradient(ahead, t, axis=0)
    return np.clip(c, lower, upper)

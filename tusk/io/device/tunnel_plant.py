"""The virtual tunnel as the device emulator's plant (``tusk tunnel serve --pty``).

:class:`TunnelPlant` steps a :class:`~tusk.tunnel.VirtualTunnel` once per sensor frame with the
command the device's servos are told, while the rig and the gust vane follow a
:class:`RigSchedule` (a tracking set-up run's ``rig_*`` and ``gust_*`` columns, or constants).

A *run* starts when the device goes live from disarmed (the host's first armed command, or a
re-arm after a new session or a DISARM): the tunnel is then reset (servos at the command, rig
and vane at the schedule's start, noise streams re-seeded from the tunnel's seed) and the
schedule clock starts. So sample ``j`` of a run (``run_t_s = (j + 1) / rate``) is what an
in-process loop gets from its ``j``-th ``tunnel.step`` after the same reset, which is what makes
the serial path comparable with in-process tracking sample for sample
(:mod:`tusk.io.logs.inprocess`). A re-arm after a watchdog failsafe continues the run. Before the
first run the tunnel idles at the schedule's start with the servos at trim.

The tunnel's balance (``Fx_n .. Tz_nm``) and truth columns are not on the wire (a Teensy does
not read the balance); they go to the emulator's log with the device's ``seq``, where
:func:`tusk.io.logs.join.join_balance` finds them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ...runs import GUST, RIG_ATTITUDE, TIME, Run
from .. import protocol as P

SCHEDULE_COLUMNS = (*RIG_ATTITUDE, *GUST)  # rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m
_LIVE_BITS = int(P.Status.ARMED | P.Status.FAILSAFE)


@dataclass
class RigSchedule:
    """Rig attitude and vane state over run time: rows ``values`` (n, 4) at ``t_s`` (n,) [s].

    Columns: rig alpha [deg], rig beta [deg], vane yaw [deg], vane stage position [m]. Values
    between rows are interpolated linearly (the tunnel ramps them within a sample anyway); before
    the first row the first, after the last the last.
    """

    t_s: np.ndarray
    values: np.ndarray

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).ravel()
        self.values = np.asarray(self.values, dtype=float).reshape(len(self.t_s), 4)
        if len(self.t_s) > 1 and not (np.diff(self.t_s) > 0).all():
            raise ConfigError("schedule.t_s", "times must increase strictly")
        if not np.isfinite(self.values).all():
            raise ConfigError("schedule", "rig and vane values must be finite")

    @classmethod
    def constant(
        cls,
        *,
        rig_alpha_deg: float = 0.0,
        rig_beta_deg: float = 0.0,
        gust_yaw_deg: float = 0.0,
        gust_x_m: float = 0.0,
    ) -> RigSchedule:
        return cls(np.zeros(1), [[rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m]])

    @classmethod
    def from_run(cls, run: Run) -> RigSchedule:
        """The ``rig_alpha_deg, rig_beta_deg, gust_yaw_deg, gust_x_m`` columns of a run (a
        tracking set-up); the vane columns default to parked (0) when absent."""
        run.require([TIME, *RIG_ATTITUDE], "rig schedule")
        n = len(run)
        cols = [run[c] if c in run else np.zeros(n) for c in SCHEDULE_COLUMNS]
        return cls(run[TIME], np.column_stack(cols))

    @property
    def end_s(self) -> float:
        return float(self.t_s[-1])

    def at(self, t_s: float) -> dict[str, float]:
        """Keyword arguments of :meth:`VirtualTunnel.step` at run time ``t_s`` [s]."""
        if len(self.t_s) == 1:
            v = self.values[0]
        else:
            v = [np.interp(t_s, self.t_s, self.values[:, i]) for i in range(4)]
        return dict(zip(SCHEDULE_COLUMNS, map(float, v), strict=True))


class TunnelPlant:
    """A :class:`~tusk.tunnel.VirtualTunnel` behind the device emulator (see the module doc).

    Parameters
    ----------
    tunnel : the tunnel, built at the device's sensor rate (``sample_rate_hz``).
    schedule : rig and vane over run time (default: all zero, vane parked).
    trim_deg : servo trim (the device's), where the tunnel idles before the first run.

    Without a device (:meth:`bind` never called, as in :mod:`tusk.io.logs.inprocess`) the first
    step starts the run.
    """

    def __init__(
        self, tunnel, schedule: RigSchedule | None = None, *, trim_deg=(0.0,) * P.N_SERVO
    ) -> None:
        self.tunnel = tunnel
        self.schedule = schedule or RigSchedule.constant()
        self.trim_deg = np.asarray(trim_deg, dtype=float).reshape(P.N_SERVO)
        self.rate_hz = float(tunnel.sample_rate_hz)
        self.run_index = -1  # runs started so far - 1
        self.run_sample = -1  # samples of the current run - 1
        self._device = None
        self._was_armed = False
        self.tunnel.reset(u_deg=self.trim_deg, **self.schedule.at(0.0))

    def bind(self, device) -> None:
        """Called by :class:`~tusk.io.device.DeviceEmulator` with itself: the plant reads the
        device's arming state at each step to know when a run starts."""
        self._device = device

    def _starts_run(self) -> bool:
        if self._device is None:
            return self.run_index < 0
        status = int(self._device.core.safety.status)
        live = status & _LIVE_BITS == int(P.Status.ARMED)
        starts = live and not self._was_armed
        self._was_armed = bool(status & P.Status.ARMED)
        return starts

    def start_run(self, u_deg) -> None:
        """Reset the tunnel for a new run: servos at ``u_deg``, rig and vane at the start."""
        self.run_index += 1
        self.run_sample = -1
        self.tunnel.reset(u_deg=np.asarray(u_deg, dtype=float), **self.schedule.at(0.0))

    @property
    def run_t_s(self) -> float:
        """Run time of the last sample [s] (0 before the first run)."""
        return (self.run_sample + 1) / self.rate_hz if self.run_sample >= 0 else 0.0

    def step(self, u_cmd_deg) -> dict[str, float]:
        """One sensor period with the servos told ``u_cmd_deg`` (4,) [deg]: the tunnel's columns
        (its own ``t_s`` left out) plus ``run_t_s`` [s] and ``run_index``."""
        u = np.asarray(u_cmd_deg, dtype=float)
        if self._starts_run():
            self.start_run(u)
        if self.run_index >= 0:
            self.run_sample += 1
            rig = self.schedule.at(self.run_t_s)
        else:
            rig = self.schedule.at(0.0)
        row = self.tunnel.step(u, **rig)
        row.pop(TIME, None)
        row["run_t_s"] = self.run_t_s
        row["run_index"] = float(max(self.run_index, 0))
        return row


def tunnel_from_options(
    *,
    config=None,
    seed: int = 0,
    speed_mps: float | None = None,
    rate_hz: float = 400.0,
    setup: Run | None = None,
):
    """The tunnel and schedule ``tusk tunnel serve`` runs: speed from ``speed_mps``, else the
    set-up's ``tunnel_speed_mps`` (metadata or column), else 10 m/s.

    Returns ``(VirtualTunnel, RigSchedule or None, speed_mps)``.
    """
    from ...runs import TUNNEL_SPEED
    from ...tunnel import VirtualTunnel

    if speed_mps is None and setup is not None:
        if TUNNEL_SPEED in setup.meta:
            speed_mps = float(setup.meta[TUNNEL_SPEED])
        elif TUNNEL_SPEED in setup:
            speed_mps = float(np.median(setup[TUNNEL_SPEED]))
    speed_mps = 10.0 if speed_mps is None else float(speed_mps)
    tunnel = VirtualTunnel(config, seed=seed, speed_mps=speed_mps, sample_rate_hz=rate_hz)
    schedule = RigSchedule.from_run(setup) if setup is not None else None
    return tunnel, schedule, speed_mps

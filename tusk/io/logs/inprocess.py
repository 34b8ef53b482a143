"""The serial path's reference: the same controller and tunnel stepped in one process.

:func:`track_in_process` runs a :class:`~tusk.io.device.tunnel_plant.TunnelPlant` and a
:class:`~tusk.controller.WrenchController` in THE closed loop,
:func:`tusk.tracking.loop.closed_loop` (the one :func:`tusk.tracking.track_run` runs): sample j
of the tunnel -> the controller -> the command, applied from sample j + 1 on (a command can
only act after the sample it was computed from, in process as over the wire). With ``timing``
(the loop's timing hook) it replays the timing a serial run actually had, read from its logs by
:func:`serial_timing`: which frames the host processed (a skipped frame steps no controller)
and which command each tunnel sample got (a late command leaves the previous one for one more
sample). With the wire's float32 rounding of pressures and commands (``wire_float32``), the
replay is the serial path without the wire: its commands equal the serial run's, which is what
tests/test_onboard_serial.py checks. The nominal timing (``timing=None``) is the in-process
experiment the serial path is compared with.

It uses the same controller and the same tunnel reset as the served tunnel, and the same dt and
allocator-reset rules as :class:`~tusk.io.host.pipeline.OnboardCompute`.
"""

from __future__ import annotations

import numpy as np

from ...runs import CONTROLS, TARGETS, TIME, WRENCH, Run
from ...tracking.loop import Timing, closed_loop
from .. import protocol as P

__all__ = ["Float32Wire", "Timing", "compare", "serial_timing", "track_in_process"]


def serial_timing(joined: Run, tunnel: Run) -> Timing:
    """The timing of a serial run from its joined log (:func:`tusk.io.logs.join.join_balance`) and
    the tunnel's log: every tunnel sample of the run (from the tunnel's run start) up to the
    host's last frame, the frames the host processed live, the command the device held at each
    sample (its ``last_cmd_seq`` and status), and where the host's run clock started (its first
    live frame: later than the tunnel's run start when it skipped the run's first frames)."""
    rate = float(joined.meta.get("sample_rate_hz", tunnel.meta.get("sample_rate_hz", 400.0)))
    run_index = joined.meta.get("join", {}).get("run_index", 0)
    live_bits = int(P.Status.ARMED | P.Status.FAILSAFE)
    host_live = (joined["status"].astype(int) & live_bits) == int(P.Status.ARMED)
    host_seq0 = int(joined["seq"][0] - round(joined[TIME][0] * rate) + 1)
    in_run = (tunnel["run_index"] == run_index) & (tunnel["run_t_s"] > 0)
    t_seq = tunnel["seq"][in_run].astype(int)
    seq0 = int(t_seq[0] - round(tunnel["run_t_s"][in_run][0] * rate) + 1)  # the tunnel's start
    j_host = joined["seq"].astype(int) - seq0
    n = int(j_host.max() + 1)  # up to the host's last frame of the run
    processed = np.zeros(n, dtype=bool)
    processed[j_host[host_live]] = True
    # command seq -> the sample it was computed from (only commands of live ticks carry one)
    source = dict(zip(joined["cmd_seq"][host_live].astype(int), j_host[host_live], strict=True))
    applied = np.full(n, -1)
    dev_live = (tunnel["status"][in_run].astype(int) & live_bits) == int(P.Status.ARMED)
    for k, last, live in zip(
        t_seq, tunnel["last_cmd_seq"][in_run].astype(int), dev_live, strict=True
    ):
        if 0 <= k - seq0 < n and live:
            applied[k - seq0] = source.get(last, -1)
    return Timing(processed, applied, clock_start=host_seq0 - seq0)


class Float32Wire:
    """What the wire does to a frame and a command: float32 values, the device's clamp (in
    float32, as the firmware does) to ``limits_deg`` = (lower (4,), upper (4,)) if given."""

    def __init__(self, limits_deg=None) -> None:
        self.lower, self.upper = (
            (None, None) if limits_deg is None else map(np.float32, limits_deg)
        )

    def command(self, u) -> np.ndarray:
        u = np.float32(u)
        if self.lower is not None:
            u = np.minimum(np.maximum(u, self.lower), self.upper)
        return u.astype(float)

    def frame(self, pressures_pa, taps_pa):
        return _f32(pressures_pa), _f32(taps_pa)


def _f32(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float32).astype(float)


def track_in_process(
    plant,
    controller,
    *,
    n_samples: int,
    rho_kgm3: float | None = None,
    timing: Timing | None = None,
    wire_float32: bool = False,
    limits_deg=None,
) -> Run:
    """Closed-loop tracking with ``plant`` (a fresh :class:`TunnelPlant`) and ``controller``.

    Parameters
    ----------
    n_samples : samples of the run.
    rho_kgm3 : density for the calibration; None uses the tunnel's own per sample.
    timing : None for the nominal timing, or a serial run's (:func:`serial_timing`).
    wire_float32 : round pressures and commands to float32, as the wire does.
    limits_deg : (lower (4,), upper (4,)) the device clamps commands to (float32, as it does).

    Returns a tracking run: ``t_s``, the tunnel's columns (its ``u_*_deg`` the command applied
    over each sample), ``target_*``, the computed command ``host_u_*_deg`` (trim where no frame
    was processed, as the host sends while the device is not live), ``processed``.
    """
    rate = plant.rate_hz
    timing = timing or Timing.nominal(n_samples)
    rows: list[dict] = []
    ticks = closed_loop(
        lambda u, j: plant.step(u),
        controller,
        n_samples=n_samples,
        rate_hz=rate,
        trim_deg=plant.trim_deg,
        timing=timing,
        rho_kgm3=rho_kgm3,
        wire=Float32Wire(limits_deg) if wire_float32 else None,
    )
    for j, tick in enumerate(ticks):
        t_s = (j + 1 - timing.clock_start) / rate  # the controller's run clock
        row = tick.row
        row.update({TIME: t_s, "processed": float(timing.processed[j])})
        row.update(zip(TARGETS, controller.target.at(t_s).tolist(), strict=True))
        u_host = tick.u_host if tick.step is not None else plant.trim_deg  # trim while not live
        row.update((f"host_{c}", v) for c, v in zip(CONTROLS, u_host.tolist(), strict=True))
        rows.append(row)
    data = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    return Run(
        data,
        {
            "role": "tracking",
            "sample_rate_hz": rate,
            "description": "in-process reference of the serial path",
        },
    )


def compare(serial: Run, reference: Run) -> dict:
    """Serial vs in-process on their common samples (by ``t_s``): command and balance
    differences and both tracking metrics."""
    from .join import tracking_metrics

    common, i_s, i_r = np.intersect1d(
        np.round(serial[TIME], 9), np.round(reference[TIME], 9), return_indices=True
    )
    s, r = serial.slice(i_s), reference.slice(i_r)
    du = s.matrix(CONTROLS) - r.matrix(CONTROLS)
    dhost = s.matrix([f"host_{c}" for c in CONTROLS]) - r.matrix([f"host_{c}" for c in CONTROLS])
    dy = s.matrix(WRENCH) - r.matrix(WRENCH)
    ms, mr = tracking_metrics(s), tracking_metrics(r)
    return {
        "n_samples": int(len(common)),
        "applied_max_abs_diff_deg": float(np.abs(du).max()),
        "applied_rms_diff_deg": float(np.sqrt(np.mean(du**2))),
        "host_max_abs_diff_deg": float(np.abs(dhost).max()),
        "balance_rms_diff": float(np.sqrt(np.mean(dy**2))),
        "serial": ms,
        "in_process": mr,
        "rmse_rel_diff": abs(ms["rmse"] - mr["rmse"]) / mr["rmse"],
    }

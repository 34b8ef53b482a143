"""The onboard pipeline as the loop's ``compute``: sensor frame -> WrenchController -> command.

:class:`OnboardCompute` wraps the one per-tick step shared with in-process tracking
(:class:`tusk.controller.WrenchController`: calibration -> observation -> A(o), B(o) -> the
Allocator) for :class:`~tusk.io.host.loop.OnboardLoop`, and adds what a serial link needs:

- **Runs and run time.** A run starts at the first frame the device reports live after a frame
  that was not armed (the first arming of a session; the device's DISARM or a new HELLO end a
  run); a re-arm after a watchdog failsafe continues it. Run time is counted in device samples,
  ``run_t_s = (seq - seq_start + 1) / rate_hz``: the device samples on an absolute schedule, so
  this is the sample instant on the device's clock, and exactly the time the served tunnel's
  rig schedule and an in-process loop use (:mod:`tusk.io.device.tunnel_plant`).
- **Trim while not live.** Before a run and in failsafe the device holds trim and ignores
  commands; the compute then sends trim without stepping the controller and resets the
  allocator to trim, so a run starts from the servos' true position and rate limits.
- **dt from the device's counter.** The allocator's rate limit gets the time since the previous
  command's frame, ``(seq - seq_prev) / rate_hz``: after a skipped frame the servos had two
  periods to move.
- **A target by default.** Without one, the run holds the wrench the model predicts at trim on
  its first live frame (a regulator against gusts).

Every tick returns the same extras (finite floats, unit suffixes): run time and index, the air
density used, the target, the predicted wrench, the observation's flow part, allocation status,
and whether the observation was valid (non-finite values are logged as 0 with ``obs_valid`` 0).

**Non-finite model output.** A live tick whose observation or model terms are not finite gets
the allocator's ``fallback-nan`` command, the safe command of docs/onboard.md: the previous
command clamped into the position and rate box (so the surfaces hold still). Each such tick is
counted (:attr:`OnboardCompute.nonfinite_ticks`); the first of a spell, and every 400th after,
is a ``model_nonfinite`` event in the loop's log (:meth:`OnboardCompute.drain_events`).
"""

from __future__ import annotations

import math

import numpy as np

from ...runs import DENSITY, TARGETS, WRENCH
from .. import protocol as P

FLOW_EXTRAS = (
    "o_V0_mps",
    "o_alpha0_deg",
    "o_beta0_deg",
    "o_V1_mps",
    "o_alpha1_deg",
    "o_beta1_deg",
)
PRED_EXTRAS = tuple(f"pred_{c}" for c in WRENCH)
EXTRAS = (
    "run_t_s",
    "run_index",
    DENSITY,
    *TARGETS,
    *PRED_EXTRAS,
    *FLOW_EXTRAS,
    "obs_valid",
    "alloc_status",
    "alloc_saturated",
)
_LIVE_BITS = int(P.Status.ARMED | P.Status.FAILSAFE)
_ARMED = int(P.Status.ARMED)  # as an int: a Flag's & costs microseconds per tick
# where each group of EXTRAS sits in the tick's value array
_TARGET = slice(3, 9)
_PRED = slice(9, 15)
_FLOW = slice(15, 21)
_VALID, _STATUS, _SATURATED = 21, 22, 23
# Per-solve time budget of the onboard allocator as a fraction of the control period: a solve
# that takes longer gives the fallback command, so the command still leaves within the period.
SOLVE_BUDGET_FRACTION = 0.5


def _status_codes() -> dict[str, float]:
    from ...allocation import Status

    return {s.value: float(i) for i, s in enumerate(Status)}


def _finite(values, n: int) -> tuple[list[float], bool]:
    v = np.asarray(values, dtype=float).ravel()
    if v.shape != (n,) or not np.isfinite(v).all():
        out = np.zeros(n)
        if v.shape == (n,):
            out[np.isfinite(v)] = v[np.isfinite(v)]
        return out.tolist(), False
    return v.tolist(), True


class OnboardCompute:
    """``compute(frame) -> (u_cmd_deg, extras)`` for the onboard loop (see the module doc).

    Parameters
    ----------
    controller : a :class:`tusk.controller.WrenchController`; its ``target`` may be None (hold
        the trim wrench of the first live frame).
    rate_hz : the device's sensor rate [Hz].
    rho_kgm3 : air density [kg/m^3] for the probe calibration (the frame carries none).
    trim_deg : the device's trim [deg], sent while it is not live.
    """

    def __init__(
        self, controller, *, rate_hz: float, rho_kgm3: float, trim_deg=(0.0,) * P.N_SERVO
    ) -> None:
        self.controller = controller
        self.rate_hz = float(rate_hz)
        self.rho_kgm3 = float(rho_kgm3)
        self.trim_deg = np.asarray(trim_deg, dtype=float).reshape(P.N_SERVO)
        self.hold_trim = controller.target is None
        self.run_index = -1
        self.start_seq: int | None = None
        self.last_seq: int | None = None
        self.live_ticks = 0
        self._was_armed = False
        self._was_live = False
        self._codes = _status_codes()
        self._values = np.zeros(len(EXTRAS))
        self.nonfinite_ticks = 0
        self._nonfinite_spell = 0
        self._events: list[tuple[str, str]] = []

    def drain_events(self) -> list[tuple[str, str]]:
        """``(kind, detail)`` events since the last call (the loop logs them)."""
        events, self._events = self._events, []
        return events

    def _note_finite(self, frame: P.Sensor, finite: bool, status: str) -> None:
        if finite:
            if self._nonfinite_spell:
                self._events.append(
                    (
                        "model_finite",
                        f"finite again at seq {frame.seq} after {self._nonfinite_spell} tick(s)",
                    )
                )
            self._nonfinite_spell = 0
            return
        self.nonfinite_ticks += 1
        self._nonfinite_spell += 1
        if self._nonfinite_spell % 400 == 1:
            self._events.append(
                (
                    "model_nonfinite",
                    f"non-finite observation or model output at seq {frame.seq} "
                    f"({self.nonfinite_ticks} tick(s) so far, allocation {status}); "
                    "holding the previous command (the safe command)",
                )
            )

    def run_t_s(self, seq: int) -> float:
        """Run time of frame ``seq`` [s] (0 before the first run)."""
        if self.start_seq is None:
            return 0.0
        return ((seq - self.start_seq) % 2**32 + 1) / self.rate_hz

    def _begin(self, frame: P.Sensor, starts_run: bool) -> float:
        """dt [s] of this live tick; starts a run or resumes after a failsafe."""
        if starts_run:
            self.run_index += 1
            self.start_seq = frame.seq
            if self.hold_trim:
                self.controller.target = None
        if starts_run or not self._was_live:
            self.controller.allocator.reset(self.trim_deg)
            return 1.0 / self.rate_hz
        return ((frame.seq - self.last_seq) % 2**32) / self.rate_hz

    def _hold_target(self, frame: P.Sensor) -> bool:
        """Hold the trim wrench of ``frame`` as the target; False if the frame gives none."""
        from ...controller import WrenchTarget

        _, _, y_trim = self._idle_terms(frame)
        if not np.isfinite(y_trim).all():
            return False
        self.controller.target = WrenchTarget.constant(y_trim)
        return True

    def __call__(self, frame: P.Sensor):
        status = int(frame.status)
        live = status & _LIVE_BITS == _ARMED
        starts_run = live and not self._was_armed
        self._was_armed = bool(status & _ARMED)
        if live:
            dt_s = self._begin(frame, starts_run)
            t_s = self.run_t_s(frame.seq)
            if self.controller.target is None and not self._hold_target(frame):
                live = False  # no trim wrench to hold yet: trim, and start over next frame
        if live:
            step = self.controller.step(t_s, frame.probe_pa, frame.tap_pa, self.rho_kgm3, dt_s)
            u, o, y_des, y_pred = step.u_deg, step.o, step.y_des, step.y_pred
            code, saturated = self._codes.get(step.status, -1.0), float(step.saturated)
            extras = self._extras(t_s, o, y_des, y_pred, code, saturated)
            # finite: the observation and the model's wrench (obs_valid, checked by _extras)
            finite = step.status != "fallback-nan" and self._values[_VALID] == 1.0
            self._note_finite(frame, finite, step.status)
            self.live_ticks += 1
            self.last_seq = frame.seq
        else:
            t_s = self.run_t_s(frame.seq)
            u, code, saturated = self.trim_deg, -1.0, 0.0
            o, y_des, y_pred = self._idle_terms(frame)
            extras = self._extras(t_s, o, y_des, y_pred, code, saturated)
        self._was_live = live
        return u, extras

    def _extras(self, t_s, o, y_des, y_pred, code, saturated) -> dict[str, float]:
        """The tick's log columns, filled in one float array (non-finite values logged as 0)."""
        v = self._values
        v[0], v[1], v[2] = t_s, max(self.run_index, 0), self.rho_kgm3
        v[_TARGET] = y_des
        v[_PRED] = y_pred
        o = np.asarray(o, dtype=float).ravel()
        if o.shape[0] >= 6:
            v[_FLOW] = o[:6]
        else:
            v[_FLOW] = math.nan
        ok = np.isfinite(v)
        v[_VALID] = float(ok[_PRED].all() and ok[_FLOW].all())
        v[_STATUS], v[_SATURATED] = code, saturated
        if not ok.all():
            v[~ok] = 0.0
        return dict(zip(EXTRAS, v.tolist(), strict=True))

    def warm_up(self, link, timeout_s: float = 1.0) -> None:
        """Evaluate the calibration and the model once on a frame from ``link`` without
        changing any state, then drop the frames that arrived meanwhile: their first call
        builds caches (about 0.5 s for a neural calibration), which must not land on the
        loop's first tick."""
        self._idle_terms(link.read_sensor(timeout_s))
        while link.read_frames(0.0):
            pass

    def _idle_terms(self, frame: P.Sensor):
        """Observation, target and the wrench predicted at trim, for the log while not live."""
        model = self.controller.model
        try:
            o = np.asarray(model.observation_frame(frame.probe_pa, frame.tap_pa, self.rho_kgm3))
            A, B = model.affine_terms(o)
            y_pred = np.asarray(A) + np.asarray(B) @ self.trim_deg
        except Exception:  # noqa: BLE001 - a bad idle frame is only logged (obs_valid 0)
            o, y_pred = np.full(6, math.nan), np.full(6, math.nan)
        target = self.controller.target
        y_des = target.at(self.run_t_s(frame.seq)) if target is not None else np.zeros(6)
        return o, y_des, np.asarray(y_pred, dtype=float).ravel()


def for_device(setup, *, lower_deg, upper_deg, trim_deg):
    """The controller set-up ``setup`` on a device: its position limits cut to the device's
    (from its HELLO; the device clamps to them anyway) and the device's trim (what it holds
    while not live, so a run starts from the servos' true position)."""
    lower = np.maximum(np.asarray(setup.lower_deg), np.asarray(lower_deg, dtype=float))
    upper = np.minimum(np.asarray(setup.upper_deg), np.asarray(upper_deg, dtype=float))
    if setup.is_unbounded:  # unbounded set-up: the device's limits, no rate limit
        lower, upper = np.asarray(lower_deg, dtype=float), np.asarray(upper_deg, dtype=float)
    return setup.replace(
        lower_deg=tuple(lower.tolist()),
        upper_deg=tuple(upper.tolist()),
        trim_deg=tuple(float(x) for x in trim_deg),
    )

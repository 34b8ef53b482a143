"""Fast targets through slow servos: the tracking set-ups where the servo dynamics matter.

The paper's set-ups ask for lift steps every 5 s and a 0.1 Hz sinusoid: slow enough that a
servo's 20 ms delay and 30 ms lag hardly show, and a lag-aware command gained nothing there.
:func:`servo_setups` keeps a paper set-up's rig and vane schedule (Stage II by default: two rig
set-points held with the vane active) and replaces its program with one of
:data:`SERVO_PROGRAMS`, on Fz about the trim at the mean attitude (the ``attitude`` target rule
then puts each row's own trim under it):

- ``steps``: Fz steps of ``+-amplitude`` (a square wave at 1 Hz, a step every 0.5 s);
- ``sines``: Fz sinusoids of ``amplitude`` at 0.5, 1 and 2 Hz, a third of the run each.

The amplitude is a share of ``q S`` (default 6 %, the paper's step: about 1.1 N, 3 deg of both
flaperons at 10 m/s). The set-ups carry the ``slow-servo`` tunnel preset in their ``effects``
(20 ms delay, 60 ms lag, 100 deg/s; :mod:`tusk.tunnel.config`), so ``track_run`` flies them
through those servos unless told otherwise. docs/mpc.md has the figures.
"""

from __future__ import annotations

import numpy as np

from ..allocation.servo import MpcSettings, ServoModel
from ..errors import ConfigError
from ..runs import TARGETS, TIME, Run
from .setups import STAGES, schedule, setup_speed_mps, truncated, tunnel_setups
from .targets import trim_wrench

SERVO_PROGRAMS = ("steps", "sines")
SLOW_SERVO_PRESET = "slow-servo"
# the preset's servos as the MPC's plant, and an MPC whose horizon covers their delay plus two
# lags (20 + 2 x 60 = 140 ms) on the 10 ms grid
SLOW_SERVO = ServoModel(delay_s=0.02, lag_s=0.06, rate_dps=100.0, source="slow-servo preset")
SLOW_SERVO_MPC = MpcSettings(horizon=14, dt_s=0.01)
_FZ = TARGETS.index("target_Fz_n")
_RHO = 1.2  # [kg/m^3], the amplitude's reference density
_WING_AREA_M2 = 0.3097  # tusk.tunnel.params.WING_AREA_M2


def program_fz_n(t_s: np.ndarray, program: str, amplitude_n: float) -> np.ndarray:
    """The Fz program [N] at times ``t_s`` [s] from the run's start (module docstring)."""
    t = np.asarray(t_s, dtype=float) - float(np.asarray(t_s)[0])
    if program == "steps":
        return amplitude_n * np.where((t // 0.5) % 2 == 0, 1.0, -1.0)
    if program == "sines":
        span = max(float(t[-1]), 1e-9) / 3.0
        freq = np.select([t < span, t < 2 * span], [0.5, 1.0], 2.0)
        start = np.select([t < span, t < 2 * span], [0.0, span], 2 * span)
        return amplitude_n * np.sin(2 * np.pi * freq * (t - start))
    raise ConfigError("program", f"{program!r}; use one of {SERVO_PROGRAMS}")


def with_program(setup: Run, program: str, *, amplitude_rel: float = 0.06) -> Run:
    """``setup`` with its target replaced by the trim at its mean attitude plus ``program``."""
    if not amplitude_rel > 0:
        raise ConfigError("amplitude_rel", f"{amplitude_rel!r}; a share of q S, > 0")
    speed = setup_speed_mps(setup)
    sched = schedule(setup)
    trim = trim_wrench(speed, float(np.mean(sched[:, 0])), float(np.mean(sched[:, 1])))
    amplitude = amplitude_rel * 0.5 * _RHO * speed**2 * _WING_AREA_M2
    target = np.tile(trim, (len(setup), 1))
    target[:, _FZ] += program_fz_n(setup[TIME], program, amplitude)
    data = dict(setup.data)
    data.update(zip(TARGETS, target.T, strict=True))
    meta = {k: v for k, v in setup.meta.items() if k != "target_mode"}
    meta.update(
        name=f"{setup.name}_{program}",
        program=program,
        program_amplitude_n=amplitude,
        description=f"{program} on Fz ({amplitude:.2f} N) about trim, "
        f"schedule of {setup.name}, through slow servos",
    )
    return Run(data, meta, path=setup.path)


def servo_setups(
    speeds_mps=(10.0,),
    *,
    programs=SERVO_PROGRAMS,
    stages=("II",),
    duration_s: float | None = 15.0,
    seed: int = 0,
    amplitude_rel: float = 0.06,
) -> list[Run]:
    """The fast-target set-ups (module docstring) at ``speeds_mps``, ``duration_s`` long, with
    the ``slow-servo`` tunnel preset as their ``effects``."""
    from ..tunnel import TunnelConfig

    bad = [p for p in programs if p not in SERVO_PROGRAMS]
    if bad:
        raise ConfigError("program", f"{bad[0]!r}; use one of {SERVO_PROGRAMS}")
    if any(s not in STAGES for s in stages):
        raise ConfigError("stage", f"{list(stages)}; stages are I and II")
    effects = TunnelConfig.preset(SLOW_SERVO_PRESET).to_dict()
    out = []
    quick = duration_s is not None and duration_s <= 10.0
    for base in tunnel_setups(speeds_mps, stages=stages, seed=seed, quick=quick):
        base = truncated(base, duration_s)
        for program in programs:
            run = with_program(base, program, amplitude_rel=amplitude_rel)
            run.meta["effects"] = effects
            out.append(run)
    return out

"""Tracking targets that follow the rig: the trim at each instant's attitude, plus the program.

The ``paper`` campaign's set-ups hold the trim of the run's *mean* attitude (the tunnel's own
noise-free quasi-steady wrench at zero deflection, vane parked;
:func:`tusk.tunnel.tracking_target`) plus Fz steps and a 0.1 Hz sinusoid. In Stage I the rig
sweeps alpha over -6..12 deg, so the lift departs from the mean-attitude trim by up to 0.7 in
C_L (13.5 N at 10 m/s) while the flaperons reach about +-10 N: the mean-attitude target is out
of reach for much of the run, and every model, perfect or not, sits on its bounds there.

:func:`attitude_target` keeps the set-up's program (its target minus the trim at its mean
attitude) and puts the trim at each row's own rig attitude under it: what a controller holding
a wrench against a gust is asked, reachable by design (the program needs about 4 deg of
flaperon, the vane's loads a few more). The rig's own motion is then no longer a disturbance to
reject, the gust vane still is, and the model must still know A(o) at the current attitude.

The trim comes from a 1-deg grid of the tunnel's quasi-steady wrench over the set-up's attitude
range, interpolated cubically (max error over -6..12 deg x -8..8 deg at 14 m/s: 0.01 N in Fz,
0.008 N m in Tx, under the balance noise in Fz), cached per speed: one exact evaluation costs a
tunnel reset (about 1.4 ms), a row-by-row evaluation of a 30 s set-up about 4 s.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ConfigError
from ..runs import TARGETS, Run
from .setups import schedule, setup_rate_hz, setup_speed_mps

TARGET_MODES = ("attitude", "setup")  # the default first
GRID_STEP_DEG = 1.0
_NODES: dict[tuple[float, int, int], np.ndarray] = {}  # (speed, i_alpha, i_beta) -> trim (6,)


@lru_cache(maxsize=8)
def reference_tunnel(speed_mps: float, sample_rate_hz: float = 100.0):
    """The tunnel the trims are read from: ``ideal`` (no noise, no turbulence, every undeclared
    effect off) with the gust vane removed, as :func:`tusk.tunnel.tracking_target` uses."""
    from ..tunnel import TunnelConfig, VirtualTunnel

    cfg = TunnelConfig.preset("ideal").updated({"gust.enabled": False})
    return VirtualTunnel(cfg, speed_mps=float(speed_mps), sample_rate_hz=sample_rate_hz)


def trim_wrench(speed_mps: float, alpha_deg: float, beta_deg: float) -> np.ndarray:
    """The tunnel's noise-free quasi-steady wrench (6,) [N, N m] at zero deflection, at rest at
    the rig attitude, vane parked (exact; about 1.4 ms)."""
    tunnel = reference_tunnel(float(speed_mps))
    tunnel.reset(rig_alpha_deg=float(alpha_deg), rig_beta_deg=float(beta_deg))
    A, _ = tunnel.true_affine_terms(aero_only=True)
    return np.asarray(A, dtype=float)


def _node(speed: float, i: int, j: int) -> np.ndarray:
    key = (speed, i, j)
    if key not in _NODES:
        _NODES[key] = trim_wrench(speed, i * GRID_STEP_DEG, j * GRID_STEP_DEG)
    return _NODES[key]


def _axis(values: np.ndarray) -> np.ndarray:
    """Grid indices covering ``values`` with one node to spare each side (cubic: >= 4 nodes)."""
    lo = math.floor(values.min() / GRID_STEP_DEG) - 1
    hi = max(math.ceil(values.max() / GRID_STEP_DEG) + 1, lo + 3)
    return np.arange(lo, hi + 1)


def trim_along(speed_mps: float, alpha_deg, beta_deg) -> np.ndarray:
    """Trim wrench (n, 6) at each attitude pair, from the cached grid, cubic interpolation."""
    from scipy.interpolate import RegularGridInterpolator

    a, b = np.asarray(alpha_deg, dtype=float), np.asarray(beta_deg, dtype=float)
    ia, ib = _axis(a), _axis(b)
    speed = round(float(speed_mps), 6)
    grid = np.array([[_node(speed, int(i), int(j)) for j in ib] for i in ia])
    f = RegularGridInterpolator((ia * GRID_STEP_DEG, ib * GRID_STEP_DEG), grid, method="cubic")
    return f(np.column_stack([a, b]))


def attitude_target(setup: Run) -> Run:
    """The set-up with its target following the rig: ``target_*`` minus the trim at the mean
    attitude plus the trim at each row's attitude (``target_mode: attitude`` in its metadata)."""
    if setup.meta.get("target_mode") == "attitude":
        return setup
    sched = schedule(setup)
    speed = setup_speed_mps(setup)
    alpha, beta = sched[:, 0], sched[:, 1]
    mean_trim = trim_wrench(speed, float(np.mean(alpha)), float(np.mean(beta)))
    shifted = setup.matrix(TARGETS) - mean_trim + trim_along(speed, alpha, beta)
    data = dict(setup.data)
    data.update(zip(TARGETS, shifted.T, strict=True))
    meta = {**setup.meta, "target_mode": "attitude", "sample_rate_hz": setup_rate_hz(setup)}
    return Run(data, meta, path=setup.path)


def with_target(setups: list[Run], mode: str) -> list[Run]:
    """``setups`` with the target of ``mode``: ``attitude`` (:func:`attitude_target`) or
    ``setup`` (their own ``target_*`` columns, unchanged)."""
    if mode not in TARGET_MODES:
        raise ConfigError("target", f"{mode!r}; use one of {TARGET_MODES} or a run file")
    return [attitude_target(s) for s in setups] if mode == "attitude" else list(setups)

"""Steady samples of calibration runs: where the rig holds a grid point long enough.

A calibration run holds the rig at grid points and moves between them. A sample is *steady*
when rig attitude and tunnel speed have stayed within a tolerance (``tol_deg``, ``tol_mps``:
the range over the window) for the ``settle_s`` seconds before it, so the rig, the flow and the
pressure tubing have settled. A *hold* is a contiguous stretch of steady samples lasting at least
``min_steady_s``. The truth of each sample is its own rig attitude and tunnel speed, which differ
from the hold's mean by less than the tolerance. Works on any run with the calibration columns,
recorded or simulated: a rig that settles slowly or an encoder with some noise needs a larger
``tol_deg``, a slow flow a longer ``settle_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError, ConfigError
from ..runs import (
    PROBE_PORTS,
    REQUIRED_BY_ROLE,
    RIG_ATTITUDE,
    TIME,
    TUNNEL_SPEED,
    Run,
    air_density,
)

SETTLE_S = 0.3  # [s] attitude and speed steady for this long before a sample counts
MIN_STEADY_S = 0.1  # [s] shortest hold kept
TOL_DEG = 0.2  # [deg] rig attitude range allowed over the settling window
TOL_MPS = 0.1  # [m/s] tunnel speed range allowed over the settling window
ATTITUDE_TOL_DEG = 0.5  # [deg] holds closer than this are the same grid attitude


@dataclass
class Hold:
    """One steady stretch ``[start, stop)`` (sample indices) of run ``run``; mean truth."""

    run: int
    start: int
    stop: int
    alpha_deg: float
    beta_deg: float
    speed_mps: float
    gust: bool


def is_gust_run(run: Run) -> bool:
    """Whether the gust generator was active: the sidecar's ``gust`` key (absent: False)."""
    return bool(run.meta.get("gust", False))


def _window_range(x: np.ndarray, w: int) -> np.ndarray:
    """Range (max - min) of x over the ``w + 1`` samples ending at each sample (inf before)."""
    out = np.full(len(x), np.inf)
    if len(x) > w:
        view = np.lib.stride_tricks.sliding_window_view(x, w + 1)
        out[w:] = view.max(axis=1) - view.min(axis=1)
    return out


def steady_mask(
    run: Run, *, settle_s: float = SETTLE_S, tol_deg: float = TOL_DEG, tol_mps: float = TOL_MPS
) -> np.ndarray:
    """(N,) True where attitude and speed were steady over the preceding ``settle_s``."""
    run.require(REQUIRED_BY_ROLE["calibration"], "probe calibration")
    if settle_s < 0 or tol_deg < 0 or tol_mps < 0:
        raise ConfigError("settle_s, tol_deg, tol_mps", "give non-negative values")
    t = run[TIME]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    w = int(np.ceil(settle_s / dt - 1e-9))
    ok = np.ones(len(t), dtype=bool)
    for name, tol in (
        (RIG_ATTITUDE[0], tol_deg),
        (RIG_ATTITUDE[1], tol_deg),
        (TUNNEL_SPEED, tol_mps),
    ):
        ok &= _window_range(run[name], w) <= tol
    return ok


def find_holds(
    run: Run,
    *,
    run_index: int = 0,
    settle_s: float = SETTLE_S,
    min_steady_s: float = MIN_STEADY_S,
    tol_deg: float = TOL_DEG,
    tol_mps: float = TOL_MPS,
) -> list[Hold]:
    """Steady holds of one calibration run (see the module docstring)."""
    if min_steady_s < 0:
        raise ConfigError("min_steady_s", "give a non-negative value [s]")
    ok = steady_mask(run, settle_s=settle_s, tol_deg=tol_deg, tol_mps=tol_mps)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    t = run[TIME]
    gust = is_gust_run(run)
    holds = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if t[stop - 1] - t[start] < min_steady_s:
            continue
        holds.append(
            Hold(
                run_index,
                int(start),
                int(stop),
                float(run[RIG_ATTITUDE[0]][start:stop].mean()),
                float(run[RIG_ATTITUDE[1]][start:stop].mean()),
                float(run[TUNNEL_SPEED][start:stop].mean()),
                gust,
            )
        )
    return holds


def attitude_groups(
    alpha_deg, beta_deg, tol_deg: float = ATTITUDE_TOL_DEG
) -> tuple[np.ndarray, np.ndarray]:
    """Group attitudes lying within ``tol_deg`` (both axes) of a group's first member.

    Returns the group index of each attitude and the (G, 2) group attitudes (first members).
    """
    centres: list[tuple[float, float]] = []
    index = np.empty(len(alpha_deg), dtype=int)
    for i, (a, b) in enumerate(zip(alpha_deg, beta_deg, strict=True)):
        for g, (ca, cb) in enumerate(centres):
            if abs(a - ca) <= tol_deg and abs(b - cb) <= tol_deg:
                index[i] = g
                break
        else:
            index[i] = len(centres)
            centres.append((float(a), float(b)))
    return index, np.array(centres, dtype=float).reshape(-1, 2)


@dataclass
class SteadyPoints:
    """Steady samples of calibration runs, stacked, with their hold index.

    Attributes
    ----------
    pressures_pa : (N, 10) probe ports in run-format order (probe 0 ports 1..5, then probe 1).
    alpha_deg, beta_deg, speed_mps : (N,) truth: rig attitude and tunnel speed of each sample.
    rho_kgm3 : (N,) air density.
    hold : (N,) index into ``holds``.
    holds : the holds.
    """

    pressures_pa: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    speed_mps: np.ndarray
    rho_kgm3: np.ndarray
    hold: np.ndarray
    holds: list[Hold]

    @property
    def q_pa(self) -> np.ndarray:
        """True dynamic pressure 0.5 rho V^2 [Pa]."""
        return 0.5 * self.rho_kgm3 * self.speed_mps**2

    @property
    def gust(self) -> np.ndarray:
        return np.array([self.holds[h].gust for h in self.hold], dtype=bool)

    def select(self, mask: np.ndarray) -> SteadyPoints:
        """The samples where ``mask`` holds (hold indices keep pointing into ``holds``)."""
        return SteadyPoints(
            self.pressures_pa[mask],
            self.alpha_deg[mask],
            self.beta_deg[mask],
            self.speed_mps[mask],
            self.rho_kgm3[mask],
            self.hold[mask],
            self.holds,
        )

    def hold_means(self) -> SteadyPoints:
        """One point per hold: the mean of its samples (a vendor-style calibration point)."""
        ids = np.unique(self.hold)

        def mean(a):
            return np.array([a[self.hold == h].mean(axis=0) for h in ids])

        return SteadyPoints(
            mean(self.pressures_pa),
            mean(self.alpha_deg),
            mean(self.beta_deg),
            mean(self.speed_mps),
            mean(self.rho_kgm3),
            ids,
            self.holds,
        )

    def __len__(self) -> int:
        return len(self.hold)


def steady_points(calibration_runs: list[Run], **hold_options) -> SteadyPoints:
    """Steady samples of every run in ``calibration_runs`` (options as :func:`find_holds`)."""
    if not calibration_runs:
        raise CalibrationError(
            "no calibration runs: the campaign needs runs with role "
            "'calibration' (rig holds at grid points)"
        )
    parts, holds = [], []
    for i, run in enumerate(calibration_runs):
        run_holds = find_holds(run, run_index=i, **hold_options)
        p = run.matrix(PROBE_PORTS)
        rho = air_density(run)
        truth = run.matrix([*RIG_ATTITUDE, TUNNEL_SPEED])
        for h in run_holds:
            rows = slice(h.start, h.stop)
            parts.append(
                (
                    p[rows],
                    truth[rows, 0],
                    truth[rows, 1],
                    truth[rows, 2],
                    rho[rows],
                    np.full(h.stop - h.start, len(holds)),
                )
            )
            holds.append(h)
    if not holds:
        raise CalibrationError(
            f"no steady holds found in {len(calibration_runs)} calibration run(s): rig attitude "
            "and tunnel speed never stay within "
            f"tol_deg={hold_options.get('tol_deg', TOL_DEG)} deg "
            f"and tol_mps={hold_options.get('tol_mps', TOL_MPS)} m/s for settle_s="
            f"{hold_options.get('settle_s', SETTLE_S)} s plus min_steady_s="
            f"{hold_options.get('min_steady_s', MIN_STEADY_S)} s; "
            "lower settle_s or raise the tolerances"
        )
    cols = [np.concatenate(c) for c in zip(*parts, strict=True)]
    return SteadyPoints(cols[0], cols[1], cols[2], cols[3], cols[4], cols[5].astype(int), holds)

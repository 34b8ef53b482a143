"""In-vivo calibration of the aircraft's two probes on a campaign's calibration runs.

The truth for each probe is the rig attitude and the tunnel speed, so the calibration absorbs
what the airframe does to the flow at the boom tips (upwash, blockage): that is the point of
calibrating on the aircraft (the paper's in-vivo calibration).

Procedure (:meth:`AircraftCalibration.fit_campaign`): steady holds of the calibration runs
without gust (sidecar ``gust`` false or absent) are found (:mod:`tusk.calibration.steady`); a
fraction of the grid attitudes, drawn from the interior of the grid, is held out for evaluation;
each probe's :class:`~tusk.calibration.calibrator.ProbeCalibrator` is fit on the remaining
holds, one point per hold (the mean of its steady samples). :func:`evaluate_campaign` scores
every steady sample of the held-out attitudes and of the gust runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import CalibrationError, ConfigError, DimensionError, NotFittedError
from ..runs import Campaign, read_runs
from . import steady
from .calibrator import ProbeCalibrator
from .metrics import flow_errors

FLOW_COLUMNS = ("V0_mps", "alpha0_deg", "beta0_deg", "V1_mps", "alpha1_deg", "beta1_deg")
HOLDOUT_FRACTION = 0.2


def _as_campaign(campaign) -> Campaign:
    return campaign if isinstance(campaign, Campaign) else read_runs(campaign)


def calibration_points(campaign, **hold_options) -> steady.SteadyPoints:
    """Steady samples of every calibration run of ``campaign`` (a Campaign or a path)."""
    campaign = _as_campaign(campaign)
    runs = campaign.by_role("calibration")
    if not runs:
        raise CalibrationError(
            f"campaign '{campaign.name}' has no runs with role 'calibration' "
            f"(roles present: {sorted({str(r.role) for r in campaign.runs})}); "
            "in-vivo calibration "
            "needs rig holds at grid points with the tunnel speed as truth"
        )
    return steady.steady_points(runs, **hold_options)


def _hold_attitudes(points: steady.SteadyPoints) -> np.ndarray:
    """(N, 2) mean attitude of each sample's hold."""
    table = np.array([[h.alpha_deg, h.beta_deg] for h in points.holds]).reshape(-1, 2)
    return table[points.hold]


def holdout_attitudes(
    points: steady.SteadyPoints,
    fraction: float,
    seed: int,
    *,
    tol_deg: float = steady.ATTITUDE_TOL_DEG,
) -> np.ndarray:
    """(K, 2) grid attitudes held out for evaluation, drawn from the interior of the grid.

    Holds within ``tol_deg`` of each other are one attitude (the same grid point at another
    speed). Interior: alpha and beta both strictly inside the range of the grid, so held-out
    points test interpolation, not extrapolation.
    """
    if not 0.0 <= fraction < 1.0:
        raise ConfigError("holdout_fraction", f"{fraction!r}; give a value in [0, 1)")
    ids = np.unique(points.hold)
    _, att = steady.attitude_groups(
        [points.holds[h].alpha_deg for h in ids], [points.holds[h].beta_deg for h in ids], tol_deg
    )
    k = int(round(fraction * len(att)))
    if k == 0:
        return np.empty((0, 2))
    lo, hi = att.min(axis=0) + tol_deg, att.max(axis=0) - tol_deg
    interior = att[np.all((att > lo) & (att < hi), axis=1)]
    if len(interior) < k:
        raise CalibrationError(
            f"cannot hold out {k} of {len(att)} grid attitudes: only "
            f"{len(interior)} lie inside the grid; lower holdout_fraction"
        )
    pick = np.random.default_rng(seed).choice(len(interior), size=k, replace=False)
    return interior[np.sort(pick)]


def _in_attitudes(
    points: steady.SteadyPoints, attitudes: np.ndarray, tol_deg: float
) -> np.ndarray:
    """(N,) True for samples whose hold lies within ``tol_deg`` of one of ``attitudes``."""
    if len(attitudes) == 0:
        return np.zeros(len(points), dtype=bool)
    att = _hold_attitudes(points)
    near = (np.abs(att[:, None, :] - attitudes[None, :, :]) <= tol_deg).all(axis=2)
    return near.any(axis=1)


class AircraftCalibration:
    """The aircraft's probe pair: probe 0 (right wing tip) and probe 1 (left).

    Parameters
    ----------
    method : ``"nn"`` or ``"polynomial"``, for both probes.
    probe_options : further :class:`ProbeCalibrator` hyperparameters (``degree``, ``width``, ...).
    settle_s, min_steady_s, tol_deg, tol_mps : steady-hold selection, see
        :func:`tusk.calibration.steady.find_holds`.
    attitude_tol_deg : holds closer than this in alpha and beta are the same grid attitude.
    holdout_fraction : share of the grid attitudes held out for evaluation (0: none).
    quiet : no progress display while fitting.
    """

    def __init__(
        self,
        method: str = "nn",
        *,
        probe_options: dict | None = None,
        settle_s: float = steady.SETTLE_S,
        min_steady_s: float = steady.MIN_STEADY_S,
        tol_deg: float = steady.TOL_DEG,
        tol_mps: float = steady.TOL_MPS,
        attitude_tol_deg: float = steady.ATTITUDE_TOL_DEG,
        holdout_fraction: float = HOLDOUT_FRACTION,
        quiet: bool = True,
    ) -> None:
        self.method = method
        self.probe_options = probe_options
        self.settle_s = settle_s
        self.min_steady_s = min_steady_s
        self.tol_deg = tol_deg
        self.tol_mps = tol_mps
        self.attitude_tol_deg = attitude_tol_deg
        self.holdout_fraction = holdout_fraction
        self.quiet = quiet

    _PARAMS = (
        "method",
        "probe_options",
        "settle_s",
        "min_steady_s",
        "tol_deg",
        "tol_mps",
        "attitude_tol_deg",
        "holdout_fraction",
        "quiet",
    )

    def get_params(self) -> dict:
        return {k: getattr(self, k) for k in self._PARAMS}

    @property
    def hold_options(self) -> dict:
        return {
            "settle_s": self.settle_s,
            "min_steady_s": self.min_steady_s,
            "tol_deg": self.tol_deg,
            "tol_mps": self.tol_mps,
        }

    def _require_fitted(self) -> None:
        if not hasattr(self, "probes_"):
            raise NotFittedError(
                "this AircraftCalibration is not fitted yet: call fit_campaign(...) "
                "or load one with tusk.calibration.load_calibration(path)"
            )

    def fit_campaign(
        self, campaign, *, seed: int = 0, quiet: bool | None = None
    ) -> AircraftCalibration:
        """Fit both probes on the campaign's calibration runs without gust (module docstring).

        ``campaign``: a :class:`~tusk.runs.Campaign`, a campaign folder or run file(s).
        """
        points = calibration_points(campaign, **self.hold_options)
        clean = points.select(~points.gust)
        if len(clean) == 0:
            raise CalibrationError(
                "every calibration hold has the gust active (sidecar 'gust': true); "
                "the calibration needs holds without gust"
            )
        self.heldout_attitudes_deg_ = holdout_attitudes(
            clean, float(self.holdout_fraction), seed, tol_deg=self.attitude_tol_deg
        )
        train = clean.select(
            ~_in_attitudes(clean, self.heldout_attitudes_deg_, self.attitude_tol_deg)
        )
        return self.fit_points(train.hold_means(), seed=seed, quiet=quiet)

    def fit_points(
        self, points: steady.SteadyPoints, *, seed: int = 0, quiet: bool | None = None
    ) -> AircraftCalibration:
        """Fit both probes on calibration points (rig attitude and tunnel speed as truth)."""
        quiet = self.quiet if quiet is None else quiet
        options = dict(self.probe_options or {})
        self.probes_ = []
        for probe in (0, 1):
            cal = ProbeCalibrator(self.method, quiet=quiet, **options)
            cal.fit(
                points.pressures_pa[:, 5 * probe : 5 * probe + 5],
                points.alpha_deg,
                points.beta_deg,
                points.q_pa,
                seed=seed + probe,
            )
            self.probes_.append(cal)
        self.n_points_ = len(points)
        if not hasattr(self, "heldout_attitudes_deg_"):
            self.heldout_attitudes_deg_ = np.empty((0, 2))
        return self

    def flow(self, pressures_pa, rho_kgm3, *, on_low_dp: str = "nan") -> np.ndarray:
        """(N, 6) [V0, alpha0, beta0, V1, alpha1, beta1] in [m/s] and [deg].

        Parameters
        ----------
        pressures_pa : (N, 10) probe ports in run-format order (``tusk.runs.PROBE_PORTS``).
        rho_kgm3 : air density, scalar or (N,).
        on_low_dp : ``"nan"`` (default) gives NaN for samples of a probe whose port spread is
            too small; ``"raise"`` raises.
        """
        return self.flow_in_range(pressures_pa, rho_kgm3, on_low_dp=on_low_dp)[0]

    def flow_in_range(self, pressures_pa, rho_kgm3, *, on_low_dp: str = "nan"):
        """:meth:`flow` and an (N, 2) bool array: whether each probe's sample lies inside its
        calibrated range (outside it, the estimate is clipped; see ``ProbeCalibrator``)."""
        self._require_fitted()
        p = np.asarray(pressures_pa, dtype=float)
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != 10:
            raise DimensionError(
                f"pressures_pa must be (N, 10) in run-format port order, got {p.shape}"
            )
        rho = np.broadcast_to(np.asarray(rho_kgm3, dtype=float), (len(p),))
        out = np.empty((len(p), 6))
        in_range = np.empty((len(p), 2), dtype=bool)
        for probe, cal in enumerate(self.probes_):
            est = cal.predict(p[:, 5 * probe : 5 * probe + 5], on_low_dp=on_low_dp)
            out[:, 3 * probe] = est.speed_mps(rho)
            out[:, 3 * probe + 1] = est.alpha_deg
            out[:, 3 * probe + 2] = est.beta_deg
            in_range[:, probe] = est.in_range
        return out, in_range

    def flow_one(self, pressures_pa, rho_kgm3: float) -> np.ndarray:
        """Fast path for one sample: (10,) port pressures [Pa] -> (6,) as :meth:`flow`."""
        self._require_fitted()
        p = pressures_pa  # a sequence of 10 (the fast path reads it as Python floats)
        q0, a0, b0 = self.probes_[0].predict_one(p[:5])
        q1, a1, b1 = self.probes_[1].predict_one(p[5:10])
        two_over_rho = 2.0 / float(rho_kgm3)
        v0 = (q0 * two_over_rho) ** 0.5 if q0 >= 0 else float("nan")
        v1 = (q1 * two_over_rho) ** 0.5 if q1 >= 0 else float("nan")
        return np.array([v0, a0, b0, v1, a1, b1])

    # -- persistence ----------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        self._require_fitted()
        arrays, probes = {}, []
        for i, cal in enumerate(self.probes_):
            a, h = cal.to_arrays()
            arrays.update({f"probe{i}.{k}": v for k, v in a.items()})
            probes.append(h)
        arrays["heldout_attitudes_deg"] = np.asarray(
            self.heldout_attitudes_deg_, dtype=float
        ).reshape(-1, 2)
        header = {
            "params": self.get_params(),
            "probes": probes,
            "n_points": self.n_points_,
            "flow_columns": list(FLOW_COLUMNS),
        }
        return arrays, header

    @classmethod
    def from_arrays(cls, arrays, header, *, source: str = "") -> AircraftCalibration:
        from ..errors import ModelFileError

        try:
            cal = cls(**header["params"])
            cal.probes_ = []
            for i, h in enumerate(header["probes"]):
                prefix = f"probe{i}."
                sub = {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
                cal.probes_.append(ProbeCalibrator.from_arrays(sub, h, source=source))
            cal.heldout_attitudes_deg_ = arrays["heldout_attitudes_deg"]
            cal.n_points_ = int(header["n_points"])
        except (KeyError, TypeError) as exc:
            raise ModelFileError(f"{source}: not a valid aircraft calibration ({exc!r})") from exc
        if len(cal.probes_) != 2:
            raise ModelFileError(
                f"{source}: an aircraft calibration holds 2 probes, found {len(cal.probes_)}"
            )
        return cal

    def save(self, path):
        """Write as safetensors weights plus a JSON header; read back with ``load_calibration``."""
        from .persistence import save_calibration

        return save_calibration(self, path)


def calibrate_campaign(
    campaign, *, method: str = "nn", seed: int = 0, quiet: bool = True, **options
) -> AircraftCalibration:
    """Fit an :class:`AircraftCalibration` on ``campaign`` (options as its constructor)."""
    return AircraftCalibration(method, quiet=quiet, **options).fit_campaign(campaign, seed=seed)


@dataclass
class SubsetResult:
    """Estimates on one subset of steady samples (``"clean"`` held-out or ``"gust"``)."""

    name: str
    points: steady.SteadyPoints
    flow: np.ndarray  # (N, 6) as AircraftCalibration.flow
    in_range: np.ndarray  # (N, 2) each probe's sample inside its calibrated range
    in_sample: bool = False
    stats: dict = field(default_factory=dict)

    def hold_flow(self) -> tuple[np.ndarray, np.ndarray]:
        """Per hold: mean estimated flow (K, 6) and truth (K, 3) [V, alpha, beta]."""
        ids = np.unique(self.points.hold)
        est = np.array([np.nanmean(self.flow[self.points.hold == h], axis=0) for h in ids])
        pts = self.points
        truth = np.array(
            [
                [
                    pts.speed_mps[pts.hold == h].mean(),
                    pts.alpha_deg[pts.hold == h].mean(),
                    pts.beta_deg[pts.hold == h].mean(),
                ]
                for h in ids
            ]
        )
        return est, truth


def _subset_stats(result: SubsetResult) -> dict:
    stats = {}
    pts = result.points
    hold_est, hold_truth = result.hold_flow()
    for probe in (0, 1):
        c = 3 * probe
        samples = flow_errors(
            result.flow[:, c + 1],
            result.flow[:, c + 2],
            pts.alpha_deg,
            pts.beta_deg,
            speed_mps=result.flow[:, c],
            speed_true_mps=pts.speed_mps,
        )
        holds = flow_errors(
            hold_est[:, c + 1],
            hold_est[:, c + 2],
            hold_truth[:, 1],
            hold_truth[:, 2],
            speed_mps=hold_est[:, c],
            speed_true_mps=hold_truth[:, 0],
        )
        samples["out_of_range_pct"] = 100.0 * float(np.mean(~result.in_range[:, probe]))
        stats[f"probe{probe}"] = {"points": holds, "samples": samples}
    return stats


def evaluate_campaign(calibration: AircraftCalibration, campaign) -> dict[str, SubsetResult]:
    """Score ``calibration`` on the steady samples of ``campaign``'s calibration runs.

    Returns ``{"clean": ..., "gust": ...}`` (``gust`` only where gust runs exist). ``clean`` holds
    the held-out attitudes of the runs without gust (or every clean hold, flagged ``in_sample``,
    when the calibration held none out). ``stats`` of each: per probe, ``points`` (one estimate
    per hold: the mean over its samples) and ``samples`` (every steady sample), as
    :func:`~tusk.calibration.metrics.flow_errors` with V in %.
    """
    calibration._require_fitted()
    points = calibration_points(campaign, **calibration.hold_options)
    out = {}
    clean = points.select(~points.gust)
    held = calibration.heldout_attitudes_deg_
    if len(clean):
        in_sample = len(held) == 0
        if not in_sample:
            clean = clean.select(_in_attitudes(clean, held, calibration.attitude_tol_deg))
        out["clean"] = SubsetResult(
            "clean",
            clean,
            *calibration.flow_in_range(clean.pressures_pa, clean.rho_kgm3),
            in_sample,
        )
    gust = points.select(points.gust)
    if len(gust):
        out["gust"] = SubsetResult(
            "gust", gust, *calibration.flow_in_range(gust.pressures_pa, gust.rho_kgm3)
        )
    for result in out.values():
        if len(result.points):
            result.stats = _subset_stats(result)
    return out

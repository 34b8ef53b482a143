"""ProbeCalibrator: pressures of one five-hole probe -> q, alpha, beta (scikit-learn contract).

Two methods behind one estimator:

- ``"nn"``: the paper's data-driven calibration f(Cp_1..Cp_5) -> (Cd, alpha, beta), an
  ensemble of small MLPs, each with the Treaster-Yocum polynomial as a trainable skip term
  (:mod:`tusk.calibration.neural`, :mod:`tusk.calibration.nn_design`); back, q = Cd dp and
  V = sqrt(2 dp Cd / rho). With ``inputs="cp+cs"`` (the default) f also sees the static
  coefficient C_s = p_max / dp, which ties the port pressures to the static reference; see
  docs/calibration.md for why that matters for q and when to use ``inputs="cp"`` (the paper's
  inputs exactly, insensitive to the reference pressure).
- ``"polynomial"``: the classical Treaster-Yocum reduction (:mod:`tusk.calibration.polynomial`).

``__init__`` stores hyperparameters only; ``fit`` returns ``self``; the fitted state ends in
``_``; :meth:`predict` before :meth:`fit` raises :class:`~tusk.errors.NotFittedError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError, ConfigError, DimensionError, NotFittedError
from ..persist import fingerprint
from . import neural, polynomial
from .features import MIN_DP_PA, as_pressures, speed_from_q, treaster_yocum
from .nn_design import INPUTS, POLY_SCALE, nn_design, skip_targets, skip_terms

METHODS = ("nn", "polynomial")
OUT_OF_RANGE = ("clip", "nan", "extrapolate")


@dataclass
class ProbeEstimate:
    """Calibrated flow of N samples of one probe.

    Attributes
    ----------
    alpha_deg, beta_deg : (N,) flow angles [deg].
    q_pa : (N,) dynamic pressure [Pa].
    dp_pa : (N,) port pressure spread p_max - p_min [Pa].
    valid : (N,) False where the spread was too small (then the other fields are NaN).
    in_range : (N,) False where the sample lies outside the calibrated range (see the
        calibrator's ``out_of_range``).
    """

    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    q_pa: np.ndarray
    dp_pa: np.ndarray
    valid: np.ndarray
    in_range: np.ndarray | None = None

    @property
    def cd(self) -> np.ndarray:
        """Cd = q / dp."""
        return self.q_pa / self.dp_pa

    def speed_mps(self, rho_kgm3) -> np.ndarray:
        """Airspeed V = sqrt(2 q / rho) = sqrt(2 dp Cd / rho) [m/s] for density ``rho_kgm3``."""
        return speed_from_q(self.q_pa, rho_kgm3)

    def __len__(self) -> int:
        return len(self.q_pa)


class ProbeCalibrator:
    """Calibration of one five-hole probe.

    Parameters
    ----------
    method : ``"nn"`` (neural, default) or ``"polynomial"`` (Treaster-Yocum).
    degree : degree of the polynomial (the baseline's map, or the neural calibrator's skip
        term); None chooses it per output from ``degrees`` by k-fold cross-validation on the
        calibration points.
    degrees : candidate degrees for that choice.
    inputs : ``"cp+cs"`` (Cp_1..Cp_5 and C_s = p_max / dp) or ``"cp"`` (Cp_1..Cp_5 only).
    width, depth : hidden layer width and count of each ensemble member.
    folds, repeats : the ensemble has ``folds * repeats`` members, each early-stopped on its own
        fold of the calibration points (``repeats`` fresh partitions); ``folds`` is also the fold
        count of the polynomial degree choice.
    max_steps, inner_iter, patience : L-BFGS budget: outer steps of ``inner_iter`` iterations,
        stopping after ``patience`` outer steps without improvement on the held-out folds.
    min_dp_pa : smallest usable port pressure spread [Pa] (see
        :func:`~tusk.calibration.features.probe_features`).
    out_of_range : what :meth:`predict` does with a sample outside the calibrated range (the
        box of the calibration points' Treaster-Yocum coefficients C_alpha, C_beta, widened by
        ``range_margin`` of its size on each side): ``"clip"`` (default) evaluates the
        polynomial terms at the nearest point of the box, so estimates stay bounded, ``"nan"``
        returns NaN, ``"extrapolate"`` evaluates the map as it is (a polynomial can then run
        away). The estimate's ``in_range`` flags such samples.
    range_margin : widening of the calibrated box, as a fraction of its size.
    quiet : no progress display while fitting.
    """

    def __init__(
        self,
        method: str = "nn",
        *,
        degree: int | None = None,
        degrees: tuple[int, ...] = polynomial.DEGREES,
        inputs: str = "cp+cs",
        width: int = 16,
        depth: int = 2,
        folds: int = 5,
        repeats: int = 1,
        max_steps: int = 100,
        inner_iter: int = 20,
        patience: int = 15,
        min_dp_pa: float = MIN_DP_PA,
        out_of_range: str = "clip",
        range_margin: float = 0.05,
        quiet: bool = True,
    ) -> None:
        self.method = method
        self.degree = degree
        self.degrees = degrees
        self.inputs = inputs
        self.width = width
        self.depth = depth
        self.folds = folds
        self.repeats = repeats
        self.max_steps = max_steps
        self.inner_iter = inner_iter
        self.patience = patience
        self.min_dp_pa = min_dp_pa
        self.out_of_range = out_of_range
        self.range_margin = range_margin
        self.quiet = quiet

    # -- scikit-learn style parameters ------------------------------------------------------
    _PARAMS = (
        "method",
        "degree",
        "degrees",
        "inputs",
        "width",
        "depth",
        "folds",
        "repeats",
        "max_steps",
        "inner_iter",
        "patience",
        "min_dp_pa",
        "out_of_range",
        "range_margin",
        "quiet",
    )

    def get_params(self) -> dict:
        """Hyperparameters as a dict (JSON-serializable)."""
        params = {k: getattr(self, k) for k in self._PARAMS}
        params["degrees"] = [int(d) for d in params["degrees"]]
        return params

    def _check_params(self) -> None:
        if self.method not in METHODS:
            raise ConfigError("method", f"{self.method!r}; use one of {METHODS}")
        if self.out_of_range not in OUT_OF_RANGE:
            raise ConfigError("out_of_range", f"{self.out_of_range!r}; use one of {OUT_OF_RANGE}")
        if not float(self.range_margin) >= 0:
            raise ConfigError("range_margin", f"{self.range_margin!r}; give a value >= 0")
        if self.inputs not in INPUTS:
            raise ConfigError("inputs", f"{self.inputs!r}; use one of {INPUTS}")
        for name in ("width", "depth", "repeats", "max_steps", "inner_iter", "patience"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(name, f"{getattr(self, name)!r}; give a positive integer")
        if self.degree is not None and not 1 <= int(self.degree) <= 10:
            raise ConfigError("degree", f"{self.degree!r}; give 1..10 or None")
        if not self.degrees or any(not 1 <= int(d) <= 10 for d in self.degrees):
            raise ConfigError("degrees", f"{self.degrees!r}; give a non-empty list of 1..10")

    @property
    def is_fitted(self) -> bool:
        return hasattr(self, "method_")

    def _require_fitted(self) -> None:
        if not self.is_fitted:
            raise NotFittedError(
                "this ProbeCalibrator is not fitted yet: call fit(...) or "
                "load one with tusk.calibration.load_calibration(path)"
            )

    # -- fit ------------------------------------------------------------------------------------
    def fit(
        self, pressures_pa, alpha_deg, beta_deg, q_pa, *, seed: int = 0, quiet: bool | None = None
    ) -> ProbeCalibrator:
        """Fit on calibration points.

        Parameters
        ----------
        pressures_pa : (N, 5) port pressures relative to static [Pa], ports 1..5.
        alpha_deg, beta_deg : (N,) true flow angles [deg].
        q_pa : (N,) true dynamic pressure [Pa].
        seed : seeds the folds and the weight initialization; equal seeds give equal fits (CPU).
        quiet : overrides the ``quiet`` hyperparameter for this call.
        """
        self._check_params()
        p = as_pressures(pressures_pa)
        truth = [np.asarray(a, dtype=float).ravel() for a in (alpha_deg, beta_deg, q_pa)]
        for name, a in zip(("alpha_deg", "beta_deg", "q_pa"), truth, strict=True):
            if a.shape != (len(p),):
                raise DimensionError(
                    f"{name} has {a.shape[0]} values, pressures_pa has {len(p)} rows"
                )
            if not np.isfinite(a).all():
                raise CalibrationError(
                    f"{name} has {int((~np.isfinite(a)).sum())} non-finite values"
                )
        if not np.isfinite(p).all():
            raise CalibrationError(
                f"pressures_pa has {int((~np.isfinite(p)).sum())} non-finite values"
            )
        alpha, beta, q = truth
        if (q <= 0).any():
            raise CalibrationError(f"q_pa must be positive, got min {q.min():g} Pa")
        quiet = self.quiet if quiet is None else quiet
        self.__dict__.pop("_fast_cache", None)  # constants of the fast path of an earlier fit
        if self.method == "nn":
            self._fit_nn(p, alpha, beta, q, seed, quiet)
        else:
            self._fit_polynomial(p, alpha, beta, q, seed)
        self.method_ = self.method
        self.n_points_ = len(p)
        self.fingerprint_ = fingerprint(p, alpha, beta, q)
        self.seed_ = int(seed)
        return self

    def _fit_nn(self, p, alpha, beta, q, seed, quiet) -> None:
        design = nn_design(p, self.inputs, min_dp_pa=self.min_dp_pa, on_low_dp="raise")
        cd = q / design.feats.dp_pa
        y = np.column_stack([cd, alpha, beta])
        targets = skip_targets(design, cd, alpha, beta, self.inputs)
        self.skip_degree_, self.cv_rmse_ = self._choose_degrees(design.u, design.v, targets, seed)
        self.range_ = self._box(np.column_stack([design.u, design.v]))
        phi, offset = skip_terms(design, self.skip_degree_, self.inputs)
        self.x_mean_, self.x_std_ = design.x.mean(axis=0), design.x.std(axis=0)
        self.x_std_[self.x_std_ == 0] = 1.0
        self.y_mean_, self.y_std_ = y.mean(axis=0), y.std(axis=0)
        self.y_std_[self.y_std_ == 0] = 1.0
        phi_n = phi / self.y_std_
        offset_n = (offset - self.y_mean_) / self.y_std_
        held = neural.fold_masks(len(p), int(self.folds), seed, repeats=int(self.repeats))
        self.params_, self.train_info_ = neural.train_ensemble(
            (design.x - self.x_mean_) / self.x_std_,
            phi_n,
            offset_n,
            (y - self.y_mean_) / self.y_std_,
            held,
            width=int(self.width),
            depth=int(self.depth),
            max_steps=int(self.max_steps),
            inner_iter=int(self.inner_iter),
            patience=int(self.patience),
            seed=seed,
            quiet=quiet,
        )

    def _box(self, z: np.ndarray) -> np.ndarray:
        """(2, n) calibrated range of the columns of ``z``, widened by ``range_margin``."""
        lo, hi = z.min(axis=0), z.max(axis=0)
        pad = float(self.range_margin) * (hi - lo)
        return np.stack([lo - pad, hi + pad])

    def _in_box(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``out_of_range`` to the rows of ``z``; return them and the in-range flags."""
        lo, hi = self.range_[0, : z.shape[1]], self.range_[1, : z.shape[1]]
        inside = np.all((z >= lo) & (z <= hi), axis=1)
        if self.out_of_range == "clip":
            z = np.clip(z, lo, hi)
        elif self.out_of_range == "nan":
            z = np.where(inside[:, None], z, np.nan)
        return z, inside

    def _choose_degrees(self, u, v, targets: dict, seed: int) -> tuple[dict, dict]:
        """Degree per output: the fixed ``degree`` or the CV choice among ``degrees``."""
        degrees, scores = {}, {}
        for name, target in targets.items():
            if self.degree is None:
                degrees[name], scores[name] = polynomial.choose_degree(
                    u, v, target, self.degrees, folds=int(self.folds), seed=seed
                )
            else:
                degrees[name] = int(self.degree)
        return degrees, scores

    def _fit_polynomial(self, p, alpha, beta, q, seed) -> None:
        c_alpha, c_beta, _, d = treaster_yocum(p, min_dp_pa=self.min_dp_pa)
        u, v = c_alpha / POLY_SCALE, c_beta / POLY_SCALE
        self.range_ = self._box(np.column_stack([u, v]))
        targets = {"alpha_deg": alpha, "beta_deg": beta, "ct": (p[:, 0] - q) / d}
        self.degree_, self.cv_rmse_ = self._choose_degrees(u, v, targets, seed)
        self.coef_ = {
            name: polynomial.fit_polynomial(u, v, target, self.degree_[name])
            for name, target in targets.items()
        }

    # -- predict --------------------------------------------------------------------------------
    def predict(self, pressures_pa, *, on_low_dp: str = "raise") -> ProbeEstimate:
        """Calibrated q, alpha, beta of (N, 5) port pressures [Pa].

        ``on_low_dp="nan"`` returns NaN (and ``valid`` False) for samples whose spread is below
        ``min_dp_pa`` instead of raising :class:`~tusk.errors.CalibrationError`.
        """
        self._require_fitted()
        p = as_pressures(pressures_pa)
        if self.method_ == "nn":
            design = nn_design(p, self.inputs, min_dp_pa=self.min_dp_pa, on_low_dp=on_low_dp)
            z, inside = self._in_box(np.column_stack([design.u, design.v]))
            design.u, design.v = z[:, 0], z[:, 1]
            phi, offset = skip_terms(design, self.skip_degree_, self.inputs)
            xn = np.nan_to_num((design.x - self.x_mean_) / self.x_std_)
            yn = neural.ensemble_mean(
                self.params_, xn, phi / self.y_std_, (offset - self.y_mean_) / self.y_std_
            )
            y = (yn * self.y_std_ + self.y_mean_).T
            y[:, ~(design.valid & np.isfinite(z).all(axis=1))] = np.nan
            dp = design.feats.dp_pa
            return ProbeEstimate(y[1], y[2], y[0] * dp, dp, design.valid, inside & design.valid)
        c_alpha, c_beta, _, d = treaster_yocum(p, min_dp_pa=self.min_dp_pa, on_low_dp=on_low_dp)
        uv, inside = self._in_box(np.column_stack([c_alpha, c_beta]) / POLY_SCALE)
        out = {k: polynomial.eval_polynomial(uv[:, 0], uv[:, 1], c) for k, c in self.coef_.items()}
        q = p[:, 0] - out["ct"] * d
        valid = np.isfinite(d)
        return ProbeEstimate(
            out["alpha_deg"],
            out["beta_deg"],
            q,
            p.max(axis=1) - p.min(axis=1),
            valid,
            inside & valid,
        )

    def predict_one(self, pressures_pa) -> tuple[float, float, float]:
        """Fast path for one sample of 5 port pressures [Pa]: ``(q_pa, alpha_deg, beta_deg)``.

        For the onboard loop: no validation beyond the spread guard, which gives NaNs; equal
        to :meth:`predict` to rounding.
        """
        self._require_fitted()
        from .fastpath import nn_predict_one, polynomial_predict_one

        if len(pressures_pa) != 5:
            raise DimensionError(f"predict_one takes 5 port pressures, got {len(pressures_pa)}")
        if self.method_ == "nn":
            return nn_predict_one(self, pressures_pa)
        return polynomial_predict_one(self, pressures_pa)

    # -- persistence ----------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        """Fitted state as (arrays, JSON header), for :mod:`tusk.persist`."""
        from .persistence import probe_to_arrays

        self._require_fitted()
        return probe_to_arrays(self)

    @classmethod
    def from_arrays(cls, arrays: dict, header: dict, *, source: str = "") -> ProbeCalibrator:
        """Rebuild a fitted calibrator from :meth:`to_arrays` output."""
        from .persistence import probe_from_arrays

        return probe_from_arrays(cls, arrays, header, source=source)

    def save(self, path):
        """Write the fitted calibration as safetensors weights plus a JSON header."""
        from .persistence import save_calibration

        return save_calibration(self, path)

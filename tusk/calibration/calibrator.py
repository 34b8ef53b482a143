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

from ..errors import CalibrationError, DimensionError, NotFittedError
from ..persist import fingerprint
from . import neural, polynomial
from .features import MIN_DP_PA, as_pressures, speed_from_q, treaster_yocum
from .nn_design import INPUTS, OUTPUTS, POLY_SCALE, nn_design, skip_targets, skip_terms

METHODS = ("nn", "polynomial")


@dataclass
class ProbeEstimate:
    """Calibrated flow of N samples of one probe.

    Attributes
    ----------
    alpha_deg, beta_deg : (N,) flow angles [deg].
    q_pa : (N,) dynamic pressure [Pa].
    dp_pa : (N,) port pressure spread p_max - p_min [Pa].
    valid : (N,) False where the spread was too small (then the other fields are NaN).
    """

    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    q_pa: np.ndarray
    dp_pa: np.ndarray
    valid: np.ndarray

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
    quiet : no progress display while fitting.
    """

    def __init__(
        self,
        method: str = "nn",
        *,
        degree: int | None = None,
        degrees: tuple[int, ...] = polynomial.DEGREES,
        inputs: str = "cp+cs",
        width: int = 32,
        depth: int = 2,
        folds: int = 5,
        repeats: int = 1,
        max_steps: int = 100,
        inner_iter: int = 20,
        patience: int = 15,
        min_dp_pa: float = MIN_DP_PA,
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
        "quiet",
    )

    def get_params(self) -> dict:
        """Hyperparameters as a dict (JSON-serializable)."""
        params = {k: getattr(self, k) for k in self._PARAMS}
        params["degrees"] = [int(d) for d in params["degrees"]]
        return params

    def _check_params(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs must be one of {INPUTS}, got {self.inputs!r}")
        for name in ("width", "depth", "repeats", "max_steps", "inner_iter", "patience"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if self.degree is not None and not 1 <= int(self.degree) <= 10:
            raise ValueError(f"degree must be 1..10 or None, got {self.degree!r}")
        if not self.degrees or any(not 1 <= int(d) <= 10 for d in self.degrees):
            raise ValueError(f"degrees must be a non-empty list of 1..10, got {self.degrees!r}")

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
            phi, offset = skip_terms(design, self.skip_degree_, self.inputs)
            xn = np.nan_to_num((design.x - self.x_mean_) / self.x_std_)
            yn = neural.forward(
                self.params_, xn, phi / self.y_std_, (offset - self.y_mean_) / self.y_std_
            ).mean(axis=0)
            y = (yn * self.y_std_ + self.y_mean_).T
            y[:, ~design.valid] = np.nan
            dp = design.feats.dp_pa
            return ProbeEstimate(y[1], y[2], y[0] * dp, dp, design.valid)
        c_alpha, c_beta, _, d = treaster_yocum(p, min_dp_pa=self.min_dp_pa, on_low_dp=on_low_dp)
        u, v = c_alpha / POLY_SCALE, c_beta / POLY_SCALE
        out = {k: polynomial.eval_polynomial(u, v, c) for k, c in self.coef_.items()}
        q = p[:, 0] - out["ct"] * d
        valid = np.isfinite(d) & np.isfinite(q)
        return ProbeEstimate(
            out["alpha_deg"], out["beta_deg"], q, p.max(axis=1) - p.min(axis=1), valid
        )

    def predict_one(self, pressures_pa) -> tuple[float, float, float]:
        """Fast path for one sample of 5 port pressures [Pa]: ``(q_pa, alpha_deg, beta_deg)``.

        For the onboard loop: no validation beyond the spread guard, which gives NaNs.
        """
        self._require_fitted()
        p = np.asarray(pressures_pa, dtype=float)
        if self.method_ != "nn":
            est = self.predict(p[None, :], on_low_dp="nan")
            return float(est.q_pa[0]), float(est.alpha_deg[0]), float(est.beta_deg[0])
        p_max = p.max()
        dp = p_max - p.min()
        if not dp >= self.min_dp_pa:
            return float("nan"), float("nan"), float("nan")
        cp = (p_max - p) / dp
        e = 0.25 * (cp[1] + cp[2] + cp[3] + cp[4]) - cp[0]
        if not e * dp >= self.min_dp_pa:
            return float("nan"), float("nan"), float("nan")
        fast = self._fast_
        u, v = (cp[1] - cp[2]) / (e * POLY_SCALE), (cp[3] - cp[4]) / (e * POLY_SCALE)
        mono = u ** fast["pu"] * v ** fast["pv"]
        phi = mono[:, None] * fast["mask"]
        if self.inputs == "cp+cs":
            cs = p_max / dp
            phi[:, 0] *= -e
            x = np.append(cp, cs)
            offset = fast["offset0"].copy()
            offset[0] += (cs - cp[0]) * fast["inv_std"][0]
        else:
            phi[:, 0] *= e
            x = cp
            offset = fast["offset0"]
        y = neural.forward_one(
            self.params_,
            (x - self.x_mean_) * fast["inv_x_std"],
            phi * fast["inv_std"],
            offset,
            int(self.depth),
        )
        y = y * self.y_std_ + self.y_mean_
        return float(y[0] * dp), float(y[1]), float(y[2])

    @property
    def _fast_(self) -> dict:
        """Constants of :meth:`predict_one`, computed once."""
        cache = getattr(self, "_fast_cache", None)
        if cache is None:
            k = self.params_["w_skip"].shape[1]
            degree = max(int(d) for d in self.skip_degree_.values())
            pu = np.array([t - j for t in range(degree + 1) for j in range(t + 1)], dtype=float)[
                :k
            ]
            pv = np.array([j for t in range(degree + 1) for j in range(t + 1)], dtype=float)[:k]
            mask = np.zeros((k, len(OUTPUTS)))
            for o, name in enumerate(OUTPUTS):
                mask[: polynomial.n_terms(int(self.skip_degree_[name])), o] = 1.0
            cache = {
                "pu": pu,
                "pv": pv,
                "mask": mask,
                "inv_std": 1.0 / self.y_std_,
                "inv_x_std": 1.0 / self.x_std_,
                "offset0": -self.y_mean_ / self.y_std_,
            }
            self._fast_cache = cache
        return cache

    # -- persistence ----------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        """Fitted state as (arrays, JSON header), for :mod:`tusk.persist`."""
        self._require_fitted()
        header = {
            "method": self.method_,
            "params": self.get_params(),
            "n_points": self.n_points_,
            "fingerprint": self.fingerprint_,
            "seed": self.seed_,
        }
        if self.method_ == "nn":
            arrays = {f"nn.{k}": v for k, v in self.params_.items()}
            arrays.update(
                {
                    "x_mean": self.x_mean_,
                    "x_std": self.x_std_,
                    "y_mean": self.y_mean_,
                    "y_std": self.y_std_,
                }
            )
            header["train_info"] = self.train_info_
            header["outputs"] = list(OUTPUTS)
            header["skip_degree"] = self.skip_degree_
            header["cv_rmse"] = {
                k: {str(d): s for d, s in v.items()} for k, v in self.cv_rmse_.items()
            }
            header["poly_scale"] = POLY_SCALE
        else:
            arrays = {f"poly.{k}": v for k, v in self.coef_.items()}
            header["degree"] = self.degree_
            header["cv_rmse"] = {
                k: {str(d): s for d, s in v.items()} for k, v in self.cv_rmse_.items()
            }
            header["poly_scale"] = POLY_SCALE
        return arrays, header

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], header: dict, *, source: str = ""
    ) -> ProbeCalibrator:
        """Rebuild a fitted calibrator from :meth:`to_arrays` output."""
        from ..errors import ModelFileError

        try:
            params = dict(header["params"])
            params["degrees"] = tuple(params["degrees"])
            cal = cls(**params)
            cal.method_ = header["method"]
            cal.n_points_ = int(header["n_points"])
            cal.fingerprint_ = header["fingerprint"]
            cal.seed_ = int(header["seed"])
            if cal.method_ == "nn":
                cal.params_ = {k[3:]: v for k, v in arrays.items() if k.startswith("nn.")}
                cal.x_mean_, cal.x_std_ = arrays["x_mean"], arrays["x_std"]
                cal.y_mean_, cal.y_std_ = arrays["y_mean"], arrays["y_std"]
                cal.train_info_ = header.get("train_info", {})
                cal.skip_degree_ = {k: int(d) for k, d in header["skip_degree"].items()}
                cal.cv_rmse_ = {
                    k: {int(d): s for d, s in v.items()} for k, v in header["cv_rmse"].items()
                }
            else:
                cal.coef_ = {k[5:]: v for k, v in arrays.items() if k.startswith("poly.")}
                cal.degree_ = dict(header["degree"])
                cal.cv_rmse_ = {
                    k: {int(d): s for d, s in v.items()} for k, v in header["cv_rmse"].items()
                }
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"{source}: not a valid probe calibration ({exc!r})") from exc
        return cal

    def save(self, path):
        """Write the fitted calibration as safetensors weights plus a JSON header."""
        from .persistence import save_calibration

        return save_calibration(self, path)

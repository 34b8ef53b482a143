"""A small least-squares control-affine wrench model on raw pressures: a fallback base model.

.. math::

    y = W_A \\phi(p) + \\sum_j (W_j \\phi(p))\\, u_j, \\qquad \\phi(p) = [1, p / p_{ref}]

p: the ten probe port and seven wing tap pressures [Pa] as recorded (no probe calibration
needed); u: the commanded deflections [deg]. Pressures scale with dynamic pressure, and so do
aerodynamic loads, which is why a model linear in p with control terms linear in p is a fair
first model. Fitted by ridge least squares in closed form. Useful when no trained network is at
hand (``tusk diagnose linear DATA`` fits it on the campaign's training runs) and in tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import NotFittedError
from ..persist import fingerprint, load_arrays, save_arrays
from ..runs import CONTROLS, PROBE_PORTS, TAPS, WRENCH, Run

KIND = "tusk-linear-affine-model"
OBS_COLUMNS = (*PROBE_PORTS, *TAPS)


FIT_ROWS = 65536  # rows of the design per block of the fit (about 47 MB of float64)


class LinearAffineModel:
    """y = A(p) + B(p) u with A and B linear in the recorded pressures.

    Parameters
    ----------
    ridge : Tikhonov weight relative to the mean diagonal of the normal matrix.
    """

    input_columns = (*OBS_COLUMNS, *CONTROLS)
    # the wrench-model contract: the observation is the recorded pressures, no calibration
    name = "linear"
    taps = True
    affine = True
    calibration = None
    needs_calibration = False
    obs_names = OBS_COLUMNS
    n_obs = len(OBS_COLUMNS)

    def __init__(self, *, ridge: float = 1e-6) -> None:
        self.ridge = ridge

    def __repr__(self) -> str:
        return f"LinearAffineModel(ridge={self.ridge:g})"

    def observe(self, run: Run) -> np.ndarray:
        """The recorded pressures (N, 17) [Pa]."""
        return run.matrix(OBS_COLUMNS)

    def observation(self, run: Run, calibration=None, *, invalid: str = "raise") -> np.ndarray:
        """The recorded pressures (N, 17) [Pa] (no calibration: ``calibration`` is unused)."""
        run.require(OBS_COLUMNS, "observation for the linear wrench model")
        return self.observe(run)

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float) -> np.ndarray:
        """One onboard frame: probe pressures (10,) and taps (7,) [Pa] -> (17,)."""
        return np.concatenate([np.ravel(pressures_pa), np.ravel(taps_pa)]).astype(float)

    def _phi(self, o: np.ndarray) -> np.ndarray:
        if not hasattr(self, "center_"):
            self._check()
        return np.hstack([np.ones((len(o), 1)), (o - self.center_) / self.scale_])

    def _design(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        phi = self._phi(o)
        return np.hstack([phi] + [phi * u[:, j : j + 1] for j in range(u.shape[1])])

    def fit(self, runs: Sequence[Run]) -> LinearAffineModel:
        """Fit on ``runs`` (each with pressures, commands and the measured wrench)."""
        o = np.vstack([self.observe(r) for r in runs])
        u = np.vstack([r.matrix(CONTROLS) for r in runs])
        y = np.vstack([r.matrix(WRENCH) for r in runs])
        self.center_ = o.mean(axis=0)
        self.scale_ = o.std(axis=0) + 1e-9
        # the normal equations summed over blocks of rows: the (N, 90) design of a lab-scale
        # campaign's training runs is never formed whole (the paper campaign's is one block)
        g, h = 0.0, 0.0
        for lo in range(0, len(o), FIT_ROWS):
            x = self._design(o[lo : lo + FIT_ROWS], u[lo : lo + FIT_ROWS])
            g, h = g + x.T @ x, h + x.T @ y[lo : lo + FIT_ROWS]
        g[np.diag_indices_from(g)] += self.ridge * np.trace(g) / len(g)
        self.coef_ = np.linalg.solve(g, h)  # (5 * 18, 6)
        self.fingerprint_ = fingerprint(o, u, y)
        self.trained_on = tuple(r.name for r in runs)
        return self

    def _check(self) -> None:
        if not hasattr(self, "center_"):
            raise NotFittedError("LinearAffineModel is not fitted; call fit(runs) or load(path)")

    def predict(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Wrench (N, 6) [N, N m] for pressures o (N, 17) [Pa] and controls u (N, 4) [deg]."""
        return self._design(np.asarray(o, float), np.asarray(u, float)) @ self.coef_

    def affine_terms(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (N, 6) and B (N, 6, 4), exact."""
        phi = self._phi(np.asarray(o, float))
        k = phi.shape[1]
        a = phi @ self.coef_[:k]
        b = np.stack(
            [phi @ self.coef_[k * (j + 1) : k * (j + 2)] for j in range(len(CONTROLS))], axis=2
        )
        return a, b

    def save(self, path: str | Path) -> Path:
        self._check()
        arrays = {"coef": self.coef_, "center": self.center_, "scale": self.scale_}
        header = {
            "observation": list(OBS_COLUMNS),
            "controls": list(CONTROLS),
            "outputs": list(WRENCH),
            "ridge": self.ridge,
            "data": self.fingerprint_,
            "trained_on": list(getattr(self, "trained_on", ())),
        }
        return save_arrays(path, arrays, header, kind=KIND)

    @classmethod
    def load(cls, path: str | Path) -> LinearAffineModel:
        arrays, header = load_arrays(path, kind=KIND)
        model = cls(ridge=float(header.get("ridge", 1e-6)))
        model.coef_, model.center_ = arrays["coef"], arrays["center"]
        model.scale_ = arrays["scale"]
        model.fingerprint_ = header.get("data", "")
        model.trained_on = tuple(header.get("trained_on", ()))
        return model

"""Classical baseline: Treaster-Yocum coefficients with least-squares polynomial maps.

alpha, beta and the total-pressure coefficient C_t = (p_1 - p_t) / D are each a polynomial of
total degree d in (C_alpha, C_beta) (see :func:`~tusk.calibration.features.treaster_yocum`);
back, q = p_t - p_s = p_1 - C_t D with the port pressures relative to static (p_s = 0). The
degree is given, or chosen per output by k-fold cross-validation on the calibration points.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError, DimensionError

DEGREES = (3, 4, 5, 6)


def n_terms(degree: int) -> int:
    """Number of monomials u^i v^j with i + j <= degree."""
    return (degree + 1) * (degree + 2) // 2


def monomials(u: np.ndarray, v: np.ndarray, degree: int) -> np.ndarray:
    """(N, n_terms(degree)) design matrix of u^i v^j, i + j <= degree, graded by total degree
    (1, u, v, u^2, u v, v^2, ...), so a lower degree's columns are a prefix of a higher one's."""
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    return np.column_stack([u ** (t - j) * v**j for t in range(degree + 1) for j in range(t + 1)])


def fit_polynomial(u, v, target, degree: int) -> np.ndarray:
    """Least-squares coefficients of ``target`` as a polynomial of ``degree`` in (u, v)."""
    design = monomials(u, v, degree)
    if design.shape[1] > len(target):
        raise CalibrationError(
            f"degree {degree} has {design.shape[1]} terms, more than the "
            f"{len(target)} calibration points; lower the degree or add points"
        )
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    return coef


def eval_polynomial(u, v, coef: np.ndarray) -> np.ndarray:
    """Evaluate coefficients from :func:`fit_polynomial` (the degree follows from their count)."""
    n = len(coef)
    degree = int(round((np.sqrt(8 * n + 1) - 3) / 2))
    if n_terms(degree) != n:
        raise DimensionError(f"{n} coefficients do not make a full polynomial in two variables")
    return monomials(np.asarray(u, float), np.asarray(v, float), degree) @ coef


def cv_rmse(u, v, target, degree: int, *, folds: int = 5, seed: int = 0) -> float:
    """k-fold cross-validated rms error of a degree-``degree`` fit."""
    n = len(target)
    perm = np.random.default_rng(seed).permutation(n)
    sq = 0.0
    for part in np.array_split(perm, folds):
        train = np.ones(n, dtype=bool)
        train[part] = False
        coef = fit_polynomial(u[train], v[train], target[train], degree)
        sq += float(np.sum((eval_polynomial(u[part], v[part], coef) - target[part]) ** 2))
    return float(np.sqrt(sq / n))


def choose_degree(
    u, v, target, degrees=DEGREES, *, folds: int = 5, seed: int = 0
) -> tuple[int, dict]:
    """Degree with the smallest cross-validated rms error; also every degree's score."""
    scores = {int(d): cv_rmse(u, v, target, int(d), folds=folds, seed=seed) for d in degrees}
    return min(scores, key=scores.get), scores

"""The servo's sequential stages compiled: the loop over time of
:func:`tusk.residuals.actuator.rate_and_backlash_runs` in numba.

The loop is the only sequential part of simulating a servo model, and in numpy it costs a few
array operations per sample on small arrays (the models, runs and surfaces side by side): the
diagnosis simulates some 250 models, in chunks that fit its memory budget, and on a long
campaign the Python overhead of those steps was most of the actuator family's time. Compiled,
each step is a few floating-point operations per value, the same ones in the same order as the
numpy loop (no fast-math), so the values are the same.

Optional: with numba installed (``pip install 'tusk-control[fast]'``) :data:`AVAILABLE` is
True; the kernel is compiled at its first use and cached on disk (``cache=True``).
``TUSK_NO_NUMBA=1`` switches it off (the tests compare both paths).
"""

from __future__ import annotations

import os
from importlib.util import find_spec

import numpy as np

AVAILABLE = not os.environ.get("TUSK_NO_NUMBA") and find_spec("numba") is not None
_compiled = None


def _stages(x_all, limit, alpha, half, motor, shaft, out, stride):  # pragma: no cover (numba)
    """In place: ``motor``, ``shaft`` (G, R, m) over the samples of ``x_all`` (n, R, m), every
    ``stride``-th shaft position into ``out`` (n / stride, G, R, m); ``limit``, ``alpha``
    (G, R) per step, ``half`` (G,) the half backlash."""
    n_max, n_runs, m = x_all.shape
    n_models = motor.shape[0]
    for k in range(n_max):
        keep = k % stride == 0
        for g in range(n_models):
            h = half[g]
            for i in range(n_runs):
                lim, a = limit[g, i], alpha[g, i]
                for j in range(m):
                    mo = motor[g, i, j]
                    step = a * (x_all[k, i, j] - mo)
                    step = min(max(step, -lim), lim)
                    mo += step
                    motor[g, i, j] = mo
                    sh = min(max(shaft[g, i, j], mo - h), mo + h)
                    shaft[g, i, j] = sh
                    if keep:
                        out[k // stride, g, i, j] = sh


def stages(
    x_all: np.ndarray,
    limit: np.ndarray,
    alpha: np.ndarray,
    half: np.ndarray,
    motor: np.ndarray,
    shaft: np.ndarray,
    out: np.ndarray,
    stride: int,
) -> None:
    """Run the compiled loop (see :func:`_stages`); numba is imported and the kernel compiled
    (or loaded from its cache) at the first call."""
    global _compiled
    if _compiled is None:
        import numba

        _compiled = numba.njit(cache=True, nogil=True)(_stages)
    _compiled(x_all, limit, alpha, half, motor, shaft, out, int(stride))

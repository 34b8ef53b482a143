"""The residual r = y_measured - model(o, u) of every run, and how the runs are split.

All runs are concatenated sample by sample; ``bounds`` says where each run starts. Every run
keeps its own time base (``t_s``). The diagnosis works on the residual standardized per channel
(divided by its standard deviation over all runs), so that N and N m weigh alike.

Runs are cut into segments (a run is one segment unless there are too few runs), segments are
the units of the circular-shift null, and folds group segments by run: a fold's runs are scored
with fits made on the other folds' runs.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import DimensionError, RunFormatError
from ..runs import CONTROLS, TIME, WRENCH, Run
from .base import BaseModel, predict_run
from .selection.nulltest import Design
from .selection.runrows import RunRows


@dataclass
class ResidualData:
    """Residuals of a set of runs, concatenated.

    Attributes
    ----------
    runs : the runs, in order.
    bounds : (R + 1,) sample offsets of the runs.
    t : (N,) each run's own time [s].
    y, yhat, r : (N, 6) measured wrench, model prediction, residual [N, N m].
    o : (N, n_o) the model's observation; u : (N, 4) commanded deflections [deg].
    scale : (6,) residual standard deviation per channel [N, N m].
    """

    runs: list[Run]
    bounds: np.ndarray
    t: np.ndarray
    y: np.ndarray
    yhat: np.ndarray
    o: np.ndarray
    u: np.ndarray
    scale: np.ndarray

    @property
    def r(self) -> np.ndarray:
        return self.y - self.yhat

    @property
    def rs(self) -> np.ndarray:
        """Standardized residual (N, 6)."""
        return self.r / self.scale

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    def run_slice(self, i: int) -> slice:
        return slice(int(self.bounds[i]), int(self.bounds[i + 1]))

    def dt(self, i: int) -> float:
        """Median sample interval of run ``i`` [s]."""
        return float(np.median(np.diff(self.t[self.run_slice(i)])))

    def column(self, name: str) -> np.ndarray:
        """A run column concatenated over all runs."""
        return np.concatenate([run[name] for run in self.runs])

    def with_wrench(self, y: np.ndarray) -> ResidualData:
        """A copy with the measured wrench replaced (e.g. time-shifted); same ``scale``."""
        return ResidualData(
            self.runs, self.bounds, self.t, y, self.yhat, self.o, self.u, self.scale
        )


def compute_residuals(model: BaseModel, runs: Sequence[Run]) -> ResidualData:
    """Observation, prediction and residual of every run (the model is evaluated once)."""
    if not runs:
        raise RunFormatError(
            None,
            "no runs to diagnose",
            fix="give runs with the wrench columns that the model was not "
            "trained on (role 'validation' or 'tracking')",
        )
    os_, us, ys, yh, ts = [], [], [], [], []
    for run in runs:
        run.require((TIME, *CONTROLS, *WRENCH), "residual diagnosis")
        if len(run) < 64:
            raise RunFormatError(
                run.path,
                f"only {len(run)} samples; the diagnosis needs at least 64 per run",
                fix="join short runs or record longer ones",
            )
        o = np.asarray(model.observe(run), dtype=float)
        if o.ndim != 2 or len(o) != len(run):
            raise DimensionError(
                f"model.observe returned shape {o.shape} for run "
                f"'{run.name}' of {len(run)} samples"
            )
        u = run.matrix(CONTROLS)
        yhat = predict_run(model, run, o=o, u=u)
        os_.append(o)
        us.append(u)
        # an augmented model's per-run fixes (re-tare, sinusoid) correct the measured wrench
        fix = getattr(model, "corrected_wrench", None)
        ys.append(run.matrix(WRENCH) if fix is None else fix(run, yhat))
        yh.append(yhat)
        ts.append(run[TIME])
    bounds = np.concatenate([[0], np.cumsum([len(r) for r in runs])])
    y, yhat = np.vstack(ys), np.vstack(yh)
    scale = (y - yhat).std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return ResidualData(
        list(runs), bounds, np.concatenate(ts), y, yhat, np.vstack(os_), np.vstack(us), scale
    )


@dataclass
class Analysis:
    """The samples the statistics run on: every run thinned to at most ``rate_hz``.

    Features are always built at the full rate (delays and lags of a few ms stay resolved) and
    then thinned; thinning a residual does not bias a regression, it only drops samples that
    carry little new information at tens of Hz. The periodic family and the final before/after
    errors use every sample.

    Attributes
    ----------
    idx : (M,) sample indices into the full concatenation.
    bounds : (R + 1,) offsets of the runs in the thinned samples.
    strides : (R,) thinning stride of each run.
    """

    idx: np.ndarray
    bounds: np.ndarray
    strides: np.ndarray


def analysis_grid(data: ResidualData, *, rate_hz: float = 100.0) -> Analysis:
    """Thin every run to at most ``rate_hz`` by a stride (no filtering)."""
    idx, bounds, strides = [], [0], []
    for i in range(data.n_runs):
        stride = max(1, int(np.floor(1.0 / (data.dt(i) * rate_hz)))) if rate_hz else 1
        rows = np.arange(int(data.bounds[i]), int(data.bounds[i + 1]), stride)
        idx.append(rows)
        bounds.append(bounds[-1] + len(rows))
        strides.append(stride)
    return Analysis(np.concatenate(idx), np.array(bounds), np.array(strides))


def make_design(
    run_bounds: np.ndarray, *, n_folds: int = 5, min_segments: int = 6, seed: int = 0
) -> Design:
    """Segments and folds over runs at ``run_bounds`` (R + 1 offsets): runs are segments; with
    fewer than ``min_segments`` runs each run is cut into equal contiguous pieces. Folds go by
    run when there are at least two runs (the fold of a run depends only on ``seed``)."""
    n_runs = len(run_bounds) - 1
    pieces = int(np.ceil(min_segments / n_runs)) if n_runs < min_segments else 1
    bounds, seg_run = [0], []
    for i in range(n_runs):
        a, b = int(run_bounds[i]), int(run_bounds[i + 1])
        cuts = np.linspace(a, b, pieces + 1).round().astype(int)
        bounds.extend(cuts[1:])
        seg_run.extend([i] * pieces)
    seg_run = np.array(seg_run)
    rng = np.random.default_rng(seed)
    if n_runs >= 2:
        n_f = min(n_folds, n_runs)
        run_fold = rng.permutation(np.arange(n_runs) % n_f)
        fold = run_fold[seg_run]
    else:
        n_f = min(n_folds, len(seg_run))
        fold = np.arange(len(seg_run)) % n_f
    return Design(np.array(bounds), fold, seg_run)


ROWS_PER_BLOCK = 32768  # rows per block of the nuisance basis: about 24 MB of float64 at a time


def row_blocks(n: int, rows: int = ROWS_PER_BLOCK):
    """``(lo, hi)`` bounds of consecutive blocks of at most ``rows`` of ``n`` rows."""
    for lo in range(0, n, rows):
        yield lo, min(lo + rows, n)


class Nuisance:
    """What the base model's own inputs can explain: removed from residual and features alike.

    The basis: one intercept per run, the observation's principal components z (whitened, up to
    ``max_components``), their squares and pairwise products of the leading four, and the
    controls times [1, z]. That is a refit of the model's own class (affine in u, smooth in o),
    so that an imperfect base model is not mistaken for a missing effect, and a logged column
    that only repeats what o already says (a tunnel speed next to the probe airspeed) explains
    nothing new.

    Memory: the basis is built block by block of rows, twice (its Gram matrix, then the
    orthonormal basis), and only the orthonormal basis is kept, in float32 (the features it is
    removed from are float32 already): about 4 bytes per sample and basis column, never the
    float64 basis of the whole campaign.
    """

    def __init__(
        self,
        data: ResidualData,
        analysis: Analysis,
        *,
        weight: np.ndarray | None = None,
        max_components: int = 12,
    ) -> None:
        o = data.o[analysis.idx]
        o = o - o.mean(axis=0)
        sd = o.std(axis=0)
        o = o[:, sd > 0] / sd[sd > 0]
        _, sv, vt = np.linalg.svd(o[:: max(1, len(o) // 20000)], full_matrices=False)
        keep = sv > 1e-6 * sv[0] if len(sv) else np.array([], bool)
        z = o @ vt[keep][:max_components].T
        del o
        z = z / (z.std(axis=0) + 1e-12)
        u = data.u[analysis.idx]
        u = (u - u.mean(axis=0)) / (u.std(axis=0) + 1e-12)
        run_of = np.repeat(np.arange(data.n_runs), np.diff(analysis.bounds))
        parts = (z, u, run_of, weight, data.n_runs)
        n = len(z)
        # pass 1: Gram matrix of the (weighted) basis; orthonormal directions from its
        # eigenvectors (cheaper than a QR of the tall matrix; directions with no variance are
        # dropped)
        gram = None
        for lo, hi in row_blocks(n):
            b = _basis_rows(parts, lo, hi)
            gram = b.T @ b if gram is None else gram + b.T @ b
        scale = np.sqrt(np.diag(gram)) + 1e-300
        lam, vec = np.linalg.eigh(gram / scale[:, None] / scale[None, :])
        keep = lam > 1e-10 * lam.max()
        to_q = vec[:, keep] / np.sqrt(lam[keep]) / scale[:, None]
        # pass 2: the orthonormal basis, float32 (removing it from features at twice the
        # speed; the statistics need nowhere near float64 accuracy in the features)
        self._q32 = np.empty((n, to_q.shape[1]), np.float32)
        for lo, hi in row_blocks(n):
            self._q32[lo:hi] = _basis_rows(parts, lo, hi) @ to_q
        self._qr = None

    @property
    def size(self) -> int:
        return self._q32.shape[1]

    def _project(self, flat: np.ndarray, start: int = 0) -> np.ndarray:
        """Q' x (q, m) of (n, m) rows (rows ``start:start + n`` of the basis), in float32 as
        the basis, block by block."""
        out = np.zeros((self.size, flat.shape[1]), np.float32)
        q = self._q32[start : start + len(flat)]
        for lo, hi in row_blocks(len(flat)):
            out += q[lo:hi].T @ flat[lo:hi].astype(np.float32)
        return out

    def moments(self, x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gram (C, k, k) and cross (C, k) of ``x`` with ``r`` after removing the basis from
        ``x``, without forming it: X'X - P'P and X'r - P'(Q'r), P = Q'X."""
        common = x.ndim == 2
        x3 = x[:, None, :] if common else x
        n, c, k = x3.shape[0], r.shape[1], x3.shape[2]
        p = self._project(x3.reshape(n, -1)).astype(float)
        p = p.reshape(-1, x3.shape[1], k)
        # the same residual over a refinement: Q'r once (a weak reference, so that an earlier
        # step's residual is not kept alive by it)
        if self._qr is None or self._qr[0]() is not r:
            qr = np.zeros((self.size, r.shape[1]))
            for lo, hi in row_blocks(len(r)):
                qr += self._q32[lo:hi].T.astype(float) @ r[lo:hi]
            self._qr = (weakref.ref(r), qr)
        qr = self._qr[1]  # (q, C)
        g = np.einsum("nck,ncl->ckl", x3, x3) - np.einsum("qck,qcl->ckl", p, p)
        if common:
            h = (x.T @ r - p[:, 0].T @ qr).T  # (C, k)
            g = np.broadcast_to(g, (c, k, k))
        else:
            h = np.einsum("nck,nc->ck", x3, r) - np.einsum("qck,qc->ck", p, qr)
        return g, h

    def remove_parts(self, part, bounds: np.ndarray, *, dtype=np.float32) -> np.ndarray:
        """:meth:`remove` of the concatenation of ``part(i)`` (rows ``bounds[i]:bounds[i +
        1]``), each part built twice (for Q'x, then for x - Q Q'x) so that the float64 features
        of only one part are ever held: for feature sets too large to build whole."""
        return np.asarray(self.removed_runs(part, bounds, dtype=dtype))

    def removed_runs(self, part, bounds: np.ndarray, *, dtype=np.float32) -> RunRows:
        """:meth:`remove_parts` without holding the result: Q'x summed part by part now, and
        a part's rows x - Q Q'x built again when they are read (:class:`RunRows`, the same
        values as :meth:`remove_parts`)."""
        p, shape, x = None, None, None
        for i in range(len(bounds) - 1):
            del x  # the last part goes before the next is built
            x = part(i)
            shape = x.shape[1:]
            pp = self._project(x.reshape(len(x), -1), int(bounds[i]))
            p = pp if p is None else p + pp
        del x

        def build(i: int) -> np.ndarray:
            lo, hi = int(bounds[i]), int(bounds[i + 1])
            x = part(i).reshape(hi - lo, -1)
            out = np.empty((hi - lo, *shape), dtype)
            flat = out.reshape(hi - lo, -1)
            for a, b in row_blocks(hi - lo):
                flat[a:b] = x[a:b] - self._q32[lo + a : lo + b] @ p
            return out

        return RunRows(build, bounds, shape, dtype)

    def remove(self, x: np.ndarray, *, dtype=float) -> np.ndarray:
        """``x`` minus its least-squares fit on the basis; (N, ...) in, same shape out, as
        ``dtype`` (float32 for features that are kept), block by block of rows."""
        flat = x.reshape(len(x), -1)
        p = self._project(flat)
        out = np.empty(flat.shape, dtype)
        for lo, hi in row_blocks(len(flat)):
            out[lo:hi] = flat[lo:hi] - self._q32[lo:hi] @ p
        return out.reshape(x.shape)


def _basis_rows(parts, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo:hi`` of the nuisance basis (float64), weighted (see :class:`Nuisance`)."""
    z_all, u_all, run_of, weight, n_runs = parts
    z, u = z_all[lo:hi], u_all[lo:hi]
    n = hi - lo
    runs_ = np.zeros((n, n_runs))
    runs_[np.arange(n), run_of[lo:hi]] = 1.0
    lead = z[:, :4]
    k = lead.shape[1]
    quad = [lead[:, i] * lead[:, j] for i in range(k) for j in range(i, k)]
    quad += [z[:, i] ** 2 for i in range(4, z.shape[1])]
    blocks = [runs_, z, np.column_stack(quad) if quad else np.empty((n, 0))]
    one_z = np.hstack([np.ones((n, 1)), z])
    blocks += [u[:, j : j + 1] * one_z for j in range(u.shape[1])]
    basis = np.hstack(blocks)
    if weight is not None:  # the same weighted least squares as the tests
        basis *= weight[lo:hi, None]
    return basis

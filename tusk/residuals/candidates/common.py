"""What every candidate family shares: the diagnosis context, per-run views, the finding.

A family builds features from the logged data and the base model, one run at a time
(:class:`RunView`), for each point of its parameter grid; the engine in
:mod:`tusk.residuals.selection.nulltest` fits them on some runs, scores them on the others and
compares with the null. A family's :meth:`test` returns a :class:`Finding`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from ...runs import Run
from ..base import BaseModel, control_matrix
from ..residual import Analysis, Nuisance, ResidualData
from ..selection.nulltest import (
    Design,
    ShiftResult,
    in_sample_gain,
    moment_gain,
    out_of_fold,
    shift_test,
)
from ..selection.runrows import as_rows

MODEL_TERM = "model-term"
ARTEFACT = "measurement-artefact"
NUISANCE = "per-run-nuisance"


SMOOTH_HZ = 10.0


def smooth(t: np.ndarray, x: np.ndarray, *, cutoff_hz: float = SMOOTH_HZ) -> np.ndarray:
    """Zero-phase second-order Butterworth low-pass along axis 0 (no lag of its own)."""
    dt = float(np.median(np.diff(t)))
    wn = min(cutoff_hz, 0.2 / dt) * 2 * dt
    if len(x) <= 20 or wn >= 1:
        return x.copy()
    b, a = signal.butter(2, wn)
    return signal.filtfilt(b, a, x, axis=0)


@dataclass
class RunView:
    """One run as the families see it: its streams and the base model's view of it.

    Features are built from the model evaluated at the low-passed observation ``o_s`` (zero
    phase, 10 Hz): the residual carries the sensor noise of o(t) through the model, and a
    feature made from o(t) at the same instant would carry the same noise and "explain" it.
    """

    run: Run
    model: BaseModel
    t: np.ndarray
    o: np.ndarray
    u: np.ndarray
    yhat: np.ndarray
    _cache: dict = field(default_factory=dict)

    @property
    def o_s(self) -> np.ndarray:
        if "o_s" not in self._cache:
            self._cache["o_s"] = smooth(self.t, self.o)
        return self._cache["o_s"]

    @property
    def yhat_s(self) -> np.ndarray:
        """The prediction at the low-passed observation and the commands (n, 6)."""
        if "yhat_s" not in self._cache:
            self._cache["yhat_s"] = np.asarray(self.model.predict(self.o_s, self.u), float)
            self._drop_o_s()
        return self._cache["yhat_s"]

    @property
    def b(self) -> np.ndarray:
        """B (n, 6, 4) of the base model at the low-passed observation, computed once."""
        if "b" not in self._cache:
            self._cache["b"] = control_matrix(self.model, self.o_s, self.u)
            self._drop_o_s()
        return self._cache["b"]

    def _drop_o_s(self) -> None:
        """Free the low-passed observation once what is made of it is kept (it is as large
        as the observation; built again, the same values, if ever asked for)."""
        if "yhat_s" in self._cache and "b" in self._cache:
            self._cache.pop("o_s", None)

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


def run_weights(parts: list[np.ndarray]) -> np.ndarray:
    """One weight per run, 1 / rms of its standardized residual, normalized to mean square 1
    over the samples: every run counts alike, so that a run where the model extrapolates badly
    (a speed outside the training data) does not drown the others (weighted least squares; the
    weights are fixed before any test and the same for the real fit and the null)."""
    rms = np.array([np.sqrt(np.mean(p**2)) if len(p) else 1.0 for p in parts])
    w = 1.0 / np.maximum(rms, 1e-12 * max(rms.max(), 1e-300))
    n = np.array([len(p) for p in parts], float)
    return w / np.sqrt(np.sum(n * w**2) / n.sum())


@dataclass
class Context:
    """Everything a family's test needs.

    The statistics run on the thinned samples of ``analysis`` (``rs``, ``t``, ``design``,
    ``nuisance``), each run weighted by ``run_weight``; features are built per run at the full
    rate, thinned and weighted by :meth:`concat`. ``design_full`` is the same split on every
    sample (for spectra).
    """

    model: BaseModel
    data: ResidualData
    analysis: Analysis
    design: Design
    design_full: Design
    nuisance: Nuisance | None
    shifts: np.ndarray
    rng: np.random.Generator
    ridge: float = 1e-3
    exclude_columns: tuple[str, ...] = ()
    include_columns: tuple[str, ...] = ()
    views: list[RunView] = field(default_factory=list)
    cache: dict = field(default_factory=dict)
    # bytes of features kept between selection steps (:meth:`keep`); past it they are rebuilt
    # when needed (the same values, more time): what bounds the memory of a long campaign
    cache_bytes: float = 512e6
    cached_bytes: int = 0
    # where the shift tests' grid points run (tusk.executor.Executor; None: in this process)
    executor: object = None

    def __post_init__(self) -> None:
        if not self.views:
            d = self.data
            self.views = [
                RunView(
                    run,
                    self.model,
                    d.t[d.run_slice(i)],
                    d.o[d.run_slice(i)],
                    d.u[d.run_slice(i)],
                    d.yhat[d.run_slice(i)],
                )
                for i, run in enumerate(d.runs)
            ]
        # the residual with each run's mean removed: a per-run offset can be attributed to no
        # family (model misfit at one speed and a tare error look alike)
        rs = self.data.rs[self.analysis.idx]
        b = self.analysis.bounds
        parts = [rs[b[i] : b[i + 1]] - rs[b[i] : b[i + 1]].mean(axis=0) for i in range(len(b) - 1)]
        self.run_weight = run_weights(parts)
        self.weight = np.repeat(self.run_weight, np.diff(b))
        self.rs = np.concatenate(parts) * self.weight[:, None]
        self.t = self.data.t[self.analysis.idx]

    @property
    def n_null(self) -> int:
        return self.shifts.shape[0] - 1

    @property
    def total_ss(self) -> float:
        return float(np.sum(self.rs**2))

    @property
    def total_ss_per_channel(self) -> np.ndarray:
        return np.sum(self.rs**2, axis=0)

    def concat(
        self, per_run: Callable[[RunView], np.ndarray], *, weighted: bool = True
    ) -> np.ndarray:
        """A per-run feature builder applied to every run at the full rate, thinned to the
        analysis samples, concatenated and (``weighted``) multiplied by the run weights, as the
        residual is."""
        pairs = zip(self.views, self.analysis.strides, strict=True)
        x = np.concatenate([per_run(v)[::k] for v, k in pairs], axis=0)
        if weighted:  # in place: x is a fresh array, and the features can be large
            x = x if x.dtype == float else x.astype(float)
            x *= self.weight.reshape((-1,) + (1,) * (x.ndim - 1))
        return x

    def run_part(self, per_run: Callable[[RunView], np.ndarray], i: int) -> np.ndarray:
        """Run ``i``'s rows of ``standardized(concat(per_run))``, the same operations in the
        same order: for features built and freed run by run (:meth:`perp_runs`,
        :func:`~tusk.residuals.selection.nulltest.fit_coefficients_runs`), so that a long
        campaign's float64 features are never held whole."""
        b = self.analysis.bounds
        x = np.array(per_run(self.views[i])[:: self.analysis.strides[i]], dtype=float)
        x *= self.weight[b[i] : b[i + 1]].reshape((-1,) + (1,) * (x.ndim - 1))
        return self.standardized(x, in_place=True)

    @property
    def sample_period_s(self) -> float:
        """The shortest median sample period of the runs [s]: what time shifts resolve."""
        return min(self.data.dt(i) for i in range(self.data.n_runs))

    def full_weight(self) -> np.ndarray:
        """(N,) the run weights on every sample."""
        return np.repeat(self.run_weight, np.diff(self.data.bounds))

    def thin(self, x: np.ndarray) -> np.ndarray:
        """Full-rate samples (N, ...) to the analysis samples."""
        return x[self.analysis.idx]

    def standardized(self, x: np.ndarray, *, in_place: bool = False) -> np.ndarray:
        """Per-channel features in wrench units divided by the residual scale (as r is);
        ``in_place`` for a fresh float array (a long campaign's features are large)."""
        if x.ndim != 3:
            return x
        if in_place:
            x /= self.data.scale[:, None]
            return x
        return x / self.data.scale[:, None]

    def remove(self, x: np.ndarray, *, dtype=float) -> np.ndarray:
        if self.nuisance is not None:
            return self.nuisance.remove(x, dtype=dtype)
        return x.astype(dtype, copy=False)

    def perp(self, key, build: Callable[[], np.ndarray]) -> np.ndarray:
        """Features with the nuisance basis removed (float32), built once per diagnosis and
        kept within :attr:`cache_bytes` (the features do not change between selection steps,
        only the residual does); past the budget they are built again when asked for."""
        if key in self.cache:
            return self.cache[key]
        return self.keep(key, self.remove(build(), dtype=np.float32))

    def perp_runs(self, key, part: Callable[[int], np.ndarray]) -> np.ndarray:
        """:meth:`perp` of features built run by run: ``part(i)`` gives run ``i``'s features
        on the analysis samples (standardized and weighted); only one run's float64 features
        are held at a time (each is built twice). Features that do not fit in the budget come
        back as :class:`~tusk.residuals.selection.runrows.RunRows` (a run's rows built when
        read), which the statistics read like the array."""
        if key in self.cache:
            return self.cache[key]
        bounds = self.analysis.bounds
        if self.nuisance is None:
            x = np.concatenate([part(i) for i in range(len(bounds) - 1)]).astype(np.float32)
            return self.keep(key, x)
        rows = self.nuisance.removed_runs(part, bounds, dtype=np.float32)
        if self.cached_bytes + rows.nbytes <= self.cache_bytes:
            return self.keep(key, np.asarray(rows))
        # past the budget they are not held whole either: the statistics read them a block
        # of rows at a time, and a run's rows are built again when read
        return rows

    def keep(self, key, value: np.ndarray) -> np.ndarray:
        """Store ``value`` under ``key`` in :attr:`cache` if it fits in what is left of
        :attr:`cache_bytes`; return it either way."""
        if self.cached_bytes + value.nbytes <= self.cache_bytes:
            self.cache[key] = value
            self.cached_bytes += value.nbytes
        return value

    def feature_budget(self, bytes_per_item: float, *, most: int = 128) -> int:
        """How many feature sets of ``bytes_per_item`` to build at once: as many as fit in a
        quarter of :attr:`cache_bytes` (at least one, at most ``most``)."""
        return int(np.clip(self.cache_bytes / 4 // max(bytes_per_item, 1), 1, most))

    def shift_test(
        self,
        make: Callable[[int], np.ndarray],
        n_grid: int,
        r: np.ndarray,
        *,
        shared: bool = False,
        perp: bool = False,
    ) -> ShiftResult:
        """:func:`~tusk.residuals.selection.nulltest.shift_test` with this context's design,
        null draws, nuisance (``perp``: the features already have it removed) and
        executor."""
        return shift_test(
            make,
            n_grid,
            r,
            self.design,
            self.shifts,
            self.total_ss,
            shared=shared,
            ridge=self.ridge,
            total_ss_per_channel=self.total_ss_per_channel,
            project=None if perp else self.remove,
            executor=self.executor,
        )

    def gain(self, x: np.ndarray, r: np.ndarray, *, shared: bool = False) -> float:
        """In-sample gain of features ``x`` (nuisance removed) on all data: for estimating
        parameters after the test, never for the test itself."""
        if self.nuisance is None:
            return in_sample_gain(x, r, shared=shared, ridge=self.ridge)
        return moment_gain(*self.nuisance.moments(x, r), shared=shared, ridge=self.ridge)

    def held_out_share(self, x: np.ndarray, r: np.ndarray, *, shared: bool = False) -> float:
        """Held-out share of features ``x`` (nuisance removed), cross-fitted by fold."""
        fit = self.fitted(x, r, shared=shared)
        return float((np.sum(r**2) - np.sum((r - fit) ** 2)) / self.total_ss)

    def fitted(
        self, x: np.ndarray, r: np.ndarray, *, shared: bool = False, perp: bool = False
    ) -> np.ndarray:
        """Out-of-fold fit of features ``x`` (nuisance removed unless ``perp``) to ``r``."""
        x = as_rows(x) if perp else self.remove(x)  # float32 features are not copied
        return out_of_fold(x, r, self.design, shared=shared, ridge=self.ridge)


@dataclass(repr=False)
class Finding:
    """A family's test result.

    Attributes
    ----------
    family : family name.
    klass : ``model-term``, ``measurement-artefact`` or ``per-run-nuisance``.
    share : share of the residual variance explained on held-out data (all channels,
        standardized).
    share_per_channel : (6,) the same per channel.
    p_value : from the family's null (grid search or peak picking included).
    null : the null statistics.
    parameters : the estimate, JSON-ready, in physical units.
    fitted : (N, 6) the out-of-fold fitted term in standardized residual units (None once
        its selection step is over, unless the finding was selected).
    term : what the augmentation needs to rebuild the term (family-specific, JSON-ready).
    scan : descriptors for the report (e.g. the delay scan).
    refine : when set, improves ``parameters``, ``term`` and ``fitted`` in place; the
        diagnosis calls it only for an effect it selects (the test does not depend on it).
    unresolved : set when the estimate is finer than the data resolve (a delay or lag under
        one sample period): then the effect is not reported whatever its share.
    line_db : for a narrow spectral line, its height over the neighbouring spectrum [dB].
    """

    family: str
    klass: str
    share: float
    share_per_channel: np.ndarray
    p_value: float
    null: np.ndarray
    parameters: dict
    fitted: np.ndarray
    term: dict
    scan: dict = field(default_factory=dict)
    refine: Callable[[], None] | None = None  # finer estimate, run for selected effects only
    statistic: float | None = None  # the test statistic when it is not ``share``
    unresolved: str = ""  # why the effect is below what the data can resolve (not reported)
    refined_share: float | None = None  # held-out share at the refined estimate
    line_db: float | None = None  # a narrow line's height over its neighbourhood [dB]
    p_channel: float | None = None  # p of the largest per-channel share (None: not tested)
    # channels whose own share does not make the finding material (an effect every airframe
    # has there, which the aggregate share still counts)
    immaterial_channels: tuple[int, ...] = ()
    channel_null: np.ndarray | None = None  # (M,) the largest per-channel share per null draw

    def __repr__(self) -> str:
        return f"Finding({self.family!r}, share={100 * self.share:.1f} %, p={self.p_value:.3g})"

    @classmethod
    def of_shift(
        cls,
        family: str,
        klass: str,
        res: ShiftResult,
        parameters: dict,
        fitted: np.ndarray,
        term: dict,
        scan: dict | None = None,
    ) -> Finding:
        """A finding from a :func:`~tusk.residuals.selection.nulltest.shift_test` result:
        the aggregate share and its null, and the largest per-channel share and its null."""
        return cls(
            family,
            klass,
            res.share,
            res.share_per_channel,
            res.p_value,
            res.null,
            parameters,
            fitted,
            term,
            scan or {},
            p_channel=res.p_channel,
            channel_null=res.channel_null,
        )

    @property
    def top_channel_share(self) -> float:
        """The largest held-out share of one channel's residual variance, over the channels
        that can make the finding material."""
        shares = np.asarray(self.share_per_channel, dtype=float)
        keep = np.ones(shares.shape, bool)
        keep[list(self.immaterial_channels)] = False
        return float(np.max(shares[keep])) if keep.any() else 0.0

    @property
    def stat(self) -> float:
        """The value the null is compared with (the share, unless the family says otherwise)."""
        return self.share if self.statistic is None else self.statistic

    @property
    def null_quantile_95(self) -> float:
        return float(np.quantile(self.null, 0.95)) if len(self.null) else float("nan")


def not_applicable(family: str, klass: str, why: str, n: int) -> Finding:
    """A finding for a family that cannot be tested on this data (e.g. no unused columns)."""
    return Finding(
        family,
        klass,
        0.0,
        np.zeros(6),
        1.0,
        np.zeros(0),
        {"not_tested": why},
        np.zeros((n, 6)),
        {},
    )


def channel_names(share_per_channel: np.ndarray, *, floor: float) -> list[str]:
    """Channels where the effect explains at least ``floor`` of that channel's residual
    variance, or the single best channel when none does."""
    from ...runs import WRENCH

    idx = [c for c in range(len(WRENCH)) if share_per_channel[c] >= floor]
    if not idx:
        idx = [int(np.argmax(share_per_channel))]
    return [WRENCH[c] for c in idx]

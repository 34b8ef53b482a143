"""Features concatenated over runs, built one run at a time when their rows are read.

A long campaign's feature matrix (the sensor family's is 6 x 17 values a sample) need not be held
whole: the statistics read it a block of rows at a time (a segment's tables, the moments of a
fit), so :class:`RunRows` builds a run's rows when a slice asks for them and keeps only the last
run built. The same values as the whole matrix, bit for bit: a run's rows are the function's,
however they are read. ``np.asarray`` builds the whole matrix (what is sent to an executor's
worker).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class RunRows:
    """(N, ...) rows of ``build(i)`` for run ``i`` at rows ``bounds[i]:bounds[i + 1]``, read by
    contiguous slices of rows; ``shape`` and ``dtype`` of the whole matrix."""

    def __init__(
        self,
        build: Callable[[int], np.ndarray],
        bounds: np.ndarray,
        row_shape: tuple[int, ...],
        dtype,
    ) -> None:
        self._build = build
        self.bounds = np.asarray(bounds, dtype=int)
        self.shape = (int(self.bounds[-1]), *row_shape)
        self.dtype = np.dtype(dtype)
        self._last: tuple[int, np.ndarray] | None = None

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def nbytes(self) -> int:
        """Bytes of the whole matrix (what :func:`np.asarray` takes; the object holds one run)."""
        return self.size * self.dtype.itemsize

    def __len__(self) -> int:
        return self.shape[0]

    def run(self, i: int) -> np.ndarray:
        """Run ``i``'s rows (built, or the last run built)."""
        if self._last is None or self._last[0] != i:
            self._last = None  # the last run goes before the next is built
            self._last = (i, self._build(i))
        return self._last[1]

    def __getitem__(self, rows: slice) -> np.ndarray:
        if not isinstance(rows, slice) or rows.step not in (None, 1):
            raise TypeError("RunRows is read by contiguous slices of rows")
        start, stop, _ = rows.indices(len(self))
        b = self.bounds
        pieces = []
        i = max(int(np.searchsorted(b, start, side="right")) - 1, 0)
        while i < len(b) - 1 and b[i] < stop:
            lo, hi = int(b[i]), int(b[i + 1])
            if hi > start:
                pieces.append(self.run(i)[max(start, lo) - lo : min(stop, hi) - lo])
            i += 1
        if len(pieces) == 1:
            return pieces[0]
        if not pieces:
            return np.empty((0, *self.shape[1:]), self.dtype)
        return np.concatenate(pieces)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        out = np.empty(self.shape, self.dtype)
        for i in range(len(self.bounds) - 1):
            out[self.bounds[i] : self.bounds[i + 1]] = self.run(i)
        self._last = None
        return out if dtype is None else out.astype(dtype, copy=False)

    def __reduce__(self):  # pickled (for a worker) as the whole matrix
        return (np.asarray, (self.__array__(),))


def as_rows(x) -> RunRows | np.ndarray:
    """``x`` unchanged if it is :class:`RunRows`, else as an array."""
    return x if isinstance(x, RunRows) else np.asarray(x)

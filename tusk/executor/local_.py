"""The local executor: a process pool on this machine (one worker: this process)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from . import Executor


def pool_context():
    """Fork on Linux while torch is not loaded here (fast, no main-module guard needed);
    otherwise spawn (a forked torch can deadlock on its thread pools), which needs the calling
    script to guard its entry point with ``if __name__ == "__main__":``."""
    import multiprocessing
    import sys

    fork_ok = sys.platform.startswith("linux") and "torch" not in sys.modules
    return multiprocessing.get_context("fork" if fork_ok else "spawn")


def one_thread_per_worker() -> None:
    """A worker's BLAS and OpenMP on one thread, as Ray gives its one-CPU tasks: ``workers``
    processes then use ``workers`` cores. With two BLAS threads per worker on two shared cores
    the threads spin waiting for one another (see :mod:`tusk.residuals.threads`)."""
    import os

    from ..residuals.threads import single_blas_thread

    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"  # libraries loaded later in the worker (torch, scipy's BLAS)
    single_blas_thread().__enter__()  # those loaded already; for the worker's whole life


class LocalExecutor(Executor):
    """``workers`` processes; the pool starts at the first parallel call and is kept until
    :meth:`close`, so the stages of one command share it."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None

    def as_completed(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[int, object]]:
        tasks = list(tasks)
        if self.workers == 1 or len(tasks) <= 1:
            for i, task in enumerate(tasks):
                yield i, fn(task)
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=pool_context(),
                initializer=one_thread_per_worker,
            )
        pending = {self._pool.submit(fn, task): i for i, task in enumerate(tasks)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=pending.get):
                    yield pending.pop(future), future.result()
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

"""Where the parallel parts of tusk run their tasks: a local process pool, or a Ray cluster.

Every parallel part (the tunnel campaign, training over seeds, tracking rounds, the PCF study,
the diagnosis study, ``tusk sweep``) hands a top-level function and a list of task tuples to one
:class:`Executor`; nothing else in tusk builds a pool. A task carries its inputs as arrays, file
paths and plain values (no open handles), and its seeds, so the results do not depend on the
executor or on the number of workers.

- ``local`` (:class:`~tusk.executor.local_.LocalExecutor`, the default): a process pool of
  ``workers`` processes on this machine; one worker runs the tasks in this process.
- ``ray`` (:class:`~tusk.executor.ray_.RayExecutor`, the ``ray`` extra): the cluster at
  ``address``, else ``RAY_ADDRESS``, else a local Ray of ``workers`` CPUs started for the run.

A function that takes ``executor=None`` runs on the one it is given (and leaves it open for its
owner) or, through :func:`using`, on a local pool of its own ``workers``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

from ..errors import ConfigError

EXECUTORS = ("local", "ray")


class Executor(ABC):
    """Runs ``fn(task)`` for every task; ``fn`` must be a module-level function."""

    name: str = ""
    workers: int = 1

    @abstractmethod
    def as_completed(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[int, object]]:
        """``(index, fn(tasks[index]))`` pairs in the order they finish."""

    def map(self, fn: Callable, tasks: Iterable) -> Iterator:
        """``fn(task)`` for every task, in task order (each yielded as soon as it and every
        task before it are done)."""
        waiting: dict[int, object] = {}
        following = 0
        for i, result in self.as_completed(fn, tasks):
            waiting[i] = result
            while following in waiting:
                yield waiting.pop(following)
                following += 1

    def describe(self) -> dict:
        """What the results record about where they ran."""
        return {"executor": self.name, "workers": self.workers}

    @abstractmethod
    def close(self) -> None:
        """Release the workers (a no-op when there are none)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_executor(
    kind: str = "local", *, workers: int | None = None, address: str | None = None
) -> Executor:
    """The executor ``kind`` (``local`` or ``ray``).

    Parameters
    ----------
    workers : processes (local) or CPUs of a local Ray; default up to 2.
    address : the Ray cluster (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``); default
        ``RAY_ADDRESS``, else a local Ray. Only with ``ray``.
    """
    import os

    if kind not in EXECUTORS:
        raise ConfigError("--executor", f"unknown executor {kind!r}; executors are {EXECUTORS}")
    if workers is not None and workers < 1:
        raise ConfigError("--workers", f"must be at least 1, got {workers}")
    workers = workers or min(2, os.cpu_count() or 1)
    if kind == "local":
        if address:
            raise ConfigError("--ray-address", "applies to --executor ray only")
        from .local_ import LocalExecutor

        return LocalExecutor(workers)
    from .ray_ import RayExecutor

    return RayExecutor(workers, address=address)


@contextmanager
def using(executor: Executor | None, workers: int = 1) -> Iterator[Executor]:
    """The executor a parallel part runs on: ``executor`` (left open for its owner), else a
    local pool of ``workers`` processes, closed at the end."""
    if executor is not None:
        yield executor
        return
    from .local_ import LocalExecutor

    with LocalExecutor(max(1, workers)) as own:
        yield own

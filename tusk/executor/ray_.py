"""The Ray executor: tasks on a Ray cluster, or on a local Ray started for the run.

Where it connects: ``address`` (``--ray-address``), else the ``RAY_ADDRESS`` environment
variable, else a new local Ray of ``workers`` CPUs (``address="local"``: never a cluster that
happens to run on this machine), shut down by :meth:`RayExecutor.close`. Every task asks for one
CPU. Tasks run the same module-level functions as the local pool, so the workers need the same
tusk (and torch for training) installed: on a cluster this is checked when connecting.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterable, Iterator

from ..errors import ExecutorError, require
from . import Executor

LOCAL_OBJECT_STORE_BYTES = 100 * 2**20  # a local Ray shares the machine: keep its store small
REACH_TIMEOUT_S = 3.0


def _call(fn: Callable, task):
    return fn(task)


def _worker_version() -> str:
    import tusk

    return tusk.__version__


def _check_reachable(address: str) -> None:
    """Fail fast on an address nothing answers at (``ray.init`` would wait long)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ExecutorError(
            f"Ray address {address!r} is not HOST:PORT, ray://HOST:PORT or auto "
            "(`ray start --head` prints the address to use)"
        )
    try:
        socket.create_connection((host, int(port)), timeout=REACH_TIMEOUT_S).close()
    except OSError as exc:
        raise ExecutorError(
            f"no Ray cluster answers at {address} ({exc.strerror or exc}); start one with "
            "`ray start --head` there, or leave out --ray-address and unset RAY_ADDRESS for a "
            "local Ray"
        ) from None


class RayExecutor(Executor):
    """Tasks as Ray remote functions of one CPU each."""

    name = "ray"

    def __init__(self, workers: int = 2, *, address: str | None = None) -> None:
        self._ray = ray = require("ray", "ray", "--executor ray")
        self.workers = max(1, int(workers))
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self._owned = not ray.is_initialized()
        if self._owned:
            self._init()
        self._remote = ray.remote(num_cpus=1)(_call)
        if self.address is not None:
            self._check_workers()

    def _init(self) -> None:
        ray = self._ray
        quiet = {"include_dashboard": False, "logging_level": "warning", "log_to_driver": True}
        if self.address is None:
            ray.init(
                address="local",
                num_cpus=self.workers,
                object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                **quiet,
            )
            return
        _check_reachable(self.address)
        try:
            ray.init(address=self.address, logging_level="warning")
        except Exception as exc:  # ray raises ConnectionError, RuntimeError, ValueError...
            raise ExecutorError(
                f"cannot connect to the Ray cluster at {self.address}: {exc} (is it a Ray head "
                "started with the same Ray version? `ray status` there says)"
            ) from None

    def _check_workers(self) -> None:
        import tusk

        try:
            theirs = self._ray.get(self._ray.remote(num_cpus=1)(_worker_version).remote())
        except Exception as exc:
            raise ExecutorError(
                f"the Ray workers at {self.address} cannot import tusk ({_cause(exc)}); install "
                f"tusk-control {tusk.__version__} with its extras on every node"
            ) from None
        if theirs != tusk.__version__:
            raise ExecutorError(
                f"the Ray workers at {self.address} run tusk {theirs}, this machine "
                f"{tusk.__version__}; install the same version on every node"
            )

    def as_completed(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[int, object]]:
        ray = self._ray
        index = {self._remote.remote(fn, task): i for i, task in enumerate(tasks)}
        pending = list(index)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        raise _cause(exc) from None
                    yield index[ref], result
        finally:
            for ref in pending:
                ray.cancel(ref)

    def describe(self) -> dict:
        return {**super().describe(), "address": self.address or "local"}

    def close(self) -> None:
        if self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._owned = False


def _cause(exc: BaseException) -> BaseException:
    """The task's own exception inside Ray's wrapper (a TuskError stays a TuskError)."""
    cause = getattr(exc, "cause", None)
    return cause if isinstance(cause, BaseException) else exc

"""``--executor local|ray`` and ``--ray-address``: the options of every parallel command."""

from __future__ import annotations

import argparse


def add_executor_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--executor`` and ``--ray-address`` (the worker count stays the command's own)."""
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where the tasks run: local (default: a process pool of --workers processes) or "
        "ray (a Ray cluster: docs/executor.md)",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: the cluster (HOST:PORT, ray://HOST:PORT or auto); default "
        "RAY_ADDRESS, else a local Ray with --workers CPUs",
    )


def executor_from_args(args: argparse.Namespace, workers: int | None):
    """The executor the options ask for, with ``workers`` processes (local) or CPUs (a local
    Ray); use it as a context manager."""
    from ..executor import make_executor

    return make_executor(args.executor, workers=workers, address=args.ray_address)

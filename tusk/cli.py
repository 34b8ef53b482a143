"""The ``tusk`` command.

Each command group lives in its own module under :mod:`tusk.commands` and adds its subcommands
through ``register(add)``; heavy dependencies are imported inside the handlers, so ``tusk --help``
stays fast. Every handler prints a human summary, writes JSON with ``--json PATH`` and returns an
exit status. A :class:`~tusk.errors.TuskError` ends the command with its message and status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import TuskError

# Command modules, in the order `tusk --help` lists them.
COMMAND_MODULES: list[str] = [
    "tusk.commands.tunnel",
    "tusk.commands.calibrate",
    "tusk.commands.train",
    "tusk.commands.allocate",
    "tusk.commands.diagnose",
    "tusk.commands.onboard",
    "tusk.commands.track",
    "tusk.commands.controller",
    "tusk.commands.demo",
]

DESCRIPTION = """\
tusk: sensing-to-control for small fixed-wing aircraft (five-hole probes, wrench models,
control allocation, onboard serial loop) and a virtual wind tunnel to test it all on.

Pipeline: tunnel simulate -> calibrate -> train -> evaluate -> track / onboard -> diagnose.
`tusk demo` runs all of it on the embedded default campaign and writes a report.
"""


class _Commands:
    """What command modules use to add subcommands, optionally in a group (`tusk tunnel ...`)."""

    def __init__(self, subparsers) -> None:
        self._top = subparsers
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def group(self, name: str, help: str) -> None:
        if name not in self._groups:
            parser = self._top.add_parser(name, help=help, description=help)
            self._groups[name] = parser.add_subparsers(
                dest=f"{name}_command", metavar="COMMAND", required=True
            )

    def add(
        self, name: str, help: str, *, group: str | None = None, description: str | None = None
    ):
        where = self._groups[group] if group else self._top
        return where.add_parser(
            name,
            help=help,
            description=description or help,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tusk", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"tusk {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands = _Commands(sub)
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TuskError as exc:
        print(f"tusk: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tusk: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

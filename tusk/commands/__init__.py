"""Subcommands of ``tusk``, one module per command group, and what they share.

A module here defines ``register(commands)``: ``commands.add(name, help, group=None)`` returns an
argparse parser; set ``func`` on it with ``parser.set_defaults(func=handler)``. Handlers take the
parsed arguments, print a human summary, write JSON with :func:`emit_json` and return an exit
status. Import heavy libraries inside handlers, not at module level.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..plaintable import format_table  # noqa: F401 - the commands' table, re-exported
from ..runs import write_json


def add_common(
    parser: argparse.ArgumentParser, *, json_help: str = "also write the results as JSON"
) -> None:
    """The options every command has: ``--json PATH`` and ``--quiet``."""
    parser.add_argument("--json", metavar="PATH", type=Path, help=json_help)
    parser.add_argument("--quiet", action="store_true", help="no progress display")


def emit_json(args: argparse.Namespace, payload: dict) -> None:
    """Write ``payload`` to ``--json PATH`` when given."""
    if getattr(args, "json", None) is not None:
        write_json(args.json, payload)
        print(f"wrote {args.json}")

"""Run a snippet of Python against another checkout of tusk and read back its JSON: the
baseline side of the benchmarks that compare two checkouts in one run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path


def run_in_checkout(root: Path, code: str, *args: str) -> dict:
    """``python -c code args`` with ``root``'s tusk importable; the last stdout line as JSON.

    It runs in ``root``: ``-c`` puts the working folder first on sys.path, so from anywhere else
    the working folder's tusk would be measured instead of ``root``'s. BLAS on one thread, so
    that both sides see the same machine."""
    env = {**os.environ, "PYTHONPATH": str(root), "OPENBLAS_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])

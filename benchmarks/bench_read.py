"""Reading one large run: wall time, CPU time and peak memory of each reader.

Readers: ``csv`` (tusk.runs.read_run on the CSV: pyarrow when installed), ``csv-numpy`` (the
same without pyarrow: numpy's loadtxt streaming the file), ``parquet`` (the same run as
Parquet), and ``reference`` (what tusk 0.x did: the whole text read into a string and parsed by
``np.loadtxt`` from a StringIO, then one copy per column). Each reader runs in its own process,
measured by the kernel (``os.wait4``).

Usage::

    python benchmarks/bench_read.py --rows 1000000 --out /tmp/bigrun --json read.json

writes ``OUT/run.csv`` and ``OUT/run.parquet`` once (a paper-campaign training run tiled to
``--rows``), then times the readers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MAKE = """
import sys, numpy as np
from tusk import runs
from tusk.tunnel.campaign import paper_specs, simulate_run
from tusk.tunnel import TunnelConfig
spec = [s for s in paper_specs() if s.role == "training"][0]
run = simulate_run(spec, TunnelConfig.coerce(None), 0)
n = int(sys.argv[2]); reps = -(-n // len(run))
data = {k: np.tile(v, reps)[:n] for k, v in run.data.items()}
data["t_s"] = (np.arange(n) + 1) * 0.01
big = runs.Run(data, {k: v for k, v in run.meta.items() if k != "name"})
runs.write_run(big, sys.argv[1] + "/run.csv")
runs.write_run(big, sys.argv[1] + "/run.parquet")
"""

READERS = {
    "csv": "from tusk.runs import read_run; r = read_run(sys.argv[1] + '/run.csv')",
    "csv-numpy": (
        "import tusk.runs_io as io_; io_._pyarrow = lambda: None\n"
        "from tusk.runs import read_run; r = read_run(sys.argv[1] + '/run.csv')"
    ),
    "parquet": "from tusk.runs import read_run; r = read_run(sys.argv[1] + '/run.parquet')",
    "reference": (
        "import io, numpy as np\n"
        "text = open(sys.argv[1] + '/run.csv', encoding='utf-8').read()\n"
        "t = np.loadtxt(io.StringIO(text.partition('\\n')[2]), delimiter=',', ndmin=2)\n"
        "cols = [np.ascontiguousarray(t[:, i]) for i in range(t.shape[1])]\n"
        "r = cols"
    ),
}


def _load() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def measure(code: str, folder: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    load0 = _load()
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", "import sys\n" + code, str(folder)], env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    return {
        "rc": os.waitstatus_to_exitcode(status),
        "wall_s": time.perf_counter() - start,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_bytes": usage.ru_maxrss * 1024,
        "loadavg_1min": [load0, _load()],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--out", type=Path, default=Path("bench-read"))
    ap.add_argument("--readers", default=",".join(READERS))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if not (args.out / "run.parquet").is_file():
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        subprocess.run(
            [sys.executable, "-c", MAKE, str(args.out), str(args.rows)], env=env, check=True
        )
    sizes = {p.suffix: p.stat().st_size for p in args.out.glob("run.*")}
    results = {}
    for name in args.readers.split(","):
        res = measure(READERS[name], args.out)
        results[name] = res
        print(
            f"{name:10s} rc={res['rc']} wall {res['wall_s']:6.1f} s  cpu {res['cpu_s']:6.1f} s  "
            f"peak {res['peak_rss_bytes'] / 1e9:5.2f} GB  load {res['loadavg_1min'][0]:.1f}",
            flush=True,
        )
    if args.json:
        payload = {"rows": args.rows, "file_bytes": sizes, "results": results}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

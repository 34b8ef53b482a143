"""Cost versus length: peak memory and wall time of reading a campaign, ``tusk train``,
``tusk evaluate`` and ``tusk diagnose`` on the paper campaign made K times longer.

For every K in ``--scales`` the campaign is generated once (``tusk tunnel simulate --campaign
paper --length-scale K``, kept in ``--data DIR/paperK``), then each step runs as its own
``tusk`` process and is measured by the kernel (``os.wait4``: the child's peak resident memory,
its wall and CPU time). The memory target of issue 18 is drawn beside it: 0.5 GB plus twice the
campaign's own arrays in float64 (every cell of every run, 8 bytes).

Usage::

    python benchmarks/bench_scale.py --scales 0.25,1,4 --data /tmp/scale --json scale.json \\
        --figure docs/figures/scale.png
    nice -n 10 python benchmarks/bench_scale.py --scales 16,30 --data /tmp/scale \\
        --json scale-big.json --steps read,diagnose

``--merge A.json,B.json`` draws one figure from several result files (per length scale, the
later file's steps replace the earlier's; ``--scales ''`` measures nothing). The machine's load
average is recorded beside every timing: compare times only within one run.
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
STEPS = ("read", "train", "evaluate", "diagnose")
READ_CODE = (
    "import sys; from tusk.runs import read_runs; c = read_runs(sys.argv[1]); "
    "print(sum(len(r) for r in c.runs), sum(len(r) * len(r.columns) for r in c.runs))"
)


def _loadavg() -> float:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except OSError:
        return float("nan")


def measure(argv: list[str], log: Path) -> dict:
    """Run ``argv`` as a child process; its wall time, CPU time and peak RSS (kernel counts)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    load0 = _loadavg()
    start = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    rc = os.waitstatus_to_exitcode(status)
    return {
        "argv": argv[1:],
        "rc": rc,
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_bytes": usage.ru_maxrss * 1024,
        "loadavg_1min": [load0, _loadavg()],
        "log": str(log),
    }


def tusk(*args: str) -> list[str]:
    return [sys.executable, "-m", "tusk.cli", *args]


def run_scale(k: float, data: Path, steps: tuple[str, ...], fmt: str, args) -> dict:
    camp = data / f"paper{k:g}"
    out: dict = {"scale": k, "campaign": str(camp)}
    if not (camp / "campaign.json").is_file():
        out["generate"] = measure(
            tusk(
                "tunnel",
                "simulate",
                "--campaign",
                "paper",
                "--length-scale",
                f"{k:g}",
                "--out",
                str(camp),
                "--format",
                fmt,
                "--quiet",
            ),
            data / f"generate{k:g}.log",
        )
    model = camp / "bench_model.safetensors"
    for step in steps:
        log = data / f"{step}{k:g}.log"
        if step == "read":
            res = measure([sys.executable, "-c", READ_CODE, str(camp)], log)
            samples, cells = (int(v) for v in log.read_text().split()[:2])
            out.update(samples=samples, cells=cells, arrays_bytes=8 * cells)
        elif step == "train":
            res = measure(
                tusk(
                    "train",
                    str(camp),
                    "--model",
                    args.model,
                    "--out",
                    str(model),
                    "--seed",
                    "0",
                    "--device",
                    "cpu",
                    *(["--max-epochs", str(args.max_epochs)] if args.max_epochs else []),
                    "--quiet",
                ),
                log,
            )
        elif step == "evaluate":
            res = measure(tusk("evaluate", str(model), str(camp), "--quiet"), log)
        else:
            which = str(model) if args.diagnose_model == "trained" else "linear"
            diag_json = data / f"diagnose{k:g}.json"
            res = measure(
                tusk("diagnose", which, str(camp), "--quiet", "--json", str(diag_json)), log
            )
            if diag_json.is_file():
                d = json.loads(diag_json.read_text())
                res["verdict"] = d.get("verdict")
                res["diagnosed_samples"] = d.get("data", {}).get("samples")
        out[step] = res
        print(
            f"K={k:g} {step:9s} rc={res['rc']} wall {res['wall_s']:8.1f} s  cpu "
            f"{res['cpu_s']:8.1f} s  peak {res['peak_rss_bytes'] / 1e9:6.2f} GB  load "
            f"{res['loadavg_1min'][0]:.1f}-{res['loadavg_1min'][1]:.1f}",
            flush=True,
        )
    if "arrays_bytes" in out:
        out["memory_target_bytes"] = 0.5e9 + 2 * out["arrays_bytes"]
    return out


def figure(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted((r for r in results if "samples" in r), key=lambda r: r["samples"])
    fig, (ax_m, ax_t) = plt.subplots(1, 2, figsize=(11, 4.2))
    n = [r["samples"] / 1e6 for r in rows]
    for i, (step, mark) in enumerate(zip(STEPS, "osd^", strict=True)):
        color = f"C{i}"
        pts = [(x, r[step]) for x, r in zip(n, rows, strict=True) if step in r]
        pts = [(x, s) for x, s in pts if s["rc"] == 0]
        if not pts:
            continue
        xs = [x for x, _ in pts]
        peaks = [s["peak_rss_bytes"] / 1e9 for _, s in pts]
        ax_m.plot(xs, peaks, marker=mark, color=color, label=step)
        ax_t.plot(xs, [s["wall_s"] for _, s in pts], marker=mark, color=color, label=step)
        ax_t.plot(xs, [s["cpu_s"] for _, s in pts], marker=mark, color=color, ls=":")
    ax_m.plot(n, [r["memory_target_bytes"] / 1e9 for r in rows], "k--", label="target")
    ax_m.set(xlabel="campaign samples [millions]", ylabel="peak resident memory [GB]")
    ax_m.set_title("peak memory (target: 0.5 GB + 2 x the campaign's float64 arrays)", fontsize=9)
    ax_t.set(xlabel="campaign samples [millions]", ylabel="time [s]", xscale="log", yscale="log")
    ax_t.set_title("wall time (solid), CPU time (dotted); shared 2-core machine", fontsize=9)
    if n:
        ref = [r for r in rows if "diagnose" in r and r["diagnose"]["rc"] == 0]
        if ref:
            x0, t0 = ref[0]["samples"] / 1e6, ref[0]["diagnose"]["cpu_s"]
            line = [t0 * x / x0 for x in n]
            ax_t.plot(n, line, color="grey", lw=0.8, label="diagnose CPU, linear")
    for ax in (ax_m, ax_t):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scales", default="0.25,1,4", help="length scales K (comma list)")
    ap.add_argument("--data", type=Path, default=Path("scale-data"), help="campaign folders")
    ap.add_argument("--steps", default=",".join(STEPS), help=f"of {', '.join(STEPS)}")
    ap.add_argument("--format", default="parquet", choices=("csv", "parquet"))
    ap.add_argument("--model", default="affine-sym", help="model kind trained")
    ap.add_argument("--max-epochs", type=int, default=None)
    ap.add_argument(
        "--diagnose-model",
        choices=("linear", "trained"),
        default="linear",
        help="base model of the diagnosis: `linear` (fitted on the training runs) or the "
        "model trained in the train step",
    )
    ap.add_argument("--json", type=Path)
    ap.add_argument("--figure", type=Path)
    ap.add_argument(
        "--merge",
        default="",
        help="comma list of result JSON files to draw too (this run's steps replace theirs)",
    )
    ap.add_argument("--merged-json", type=Path, help="write the combined results here")
    args = ap.parse_args()
    steps = tuple(s for s in args.steps.split(",") if s)
    unknown = set(steps) - set(STEPS)
    if unknown:
        ap.error(f"unknown steps {sorted(unknown)}")
    args.data.mkdir(parents=True, exist_ok=True)
    results = []
    for k in (float(s) for s in args.scales.split(",") if s):
        results.append(run_scale(k, args.data, steps, args.format, args))
        if args.json:  # after every scale, so a long run leaves what it has
            args.json.write_text(json.dumps({"results": results}, indent=2) + "\n")
    merged = []
    for extra in (p for p in args.merge.split(",") if p):
        merged += json.loads(Path(extra).read_text())["results"]
    merged = combined(merged + results)
    if args.merged_json:
        args.merged_json.write_text(json.dumps({"results": merged}, indent=2) + "\n")
    print(table(merged))
    if args.figure:
        figure(merged, args.figure)
        print(f"wrote {args.figure}")
    return 0


def table(results: list[dict]) -> str:
    """The results as a markdown table: per step peak memory, CPU and wall time, load."""
    head = "| K | samples (diagnosed) | target | " + " | ".join(STEPS) + " |"
    lines = [head, "|" + "---|" * (3 + len(STEPS))]
    for r in results:
        diag = r.get("diagnose", {})
        n = f"{r.get('samples', 0):,} ({diag.get('diagnosed_samples') or 0:,})"
        cells = [f"{r['scale']:g}", n, f"{r.get('memory_target_bytes', 0) / 1e9:.2f} GB"]
        for step in STEPS:
            m = r.get(step)
            if not m or m["rc"] != 0:
                cells.append("-" if not m else f"failed (rc {m['rc']})")
                continue
            load = "-".join(f"{v:.1f}" for v in m["loadavg_1min"])
            cells.append(
                f"{m['peak_rss_bytes'] / 1e9:.2f} GB, {m['cpu_s']:.1f} s CPU, "
                f"{m['wall_s']:.0f} s wall (load {load})"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def combined(results: list[dict]) -> list[dict]:
    """One entry per length scale: the steps of later results replace those of earlier ones
    (a step measured again, e.g. the diagnosis after a change, over the older figures)."""
    by_scale: dict[float, dict] = {}
    for r in results:
        by_scale.setdefault(r["scale"], {}).update(r)
    return [by_scale[k] for k in sorted(by_scale)]


if __name__ == "__main__":
    raise SystemExit(main())

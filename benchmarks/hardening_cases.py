"""Bad-input cases of issue 15, run through the ``tusk`` command of whichever tusk is importable.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/hardening_cases.py --json cases.json
    PYTHONPATH=/work/main .venv/bin/python benchmarks/hardening_cases.py   # the code before

Builds a small synthetic campaign, a linear probe calibration, a model trained for two epochs
and a copy of one Aeroprobe PCF file (when ../shared/data is there), damages them one way per
case, runs the command on each and counts a case as failed unless it ends within 10 s, with
the exit status the case expects (2 for bad input, 0 where the input is valid), no traceback,
one ``tusk: error:`` line, and nothing of a file outside the campaign in the message. Prints
one line per case and the counts per category of the issue; ``--json`` writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the damaged-file builders live beside the tests

from tests.damage import edit_index, rewrite_safetensors, tensor_edit  # noqa: E402

PCF = ROOT.parent / "shared" / "data" / "aeroprobe" / "16071-1_M036.pcf"
TIMEOUT_S = 10.0
# `tusk` through the importable tusk; the hang cases make the library warn as a third party would
RUNNER = "import sys\nfrom tusk.cli import main\n{patch}sys.exit(main(sys.argv[1:]))\n"
THIRD_PARTY_WARNING = """import warnings, tusk.learning as L
for _name in ("fit", "evaluate"):
    def _wrap(f):
        def g(*a, **k):
            warnings.warn("a library's own warning", RuntimeWarning)
            return f(*a, **k)
        return g
    setattr(L, _name, _wrap(getattr(L, _name)))
"""


def run_tusk(args: list[str], *, patch: str = "", timeout_s: float = TIMEOUT_S) -> dict:
    code = RUNNER.format(patch=patch)
    start = time.perf_counter()
    try:
        p = subprocess.run(
            [sys.executable, "-c", code, *map(str, args)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            cwd=tempfile.gettempdir(),  # not the checkout: `-c` puts the cwd first on sys.path
            env={**os.environ, "PYTHONHASHSEED": "0"},
        )
        rc, out, err = p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired as exc:
        rc, out, err = None, exc.stdout or "", exc.stderr or ""
        out = out.decode() if isinstance(out, bytes) else out
        err = err.decode() if isinstance(err, bytes) else err
    return {"rc": rc, "stdout": out, "stderr": err, "wall_s": time.perf_counter() - start}


# -- fixtures ----------------------------------------------------------------------------------
def make_fixtures(base: Path) -> dict:
    from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign
    from tusk.runs import write_campaign

    camp = synthetic_campaign(seed=0, n_training=2, speeds=(10,), duration_s=4.0, rate_hz=25.0)
    write_campaign(camp, base / "good")
    cal = LinearProbeCalibration().save(base / "cal.safetensors")
    r = run_tusk(
        [
            "train",
            base / "good",
            "--calibration",
            cal,
            "--max-epochs",
            "2",
            "--out",
            base / "model.safetensors",
            "--quiet",
        ],
        timeout_s=120,
    )
    if r["rc"] != 0:
        raise SystemExit(f"fixture model failed: {r['stderr']}")
    return {"campaign": base / "good", "cal": cal, "model": base / "model.safetensors"}


def campaign_copy(fx: dict, base: Path, name: str) -> Path:
    dst = base / name
    shutil.copytree(fx["campaign"], dst)
    return dst


def first_run(camp: Path, role: str = "training") -> Path:
    index = json.loads((camp / "campaign.json").read_text())
    entry = next(e for e in index["runs"] if e["role"] == role)
    return camp / entry["file"]


# -- cases -------------------------------------------------------------------------------------
def cases(fx: dict, base: Path):
    """Yield (category, name, argv, expected rc, extra check or None, patch)."""
    model, good = fx["model"], fx["campaign"]
    n = [0]

    def camp(edit_run=None, role="training", sidecar=None, index=None):
        n[0] += 1
        c = campaign_copy(fx, base, f"c{n[0]}")
        if edit_run is not None:
            run = first_run(c, role)
            run.write_bytes(edit_run(run.read_bytes()))
        if sidecar is not None:
            first_run(c, role).with_suffix(".json").write_bytes(sidecar)
        if index is not None:
            edit_index(c, index)
        return c

    def mdl(edit):
        n[0] += 1
        return rewrite_safetensors(model, base / f"m{n[0]}.safetensors", edit)

    def cell(value: bytes, row: int = 3, col: int = 5):
        def edit(data: bytes) -> bytes:
            lines = data.split(b"\n")
            cells = lines[row].split(b",")
            cells[col] = value
            lines[row] = b",".join(cells)
            return b"\n".join(lines)

        return edit

    def train(c):
        return [
            "train",
            c,
            "--calibration",
            fx["cal"],
            "--max-epochs",
            "1",
            "--out",
            base / "out.safetensors",
            "--quiet",
        ]  # noqa: E731

    evaluate = lambda m, c=good: ["evaluate", m, c]  # noqa: E731
    no_root = lambda r: "root:" not in r["stderr"] and "Name:" not in r["stderr"]  # noqa: E731

    def one_line_warning(r):
        return (
            any(  # noqa: E731
                ln.startswith("tusk: warning: ") for ln in r["stderr"].splitlines()
            )
            and "warnings.warn" not in r["stderr"]
        )

    # 1 hangs: a warning that is not tusk's own, during train and evaluate
    yield (
        "1 hang",
        "train + third-party warning",
        train(good),
        0,
        one_line_warning,
        THIRD_PARTY_WARNING,
    )
    yield (
        "1 hang",
        "evaluate + third-party warning",
        evaluate(model),
        0,
        one_line_warning,
        THIRD_PARTY_WARNING,
    )
    # 6 tracebacks
    yield (
        "6 traceback",
        "non-UTF-8 byte in a CSV",
        evaluate(model, camp(cell(b"1.0\xff"), "validation")),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "UTF-16 CSV",
        evaluate(model, camp(lambda d: d.decode().encode("utf-16"), "validation")),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "non-UTF-8 sidecar",
        evaluate(model, camp(role="validation", sidecar=b'{"stage": "I\xff"}')),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "UTF-16 sidecar",
        evaluate(model, camp(role="validation", sidecar='{"stage": "I"}'.encode("utf-16"))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "cell over 131072 characters",
        evaluate(model, camp(cell(b"1" * 140000), "validation")),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "header over 131072 characters",
        evaluate(model, camp(lambda d: b"x" * 140000 + b"_s," + d, "validation")),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "sidecar nested 50k deep",
        evaluate(
            model, camp(role="validation", sidecar=b'{"a": ' + b"[" * 50000 + b"]" * 50000 + b"}")
        ),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "5000-digit integer in a sidecar",
        evaluate(model, camp(role="validation", sidecar=b'{"seed": ' + b"9" * 5000 + b"}")),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "model header nested 50k deep",
        evaluate(mdl(lambda h, t: ('{"a": ' + "[" * 50000 + "]" * 50000 + "}", t))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "5000-digit integer in a model header",
        evaluate(mdl(lambda h, t: (json.dumps(h)[:-1] + ', "x": ' + "9" * 5000 + "}", t))),
        2,
        None,
        "",
    )
    for bad in (123, None, ["a.csv"]):
        yield (
            "6 traceback",
            f"campaign.json file: {json.dumps(bad)}",
            evaluate(model, camp(index=lambda i, b=bad: i["runs"][0].update(file=b))),
            2,
            None,
            "",
        )
    yield (
        "6 traceback",
        "model architecture null",
        evaluate(mdl(lambda h, t: ({**h, "architecture": None}, t))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "model normalization a list",
        evaluate(mdl(lambda h, t: ({**h, "normalization": [1, 2]}, t))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "model training info a list",
        evaluate(mdl(lambda h, t: ({**h, "training": [1]}, t))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "1e30 in a training run's Fz_n",
        train(camp(cell(b"1e30", col=1 + 10 + 7 + 4 + 2))),
        2,
        None,
        "",
    )
    yield (
        "6 traceback",
        "tensor reshaped, same byte count",
        evaluate(
            mdl(
                lambda h, t: (
                    h,
                    {
                        **t,
                        "hidden.0.weight": [
                            t["hidden.0.weight"][0],
                            [t["hidden.0.weight"][1][1], t["hidden.0.weight"][1][0]],
                            t["hidden.0.weight"][2],
                        ],
                    },
                )
            )
        ),
        2,
        None,
        "",
    )

    # 7 corrupt models
    def weights(fn, name="hidden.0.weight"):
        return tensor_edit(name, fn)

    def relabel(dtype):
        def edit(h, t):
            d, s, data = t["head_a.weight"]
            if dtype == "F16":
                a = np.frombuffer(data, np.float32).astype(np.float16)
                t["head_a.weight"] = ["F16", s, a.tobytes()]
            else:
                t["head_a.weight"] = [dtype, s, data]
            return h, t

        return edit

    def nan_norm(h, t):
        h = dict(h)
        h["normalization"] = {**h["normalization"], "y_scale": [float("nan")] * 6}
        return json.dumps(h), t

    def extra(h, t):
        t = dict(t)
        t["extra.weight"] = ["F32", [2], np.zeros(2, np.float32).tobytes()]
        return h, t

    yield (
        "7 corrupt model",
        "NaN weights",
        evaluate(mdl(weights(lambda a: a * np.nan))),
        2,
        None,
        "",
    )
    yield (
        "7 corrupt model",
        "inf weights",
        evaluate(mdl(weights(lambda a: a + np.inf))),
        2,
        None,
        "",
    )
    yield "7 corrupt model", "NaN normalization", evaluate(mdl(nan_norm)), 2, None, ""
    yield "7 corrupt model", "F32 relabelled I32", evaluate(mdl(relabel("I32"))), 2, None, ""
    yield "7 corrupt model", "float16 tensor", evaluate(mdl(relabel("F16"))), 2, None, ""
    yield "7 corrupt model", "an extra tensor", evaluate(mdl(extra)), 2, None, ""
    yield (
        "7 corrupt model",
        "first layer 64x20 not 64x13",
        evaluate(mdl(weights(lambda a: np.hstack([a, np.zeros((a.shape[0], 7), a.dtype)])))),
        2,
        None,
        "",
    )
    # 8 paths out of the campaign
    for target in ("../../../../etc/passwd", "/etc/passwd", "/proc/self/status"):
        yield (
            "8 path escape",
            f"entry {target}",
            evaluate(model, camp(index=lambda i, t=target: i["runs"][-1].update(file=t))),
            2,
            no_root,
            "",
        )
    c = camp()
    (c / "link.csv").symlink_to("/etc/passwd")
    edit_index(c, lambda i: i["runs"][-1].update(file="link.csv"))
    yield "8 path escape", "symlink to /etc/passwd", evaluate(model, c), 2, no_root, ""
    # 9 questionable data
    yield (
        "9 questionable",
        "data row starting with #",
        evaluate(model, camp(cell(b"#1.0", col=0), "validation")),
        2,
        None,
        "",
    )
    yield (
        "9 questionable",
        "1e30 Pa in one cell",
        evaluate(model, camp(cell(b"1e30", col=1), "validation")),
        2,
        None,
        "",
    )
    yield (
        "9 questionable",
        "a run listed twice",
        train(camp(index=lambda i: i["runs"].append(dict(i["runs"][0])))),
        2,
        None,
        "",
    )
    # 10 messages
    yield (
        "10 message",
        "UTF-8 BOM is read",
        evaluate(model, camp(lambda d: b"\xef\xbb\xbf" + d, "validation")),
        0,
        None,
        "",
    )

    def bad_embedded(h, t):
        h = {**h, "calibration": {**h["calibration"], "kind": "probe_calibration"}}
        return h, t

    yield (
        "10 message",
        "embedded calibration error names the model",
        evaluate(mdl(bad_embedded)),
        2,
        lambda r: "/tmp" not in r["stderr"].replace(str(base), ""),
        "",
    )
    # PCF
    if PCF.is_file():
        text = PCF.read_text()

        def pcf(name, fn):
            path = base / f"{name}.pcf"
            path.write_text(fn(text))
            return ["calibrate", path, "--method", "polynomial", "--quiet"]

        def header(key, value):
            return lambda t: "\n".join(
                f"{key}={value}" if ln.startswith(f"{key}=") else ln for ln in t.split("\n")
            )

        def data_cell(value, line=20):
            def fn(t):
                lines = t.split("\n")
                cells = lines[line - 1].split("\t")
                cells[2] = value
                lines[line - 1] = "\t".join(cells)
                return "\n".join(lines)

            return fn

        def cal_pts(k):
            def fn(t):
                lines = t.split("\n")
                keep = lines[:14] + lines[14 + 490 - k :]
                return header("CalPts", k)("\n".join(keep))

            return fn

        for k in (0, 1, 5):
            yield "6 traceback", f"PCF CalPts {k}", pcf(f"cal{k}", cal_pts(k)), 2, None, ""
        yield "6 traceback", "PCF Mach fast", pcf("mach", header("Mach", "fast")), 2, None, ""

        def tst0(t):
            lines = t.split("\n")
            return header("TstPts", 0)("\n".join(lines[: 14 + 490]) + "\n")

        yield "9 questionable", "PCF TstPts 0", pcf("tst0", tst0), 2, None, ""
        yield "9 questionable", "PCF cell 1_0", pcf("under", data_cell("  1_0")), 2, None, ""

        def flat_ports(t, line=20):
            lines = t.split("\n")
            cells = lines[line - 1].split("\t")
            cells[2:7] = ["  0.50000"] * 5
            lines[line - 1] = "\t".join(cells)
            return "\n".join(lines)

        yield (
            "10 message",
            "PCF error names the file line, no Python option",
            pcf("flat", flat_ports),
            2,
            lambda r: "line 20" in r["stderr"] and "on_low_dp" not in r["stderr"],
            "",
        )


def judge(r: dict, expect_rc: int, check, timeout_s: float = TIMEOUT_S) -> tuple[bool, str]:
    if r["rc"] is None:
        return False, f"hung (> {timeout_s:g} s)"
    if "Traceback" in r["stderr"]:
        return False, "traceback: " + r["stderr"].strip().splitlines()[-1][:100]
    if r["rc"] != expect_rc:
        return False, f"exit {r['rc']}, expected {expect_rc}: " + (
            r["stderr"].strip()[-100:] or r["stdout"].strip()[-100:]
        )
    errors = [ln for ln in r["stderr"].splitlines() if ln.startswith("tusk: error:")]
    if expect_rc == 2 and len(errors) != 1:
        return False, f"{len(errors)} error lines"
    if check is not None and not check(r):
        return False, "message check failed: " + r["stderr"].strip()[-150:]
    return True, (errors[0][:150] if errors else "ok")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument(
        "--timeout", type=float, default=TIMEOUT_S, help="seconds a case may take (default 10)"
    )
    args = parser.parse_args(argv)
    import tusk

    results = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        fx = make_fixtures(base)
        for category, name, argv_, rc, check, patch in cases(fx, base):
            r = run_tusk(argv_, patch=patch, timeout_s=args.timeout)
            ok, why = judge(r, rc, check, args.timeout)
            results.append(
                {
                    "category": category,
                    "case": name,
                    "ok": ok,
                    "why": why,
                    "wall_s": round(r["wall_s"], 2),
                }
            )
            print(f"{'ok  ' if ok else 'FAIL'} [{category}] {name}: {why}", flush=True)
    summary: dict[str, dict] = {}
    for r in results:
        s = summary.setdefault(r["category"], {"cases": 0, "failed": 0})
        s["cases"] += 1
        s["failed"] += not r["ok"]
    print()
    for cat, s in sorted(summary.items(), key=lambda kv: int(kv[0].split()[0])):
        print(f"{cat:20s} {s['cases']:3d} cases, {s['failed']:3d} failed")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "tusk": tusk.__file__,
                    "summary": summary,
                    "cases": results,
                    "load_average": open("/proc/loadavg").read().split()[:3],
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

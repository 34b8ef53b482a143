"""The library-level faults of issue 15 (link, logs, solver stalls, pinned variables, non-finite
model output), run against whichever tusk is importable, counted per category.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/hardening_library.py --json lib.json
    PYTHONPATH=/work/main .venv/bin/python benchmarks/hardening_library.py   # the code before

Works on the layout before issue 12 (``tusk.io.link``) and after (``tusk.io.host.link``). A case
fails when: the link takes more than 40 frames (100 ms at 400 Hz) to return the real stream, or
miscounts (a frame counted twice, lost frames that were not lost); a log does not read back
with ``read_run``, holds a row twice, or the loop stopped or wrote no statistics; a solve takes
more than 1 s or prints; a solver fails on a problem the exact ``box`` solver solves; a
non-finite model output onboard is not an event.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fuzz_protocol import FeedLink, sensor_frame  # the same fed link and frames

import tusk
from tusk.io import protocol as P

TMP = Path(tempfile.mkdtemp(prefix="hardening_lib_"))


def child(
    code: str, timeout_s: float = 60.0, prelude: str = ""
) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(
            [sys.executable, "-c", prelude + code],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            cwd=TMP,  # not a checkout: `-c` puts the cwd first on sys.path
        )
    except subprocess.TimeoutExpired:
        return None


# -- 2 link ---------------------------------------------------------------------------------------
def link_case(before: list[int], after: list[int], forged: list[int] = ()) -> tuple[bool, str]:
    link = FeedLink()
    got = []
    for s in [*before, *forged, *after]:
        link.queue.append(sensor_frame(s))
        fresh = [f for f, ok in link._receive(0.0) if ok]
        got.append(fresh[-1].seq if fresh else None)
    tail = got[len(before) + len(forged) :]
    want = [s % 2**32 for s in after]
    wait = next((i for i, (g, w) in enumerate(zip(tail, want, strict=True)) if g == w), len(want))
    st = link.stats
    dropped = sum(getattr(st, k, 0) for k in ("stale", "late", "resync_dropped"))
    returned = sum(g is not None for g in got)
    once = st.sensor_frames == returned + dropped
    ok = wait <= 40 and st.lost == 0 and once
    return ok, f"{wait} frames to resync, lost {st.lost}, counted once {once}"


def link_cases():
    base = list(range(1000, 1300))
    nxt = list(range(1300, 1400))
    for jump in (2, 10, 50, 200, 256, 300, 10**6, 2**31 + 3):
        yield f"forged frame seq +{jump}", link_case(base, nxt, [1299 + jump])
    for uptime in (20, 100, 300, 1000, 5000, 10**6):
        before = list(range(max(0, uptime - 300), uptime))
        yield f"reboot, lost HELLO, after {uptime} frames", link_case(before, list(range(0, 100)))
    yield "out-of-order pair", link_case(base, [1301, 1300, *range(1302, 1400)])
    yield "duplicate", link_case(base, [1300, 1300, *range(1301, 1400)])


# -- 3 disk full, 4 interrupts -----------------------------------------------------------------
LOOP_CODE = """
import json, sys
try:
    from tusk.io.host.mock import MockLink
except ImportError:
    from tusk.io.mock import MockLink
from tusk.io import OnboardLoop
try:
    stats = OnboardLoop(MockLink(), lambda f: ((1.0, 2.0, 3.0, 4.0), {{}}),
                        log_path={path!r}).run(max_ticks={ticks})
    print(json.dumps(stats.as_dict()))
except BaseException as exc:
    print("died:", type(exc).__name__, exc)
"""
EFBIG = (
    "import resource, signal\nsignal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
    "resource.setrlimit(resource.RLIMIT_FSIZE, ({n}, {n}))\n"
)


def log_reads_back(path: Path) -> tuple[bool, str]:
    from tusk.runs import read_run

    try:
        run = read_run(path)
    except Exception as exc:  # noqa: BLE001
        return False, f"read_run: {str(exc)[:80]}"
    if "seq" in run and not (np.diff(run["seq"]) > 0).all():
        return False, "a row twice"
    return True, f"{len(run)} rows"


def disk_full_cases():
    for limit in (30_000, 200_000, 1_000_000):
        path = TMP / f"efbig_{limit}.csv"
        p = child(LOOP_CODE.format(path=str(path), ticks=4000), prelude=EFBIG.format(n=limit))
        if p is None:
            yield f"log limit {limit} B", (False, "hung")
            continue
        last = (p.stdout.strip().splitlines() or [""])[-1]
        if not last.startswith("{"):
            yield f"log limit {limit} B", (False, f"loop died: {last[:80]}")
            continue
        stats = json.loads(last)
        ok, why = log_reads_back(path)
        sidecar = path.with_suffix(".json")
        has_stats = sidecar.is_file() and "loop_stats" in json.loads(sidecar.read_text())
        ok = ok and stats["ticks"] == 4000 and has_stats
        yield f"log limit {limit} B", (ok, f"{stats['ticks']} ticks, {why}, stats {has_stats}")


def interrupt_cases(n_points: int = 40):
    """KeyboardInterrupt at the k-th line executed inside the writer's methods during a flush."""
    from tusk.runs import RunWriter, read_run

    for k in range(1, n_points + 1):
        path = TMP / f"interrupt_{k}.csv"
        writer = RunWriter(path, ("t_s", "x_m"), flush_rows=10)
        state = {"lines": 0, "armed": False, "fired": False}

        def tracer(frame, event, arg, state=state, k=k):
            if event == "call":
                inside = frame.f_code.co_filename.endswith("runs.py") and state["armed"]
                return tracer if inside else None
            if event == "line" and state["armed"] and not state["fired"]:
                state["lines"] += 1
                if state["lines"] == k:
                    state["fired"] = True
                    raise KeyboardInterrupt
            return tracer

        for i in range(100):
            state["armed"] = i == 39  # the 40th append flushes the 4th block
            sys.settrace(tracer if state["armed"] else None)
            try:
                writer.append((0.01 * i, float(i)))
            except KeyboardInterrupt:
                pass
            finally:
                sys.settrace(None)
        try:
            writer.close()
            run = read_run(path)
            x = run["x_m"]
            ok = bool((np.diff(x) > 0).all()) and len(x) >= 90
            why = f"{len(x)} rows" + ("" if ok else ", rows twice or lost")
        except Exception as exc:  # noqa: BLE001
            ok, why = False, f"{type(exc).__name__}: {str(exc)[:70]}"
        if state["fired"]:
            yield f"interrupt at line {k} of a flush", (ok, why)


SIGNAL_CODE = """
import sys
try:
    from tusk.io.host.mock import MockLink
except ImportError:
    from tusk.io.mock import MockLink
from tusk.io import OnboardLoop
import signal
signal.signal(signal.SIGTERM, lambda s, f: (_ for _ in ()).throw(KeyboardInterrupt()))
loop = OnboardLoop(MockLink(), lambda f: ((1.0, 2.0, 3.0, 4.0), {{}}), log_path={path!r})
print("started", flush=True)
loop.run()
print("stopped", loop.stats.ticks, flush=True)
"""


def signal_cases(n: int = 10):
    import signal

    rng = np.random.default_rng(0)
    for sig in (signal.SIGTERM, signal.SIGINT):
        for i in range(n):
            path = TMP / f"sig_{sig}_{i}.csv"
            proc = subprocess.Popen(
                [sys.executable, "-c", SIGNAL_CODE.format(path=str(path))],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                cwd=TMP,
            )
            proc.stdout.readline()
            time.sleep(0.3 + float(rng.uniform(0, 0.5)))
            proc.send_signal(sig)
            try:
                out, err = proc.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                yield f"{signal.Signals(sig).name} {i}", (False, "hung")
                continue
            ok, why = log_reads_back(path)
            sidecar = path.with_suffix(".json")
            stats = sidecar.is_file() and "loop_stats" in json.loads(sidecar.read_text())
            clean = "Traceback" not in err
            yield (
                f"{signal.Signals(sig).name} {i}",
                (ok and stats and clean, f"{why}, stats {stats}, clean {clean}"),
            )


# -- 5 stalls, 11 pinned, 7 onboard non-finite -------------------------------------------------
STALL_CODE = """
import time, numpy as np
from tusk.allocation import Allocator
rng = np.random.default_rng(0)
limits = {{"lb": -25.0, "ub": 25.0, "rate": 150.0}}
a = Allocator(None, backend={backend!r}, limits=limits, n_controls=4)
B = rng.normal(size=(6, 4)) * {scale}
print("ready", flush=True)
t = time.perf_counter(); s = a.step_terms(rng.normal(size=6), B, rng.normal(size=6), 0.0025)
print("solve_s", time.perf_counter() - t, s.status.value, flush=True)
"""


def stall_cases():
    from tusk.allocation import available_backends

    names = [
        b
        for b in ("qpsolvers:proxqp", "casadi:proxqp", "casadi", "osqp", "box")
        if b in available_backends()
    ]
    for backend in names:
        for scale in ("1e155", "1e60", "np.inf"):
            p = child(STALL_CODE.format(backend=backend, scale=scale), timeout_s=20)
            if p is None:
                yield f"{backend}, B x {scale}", (False, "over 20 s")
                continue
            out = p.stdout.split("ready\n", 1)[-1]
            line = [ln for ln in out.splitlines() if ln.startswith("solve_s")]
            printed = len(out) - sum(len(ln) + 1 for ln in line) + len(p.stderr)
            t = float(line[0].split()[1]) if line else float("inf")
            ok = t < 1.0 and printed == 0
            yield f"{backend}, B x {scale}", (ok, f"{t * 1e3:.3g} ms, {printed} chars printed")


def pinned_cases():
    from tusk.allocation import available_backends
    from tusk.allocation.backends import make_backend
    from tusk.allocation.problem import AllocationQP, rate_box
    from tusk.allocation.solve import run_backend

    names = [b for b in available_backends() if b.startswith("qpsolvers:")]
    rng = np.random.default_rng(1)
    problems = []
    for _ in range(60):
        M = rng.normal(size=(6, 4))
        u_prev = rng.uniform(-30, 30, size=4)
        step = np.where(rng.random(4) < 0.5, 0.0, 1.0)
        lo, hi, rec = rate_box(u_prev, -25 * np.ones(4), 25 * np.ones(4), step)
        problems.append(
            AllocationQP(
                H=M.T @ M + 0.1 * np.eye(4),
                f=rng.normal(size=4) * 5,
                lo=lo,
                hi=hi,
                u_prev=u_prev,
                recovering=rec,
            )
        )
    box = make_backend("box", 4)
    refs = [run_backend(box, qp).u for qp in problems]
    for name in names:
        solver = make_backend(name, 4)
        for i, (qp, ref) in enumerate(zip(problems, refs, strict=True)):
            sol = run_backend(solver, qp)
            ok = not sol.failed and float(np.abs(sol.u - ref).max()) < 1e-5
            yield f"{name} problem {i}", (ok, sol.info[:60])


def nonfinite_cases():
    from tusk.allocation import Allocator
    from tusk.controller import WrenchController, WrenchTarget

    try:
        from tusk.io.host.pipeline import OnboardCompute
    except ImportError:
        from tusk.io.pipeline import OnboardCompute

    class Overflowing:
        n_obs = 13

        def observation_frame(self, pressures_pa, taps_pa, rho_kgm3):
            return np.ones(13)

        def affine_terms(self, o, u0=None):
            return np.zeros(6), np.full((6, 4), np.inf)

    model = Overflowing()
    alloc = Allocator(model, limits={"lb": -25.0, "ub": 25.0, "rate": 150.0}, n_controls=4)
    ctrl = WrenchController(model, alloc, WrenchTarget.constant([1.0] * 6))
    compute = OnboardCompute(ctrl, rate_hz=400.0, rho_kgm3=1.2)
    for seq in range(1, 11):
        compute(P.Sensor(seq, seq * 2500, (100.0,) * 10, (0.0,) * 7, (0.0,) * 4, 0, 1))
    events = compute.drain_events() if hasattr(compute, "drain_events") else []
    count = getattr(compute, "nonfinite_ticks", 0)
    yield (
        "inf model terms for 10 live ticks",
        (bool(events) and count == 10, f"{len(events)} events, count {count}"),
    )


CATEGORIES = {
    "2 link": link_cases,
    "3 disk full": disk_full_cases,
    "4 interrupt": interrupt_cases,
    "4 signals": signal_cases,
    "5 stall": stall_cases,
    "7 onboard non-finite": nonfinite_cases,
    "11 pinned": pinned_cases,
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path)
    parser.add_argument("--only", nargs="*", help="categories to run (default all)")
    args = parser.parse_args(argv)
    summary, cases = {}, []
    for cat, gen in CATEGORIES.items():
        if args.only and cat not in args.only:
            continue
        s = summary.setdefault(cat, {"cases": 0, "failed": 0})
        try:
            for name, (ok, why) in gen():
                s["cases"] += 1
                s["failed"] += not ok
                cases.append({"category": cat, "case": name, "ok": ok, "why": why})
                print(f"{'ok  ' if ok else 'FAIL'} [{cat}] {name}: {why}", flush=True)
        except Exception as exc:  # noqa: BLE001 - an API the old code lacks fails the category
            s["error"] = f"{type(exc).__name__}: {exc}"
            print(f"FAIL [{cat}] could not run: {s['error']}", flush=True)
    print()
    for cat, s in summary.items():
        print(f"{cat:22s} {s['cases']:4d} cases, {s['failed']:4d} failed {s.get('error', '')}")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "tusk": tusk.__file__,
                    "summary": summary,
                    "cases": cases,
                    "load_average": open("/proc/loadavg").read().split()[:3],
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

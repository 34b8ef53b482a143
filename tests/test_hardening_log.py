"""Logs survive faults: a write error, an interrupt inside a flush, SIGTERM and SIGKILL leave a
file that reads back with read_run, no row twice, and the loop statistics where the process
survives (docs/onboard.md, "Log durability")."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tusk.errors import LogWriteError, TuskWarning
from tusk.io import OnboardLoop
from tusk.io.host.mock import MockLink
from tusk.runs import RunWriter, read_run

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("t_s", "x_m")


class Interrupted(RunWriter):
    """A writer whose ``n``-th write call is cut: ``where`` in before, partial, after."""

    def __init__(self, *args, n: int, where: str, **kw) -> None:
        self.calls, self.n, self.where = 0, n, where
        super().__init__(*args, **kw)

    def _write_some(self, data: bytes) -> int:
        self.calls += 1
        if self.calls != self.n:
            return super()._write_some(data)
        if self.where == "before":
            raise KeyboardInterrupt
        if self.where == "partial":
            super()._write_some(data[: len(data) // 2])
            raise KeyboardInterrupt
        super()._write_some(data)
        raise KeyboardInterrupt  # the signal lands after the write returned


def rows(i0: int, n: int):
    return [(0.01 * i, float(i)) for i in range(i0, i0 + n)]


@pytest.mark.parametrize("where", ["before", "partial", "after"])
@pytest.mark.parametrize("n", [2, 3, 7])
def test_an_interrupt_inside_a_flush_never_duplicates_or_splits_a_row(tmp_path, where, n):
    path = tmp_path / "log.csv"
    writer = Interrupted(path, COLUMNS, n=n, where=where, flush_rows=10)
    interrupted = 0
    for row in rows(0, 100):
        try:
            writer.append(row)
        except KeyboardInterrupt:
            interrupted += 1  # the loop goes on, as a handler that swallows it would
    writer.close()  # close flushes again: the case that used to write a block twice
    run = read_run(path)
    assert interrupted == 1
    x = run["x_m"]
    assert (np.diff(x) > 0).all()  # nothing twice, nothing out of order
    assert len(x) >= 100 - 10  # at most the interrupted block of 10 rows is lost
    assert set(x) <= set(range(100))


def _fsize_limited(limit_bytes: int, code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a child whose files may not grow past ``limit_bytes`` (EFBIG)."""
    prelude = (
        "import resource, signal\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_bytes}, {limit_bytes}))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", prelude + code],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def test_a_write_error_fails_the_writer_once_and_leaves_a_readable_log(tmp_path):
    path = tmp_path / "log.csv"
    code = f"""
from tusk.errors import LogWriteError
from tusk.runs import RunWriter
w = RunWriter({str(path)!r}, ("t_s", "x_m"), flush_rows=7)
errors = 0
for i in range(5000):
    try:
        w.append((0.01 * i, float(i)))
    except LogWriteError as exc:
        errors += 1
        print("error:", exc)
w.close()
print("errors", errors, "dropped", w.rows_dropped, "written", w.rows_written)
"""
    p = _fsize_limited(20_000, code)
    assert p.returncode == 0, p.stderr
    assert "errors 1 " in p.stdout and "Traceback" not in p.stderr
    run = read_run(path)
    x = run["x_m"]
    assert (x == np.arange(len(x))).all()  # complete rows, in order, none twice
    last = p.stdout.strip().splitlines()[-1].split()  # errors N dropped N written N
    dropped, written = int(last[3]), int(last[5])
    assert len(x) == written and written + dropped == 5000


def test_the_loop_keeps_flying_after_a_log_write_error_and_says_so_once(tmp_path):
    path = tmp_path / "onboard.csv"
    code = f"""
import json
from tusk.io import OnboardLoop
from tusk.io.host.mock import MockLink
stats = OnboardLoop(MockLink(), lambda f: ((1.0, 2.0, 3.0, 4.0), {{}}),
                    log_path={str(path)!r}).run(max_ticks=4000)
print(json.dumps(stats.as_dict()))
"""
    p = _fsize_limited(200_000, code)
    assert p.returncode == 0, p.stderr
    stats = json.loads(p.stdout.strip().splitlines()[-1])
    assert stats["ticks"] == 4000  # control went on to the end
    kinds = [e["kind"] for e in stats["events"]]
    assert kinds.count("log_error") == 1
    run = read_run(path)
    assert 0 < len(run) < 4000 and (np.diff(run["seq"]) > 0).all()
    assert stats["log_rows_dropped"] == 4000 - len(run)
    assert json.loads(path.with_suffix(".json").read_text())["loop_stats"]["ticks"] == 4000


LOOP_CHILD = """
import sys
from tusk.io import OnboardLoop
from tusk.io.host.mock import MockLink
loop = OnboardLoop(MockLink(), lambda f: ((1.0, 2.0, 3.0, 4.0), {{}}), log_path={path!r})
print("started", flush=True)
loop.run()
print("stopped", loop.stats.ticks, flush=True)
"""


def _start_loop(path: Path) -> subprocess.Popen:
    child = subprocess.Popen(
        [sys.executable, "-c", LOOP_CHILD.format(path=str(path))],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert child.stdout.readline().strip() == "started"
    deadline = time.monotonic() + 20
    while (not path.exists() or path.stat().st_size < 50_000) and time.monotonic() < deadline:
        time.sleep(0.02)
    return child


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_stop_cleanly_with_statistics(tmp_path, sig):
    path = tmp_path / "onboard.csv"
    child = _start_loop(path)
    child.send_signal(sig)
    out, err = child.communicate(timeout=30)
    assert child.returncode == 0 and "Traceback" not in err, err
    ticks = int(out.split("stopped")[1])
    run = read_run(path)
    assert len(run) == ticks and (np.diff(run["seq"]) > 0).all()  # every tick, once
    stats = run.meta["loop_stats"]
    assert stats["ticks"] == ticks and stats["events"][-1]["kind"] == "stop"


def test_sigkill_leaves_a_log_that_reads_back(tmp_path):
    path = tmp_path / "onboard.csv"
    child = _start_loop(path)
    child.kill()
    child.wait(timeout=30)
    run = read_run(path)
    assert len(run) > 0 and (np.diff(run["seq"]) > 0).all()


def test_a_log_that_cannot_be_opened_is_one_event_and_the_loop_flies(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    stats = OnboardLoop(
        MockLink(), lambda f: ((0.0,) * 4, {}), log_path=blocker / "sub" / "log.csv"
    ).run(max_ticks=50)
    assert stats.ticks == 50
    assert [e["kind"] for e in stats.events].count("log_error") == 1


def test_log_write_error_is_an_os_error_and_names_the_file(tmp_path):
    exc = LogWriteError(tmp_path / "x.csv", OSError(27, "File too large"), 3)
    assert isinstance(exc, OSError) and "x.csv" in str(exc) and "3 row(s)" in str(exc)


def test_the_device_emulator_keeps_serving_after_a_log_write_error(tmp_path):
    path = tmp_path / "device.csv"
    code = f"""
import warnings
from tusk.io.device import DeviceEmulator, StandInPlant
from tusk.runs import read_run
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    device = DeviceEmulator(StandInPlant(), rate_hz=200.0, log_path={str(path)!r})
    stats = device.serve(duration_s=1.5)
    device.close()
print("frames", stats.frames)
print("warnings", len(caught), caught[0].message if caught else "")
print("rows", len(read_run({str(path)!r})))
"""
    done = _fsize_limited(20_000, code)
    assert done.returncode == 0, done.stderr
    out = dict(line.split(" ", 1) for line in done.stdout.strip().splitlines())
    n_warnings, message = out["warnings"].split(" ", 1)
    assert n_warnings == "1" and "keeps serving without a log" in message  # said once
    # what was written reads back, and the device served on after the log stopped
    assert 0 < int(out["rows"]) < int(out["frames"])


def test_a_row_cut_short_at_the_end_is_left_out_with_a_warning(tmp_path):
    # SIGKILL can cut a write at a page boundary: the kernel stops a write for a fatal signal
    path = tmp_path / "cut.csv"
    with RunWriter(path, ["t_s", "seq", "x"]) as writer:
        for i in range(5):
            writer.append([0.01 * i, i, 2.0 * i])
    whole = path.read_bytes()
    path.write_bytes(whole[: whole.rindex(b"\n", 0, len(whole) - 1) + 4])  # 3 bytes of row 5
    with pytest.warns(TuskWarning, match="cut short"):
        run = read_run(path)
    assert len(run) == 4 and list(run["seq"]) == [0, 1, 2, 3]


def test_a_complete_last_row_without_a_newline_is_kept(tmp_path):
    path = tmp_path / "no_newline.csv"
    path.write_text("t_s,x\n0.0,1.0\n0.01,2.0")
    assert list(read_run(path)["x"]) == [1.0, 2.0]

"""The onboard loop's bookkeeping on the in-memory MockLink (virtual time, deterministic):
arming policy, logging in the run format, statistics, errors and Ctrl-C."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.errors import DimensionError, RunFormatError
from tusk.io import OnboardLoop
from tusk.io import protocol as P
from tusk.io.host.mock import MockLink
from tusk.runs import CONTROLS, PROBE_PORTS, TAPS, read_run


def constant(u=(1.0, 2.0, 3.0, 4.0), extras=None):
    return lambda frame: (u, dict(extras or {}))


def at_tick(n: int, action, u=(5.0, 5.0, 5.0, 5.0)):
    """A compute returning ``u`` that runs ``action()`` in its ``n``-th call."""
    calls = [0]

    def compute(frame):
        calls[0] += 1
        if calls[0] == n:
            action()
        return u, {}

    return compute


def sent_commands(link: MockLink) -> list[P.Command]:
    decoder = P.FrameDecoder()
    frames = [f for data in link.written for f in decoder.feed(data)]
    return [f for f in frames if isinstance(f, P.Command)]


def test_loop_arms_applies_and_logs_every_tick(tmp_path):
    link = MockLink()
    log = tmp_path / "run.csv"
    loop = OnboardLoop(
        link, constant(extras={"target_Fz_n": -3.0}), log_path=log, meta={"seed": 4}
    )
    stats = loop.run(max_ticks=200)
    run = read_run(log, required=[*PROBE_PORTS, *TAPS, *CONTROLS])
    assert len(run) == stats.ticks == 200
    assert run.meta["seed"] == 4 and run.meta["sample_rate_hz"] == 400.0
    assert run.meta["loop_stats"]["ticks"] == 200
    assert (np.diff(run["t_s"]) > 0).all()
    assert np.allclose(np.diff(run["t_s"]), 1 / 400, atol=1e-4)
    assert (run["u_el_deg"] == 3.0).all() and (run["target_Fz_n"] == -3.0).all()
    assert run["armed"][-1] == 1 and run["failsafe"][-1] == 0
    # the command stream: increasing seq, ARM until the device reports live, then plain
    cmds = sent_commands(link)
    seqs = [c.seq for c in cmds]
    assert seqs == list(range(1, len(seqs) + 1))
    assert cmds[0].flags == P.CommandFlag.ARM and cmds[10].flags == 0
    assert cmds[-1].flags == P.CommandFlag.DISARM  # a clean stop leaves the servos at trim
    assert link.core.safety.status & P.Status.FAILSAFE
    assert stats.rate_hz == pytest.approx(400, rel=1e-3)
    assert stats.device_rate_hz == pytest.approx(400, rel=1e-6)
    assert stats.missed_deadlines == 0 and stats.missed_fraction == 0.0


def test_after_a_failsafe_the_loop_does_not_rearm_by_default(tmp_path):
    link = MockLink()
    compute = at_tick(50, lambda: link.advance(0.08))  # a hang longer than the 50 ms watchdog
    stats = OnboardLoop(link, compute, log_path=tmp_path / "r.csv").run(max_ticks=150)
    run = read_run(tmp_path / "r.csv")
    assert stats.failsafes == 1
    assert [e["kind"] for e in stats.events].count("failsafe") == 1
    assert "not re-arming" in next(e["detail"] for e in stats.events if e["kind"] == "failsafe")
    assert (run["failsafe"][60:] == 1).all()
    assert (run[CONTROLS[0]][60:] == 5.0).all()  # commands keep flowing, not applied
    assert (run["applied_la_deg"][-20:] < 0.01).all()  # servos back at trim
    assert all(c.flags == 0 for c in sent_commands(link)[60:-1])


def test_rearm_policy_arms_again_after_a_failsafe():
    link = MockLink()
    stats = OnboardLoop(link, at_tick(50, lambda: link.advance(0.08)), rearm=True).run(
        max_ticks=150
    )
    assert stats.failsafes == 1
    kinds = [e["kind"] for e in stats.events]
    assert kinds.count("arm") == 2 and kinds.index("failsafe") < len(kinds) - 1
    assert np.allclose(link.servo_output_deg, 0.0)  # disarmed at the end
    assert sum(c.flags == P.CommandFlag.ARM for c in sent_commands(link)) >= 2


def test_slow_compute_counts_a_missed_deadline():
    link = MockLink()
    compute = at_tick(20, lambda: link.advance(0.004))  # longer than the 2.5 ms period
    stats = OnboardLoop(link, compute).run(max_ticks=60)
    assert stats.missed_deadlines == 1
    assert stats.latency_ms["max"] == pytest.approx(4.0, abs=0.1)
    assert stats.skipped_frames == 0  # the device's frames waited in the buffer, none were lost


def test_corrupted_frames_are_counted_and_logged(tmp_path):
    count = [0]

    def tamper(wire: bytes) -> bytes:
        count[0] += 1
        if count[0] % 4 == 0:
            wire = bytearray(wire)
            wire[len(wire) // 2] ^= 0x04
        return bytes(wire)

    link = MockLink(tamper=tamper)
    stats = OnboardLoop(link, constant(), log_path=tmp_path / "c.csv").run(max_ticks=100)
    run = read_run(tmp_path / "c.csv")
    assert stats.corrupted_frames >= 20
    assert run["corrupted"].sum() == stats.corrupted_frames
    assert stats.lost_frames >= 15  # the damaged sensor frames show up as seq gaps
    assert run["lost"].sum() == stats.lost_frames


@pytest.mark.parametrize(
    "u, match",
    [
        ((1.0, 2.0, 3.0), "shape"),
        ((1.0, np.nan, 3.0, 4.0), "non-finite command"),
    ],
)
def test_bad_commands_stop_the_run_and_disarm(u, match):
    link = MockLink()
    with pytest.raises(DimensionError, match=match):
        OnboardLoop(link, constant(u)).run(max_ticks=10)
    assert sent_commands(link)[-1].flags == P.CommandFlag.DISARM


def test_extras_must_keep_their_keys(tmp_path):
    link = MockLink()
    n = [0]

    def compute(frame):
        n[0] += 1
        return (0.0,) * 4, ({"a_deg": 1.0} if n[0] < 5 else {"b_deg": 1.0})

    with pytest.raises(RunFormatError, match="same keys"):
        OnboardLoop(link, compute, log_path=tmp_path / "e.csv").run(max_ticks=10)
    assert len(read_run(tmp_path / "e.csv")) == 4  # what was logged stays readable


def test_ctrl_c_ends_cleanly_with_statistics(tmp_path):
    link = MockLink()

    def interrupt():
        raise KeyboardInterrupt

    stats = OnboardLoop(link, at_tick(77, interrupt), log_path=tmp_path / "k.csv").run()
    assert stats.ticks == 76 and stats.events[-1]["kind"] == "stop"
    assert len(read_run(tmp_path / "k.csv")) == 76
    assert "76 ticks" in stats.summary()
    assert sent_commands(link)[-1].flags == P.CommandFlag.DISARM


def test_log_is_readable_while_running(tmp_path):
    """A crash loses at most the rows since the last flush (about 0.1 s), never the file."""
    link = MockLink()
    log = tmp_path / "live.csv"
    loop = OnboardLoop(link, constant(), log_path=log)
    for _ in range(123):
        loop.step()
    run = read_run(log)  # no close: as after a crash or an unplug
    assert 123 - 40 <= len(run) <= 123
    loop.close()
    assert len(read_run(log)) == 123


def test_rate_comes_from_the_device_hello():
    link = MockLink(rate_hz=250.0)
    link.read_sensor(0.1)
    loop = OnboardLoop(link, constant())
    assert loop.rate_hz == pytest.approx(250.0)
    assert loop.deadline_s == pytest.approx(0.004)


def test_loop_stats_meet_the_aims_only_when_rate_compute_and_misses_all_do():
    from tusk.io.host.loop import LoopStats

    good = LoopStats(rate_hz=397.0, compute_ms={"p99": 0.5}, missed_fraction=0.0005)
    assert good.meets_aims(400.0)
    assert not LoopStats(rate_hz=395.0, compute_ms={"p99": 0.5}).meets_aims(400.0)  # -1.25 %
    assert not LoopStats(rate_hz=400.0, compute_ms={"p99": 2.0}).meets_aims(400.0)
    assert not LoopStats(rate_hz=400.0, compute_ms={"p99": 0.5}, missed_fraction=0.001).meets_aims(
        400.0
    )
    assert not LoopStats(rate_hz=400.0).meets_aims(400.0)  # no ticks: no compute figures

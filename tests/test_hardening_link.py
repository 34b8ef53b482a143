"""The host link resynchronises after a forged or corrupt-but-valid frame and after a device
reboot whose HELLO was lost, and counts every sensor frame once (docs/protocol.md)."""

from __future__ import annotations

import pytest

from tusk.io import protocol as P
from tusk.io.host.link import RESYNC_FRAMES, SEQ_WINDOW, Link

RATE_HZ = 400


class FeedLink(Link):
    """A link whose bytes are handed to it one frame per read, on a virtual 400 Hz clock."""

    def __init__(self) -> None:
        super().__init__(timesync_period_s=1e9)
        self.t_us = 0
        self.queue: list[bytes] = []

    def now_us(self) -> int:
        return self.t_us

    def _write(self, data: bytes) -> bool:
        return True

    def _wait_bytes(self, timeout_s: float) -> bytes:
        self.t_us += int(1e6 / RATE_HZ)
        return self.queue.pop(0) if self.queue else b""


def sensor(seq: int) -> bytes:
    return P.encode(
        P.Sensor(
            seq, (seq * 2500) % 2**32, (1.0,) * 10, (0.0,) * 7, (0.0,) * 4, 0, int(P.Status.ARMED)
        )
    )


def feed(link: FeedLink, seqs) -> list[int | None]:
    """The seq each read returned (None: nothing fresh in that read)."""
    out = []
    for seq in seqs:
        link.queue.append(sensor(seq))
        fresh = [f for f, ok in link._receive(0.0) if ok]
        out.append(fresh[-1].seq if fresh else None)
    return out


def counted_once(stats) -> bool:
    s = stats
    return s.sensor_frames == s.returned + s.skipped + s.stale + s.late + s.resync_dropped


def accepted(link, seqs):
    got = feed(link, seqs)
    link.stats.returned += sum(g is not None for g in got)  # _receive does not count returns
    return got


def frames_until_fresh(got: list, real: list) -> int:
    """How many real frames went by before the link returned them again."""
    return next(i for i, (g, r) in enumerate(zip(got, real, strict=True)) if g == r)


def test_a_clean_stream_is_all_fresh_and_a_gap_is_lost():
    link = FeedLink()
    got = accepted(link, [*range(0, 50), *range(53, 60)])
    assert None not in got
    assert link.stats.lost == 3 and link.stats.stale == 0 and counted_once(link.stats)


def test_an_out_of_order_pair_is_late_not_lost_and_not_stale():
    link = FeedLink()
    got = accepted(link, [1, 2, 3, 5, 4, 6, 7])
    assert got == [1, 2, 3, 5, None, 6, 7]
    assert link.stats.lost == 0 and link.stats.late == 1 and link.stats.stale == 0
    assert counted_once(link.stats)


def test_a_duplicate_is_stale():
    link = FeedLink()
    accepted(link, [1, 2, 2, 3])
    assert link.stats.stale == 1 and link.stats.lost == 0 and counted_once(link.stats)


@pytest.mark.parametrize("jump", [1_000_000, 2**31 + 5, SEQ_WINDOW + 1])
def test_a_forged_frame_off_the_window_is_dropped_and_costs_nothing(jump):
    link = FeedLink()
    accepted(link, range(0, 300))
    real = list(range(300, 400))
    got = accepted(link, [(299 + jump) % 2**32, *real])
    assert got[0] is None and got[1:] == real  # the next real frame is fresh again
    assert link.stats.lost == 0 and link.stats.resyncs == 0 and counted_once(link.stats)


@pytest.mark.parametrize("jump", [2, 50, SEQ_WINDOW])
def test_a_forged_frame_inside_the_window_resynchronises_within_40_frames(jump):
    link = FeedLink()
    accepted(link, range(0, 300))
    real = list(range(300, 400))
    got = accepted(link, [299 + jump, *real])
    wait = frames_until_fresh(got[1:], real)
    assert wait <= 40  # 100 ms at 400 Hz
    if jump > RESYNC_FRAMES + 1:
        assert wait == RESYNC_FRAMES and link.stats.resyncs == 1
    assert got[1 + wait :] == real[wait:]
    assert link.stats.lost == 0  # the forged jump's "gap" was never lost
    assert counted_once(link.stats)


@pytest.mark.parametrize("uptime_frames", [20, 100, 300, 5000, 10**6])
def test_a_reboot_whose_hello_was_lost_resynchronises_within_40_frames(uptime_frames):
    link = FeedLink()
    start = max(0, uptime_frames - 300)
    accepted(link, [s % 2**32 for s in range(start, uptime_frames)])
    real = list(range(0, 200))  # the rebooted device counts from 0 again
    got = accepted(link, real)
    wait = frames_until_fresh(got, real)
    assert wait <= 40
    assert got[wait:] == real[wait:]
    assert link.stats.lost == 0 and counted_once(link.stats)


def test_an_outage_longer_than_the_window_counts_its_frames_lost_once():
    link = FeedLink()
    accepted(link, range(0, 100))
    real = list(range(100 + 3 * SEQ_WINDOW, 100 + 3 * SEQ_WINDOW + 50))
    got = accepted(link, real)
    wait = frames_until_fresh(got, real)
    assert wait == RESYNC_FRAMES
    assert link.stats.lost == 3 * SEQ_WINDOW  # the seqs that never arrived, not more
    assert counted_once(link.stats)


def test_a_hello_restarts_the_seq_at_once():
    link = FeedLink()
    accepted(link, range(0, 300))
    hello = P.Hello(P.PROTOCOL_VERSION, 2500, 100, (-25.0,) * 4, (25.0,) * 4, (0.0,) * 4, "dev")
    link.queue.append(P.encode(hello))
    link._receive(0.0)
    assert accepted(link, [0, 1, 2]) == [0, 1, 2]

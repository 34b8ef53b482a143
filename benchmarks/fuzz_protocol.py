"""Fuzz of the wire protocol and the host link's resynchronisation (issue 15).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/fuzz_protocol.py                 # 1e6 frames
    PYTHONPATH=$PWD .venv/bin/python benchmarks/fuzz_protocol.py --frames 200000 --json f.json

Part 1, the decoder: valid frames of every type with random fields, each damaged one way
(random bytes, bit flips, truncation, inserted bytes, a wrong length, a wrong type or version,
or left intact), streamed through :class:`tusk.io.protocol.FrameDecoder` in random chunks.
Counts: exceptions out of the decoder (must be 0), intact frames lost, decoded frames that are
none of the frames sent (corrupt frames accepted, where the damage kept a valid CRC: about 1 in
65,536 of the damaged packets that reach the CRC check), and packets rejected by error code.

Part 2, the link: a clean 400 Hz sensor stream into :class:`tusk.io.host.link.Link` with one
fault per trial at a random time: a forged frame (valid CRC, a random seq), a device reboot whose
HELLO is lost (the seq restarts at 0), an out-of-order pair, a duplicate. Counts the frames until
the link returns the real stream again (aim: at most 40, 100 ms at 400 Hz) and whether every
sensor frame was counted once and ``lost`` is right.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from tusk.io import protocol as P

try:
    from tusk.io.host.link import Link
except ImportError:  # before issue 12's split of tusk.io (to measure main before it)
    from tusk.io.link import Link

KINDS = ("intact", "random", "bitflip", "truncate", "insert", "length", "type", "version")


def random_frame(rng: np.random.Generator) -> P.Frame:
    t = int(rng.integers(5))
    u32 = lambda: int(rng.integers(0, 2**32))  # noqa: E731
    f32 = lambda n: tuple(float(x) for x in rng.normal(0, 100, n).astype(np.float32))  # noqa: E731
    if t == 0:
        return P.Sensor(
            u32(),
            u32(),
            f32(10),
            f32(7),
            f32(4),
            u32(),
            int(rng.integers(0, 2**16)),
            int(rng.integers(0, 2**16)),
            int(rng.integers(0, 2**16)),
            int(rng.integers(0, 2**16)),
        )
    if t == 1:
        return P.Command(u32(), f32(4), int(rng.integers(0, 4)), u32())
    if t == 2:
        return P.TimeSync(u32(), int(rng.integers(0, 2**63)), u32(), u32())
    if t == 3:
        return P.Hello(
            P.PROTOCOL_VERSION,
            int(rng.integers(0, 2**16)),
            u32(),
            f32(4),
            f32(4),
            f32(4),
            "fw-" + str(int(rng.integers(1000))),
        )
    return P.Error(int(rng.integers(0, 256)), u32())


def damage(body: bytes, kind: str, rng: np.random.Generator) -> bytes:
    """The wire bytes of ``body`` (version .. CRC) damaged one way; delimiter included."""
    from tusk.io import cobs

    b = bytearray(body)
    if kind == "length":
        b = b[:-3] + b[-2:] if rng.random() < 0.5 else b[:-2] + bytes([7]) + b[-2:]
    elif kind == "type":
        b[1] = int(rng.choice([0, 6, 7, 200, 255]))
    elif kind == "version":
        b[0] = (b[0] + int(rng.integers(1, 255))) % 256
    wire = bytearray(cobs.encode(bytes(b)))
    if kind == "random":
        wire = bytearray(
            rng.integers(0, 256, size=int(rng.integers(1, 2 * len(wire))))
            .astype(np.uint8)
            .tobytes()
        )
    elif kind == "bitflip":
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(len(wire)))
            wire[i] ^= 1 << int(rng.integers(8))
    elif kind == "truncate":
        wire = wire[: int(rng.integers(0, len(wire)))]
    elif kind == "insert":
        i = int(rng.integers(len(wire) + 1))
        wire[i:i] = rng.integers(0, 256, size=int(rng.integers(1, 4))).astype(np.uint8).tobytes()
    return bytes(wire) + b"\x00"


def fuzz_decoder(n_frames: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    decoder = P.FrameDecoder()
    counts = {k: 0 for k in KINDS}
    crashes, accepted_damaged, decoded = 0, 0, 0
    intact_lost = 0
    batch = 2000
    t0 = time.perf_counter()
    for start in range(0, n_frames, batch):
        frames, wires, kinds = [], [], []
        for _ in range(min(batch, n_frames - start)):
            frame = random_frame(rng)
            kind = KINDS[int(rng.integers(len(KINDS)))]
            counts[kind] += 1
            frames.append(frame)
            kinds.append(kind)
            wires.append(damage(P.encode_body(frame), kind, rng))
        # a delimiter first, so a damaged frame without one cannot swallow the next frame
        stream = b"".join(b"\x00" + w for w in wires)
        cuts = np.sort(rng.integers(0, len(stream), size=len(wires) // 4))
        out = []
        try:
            prev = 0
            for c in [*cuts.tolist(), len(stream)]:
                out += decoder.feed(stream[prev:c])
                prev = c
        except Exception:  # noqa: BLE001 - what the fuzz looks for
            crashes += 1
            decoder = P.FrameDecoder()
            continue
        decoded += len(out)
        sent = {P.encode_body(f) for f in frames}
        got = {P.encode_body(f) for f in out}
        want = {P.encode_body(f) for f, k in zip(frames, kinds, strict=True) if k == "intact"}
        intact_lost += len(want - got)
        # a frame that decodes to none that was sent: the damage kept a valid CRC
        accepted_damaged += sum(P.encode_body(f) not in sent for f in out)
    elapsed = time.perf_counter() - t0
    return {
        "frames": n_frames,
        "by_damage": counts,
        "crashes": crashes,
        "decoded": decoded,
        "intact_lost": intact_lost,
        "damaged_accepted": accepted_damaged,
        "damaged_accepted_rate": accepted_damaged / max(1, n_frames - counts["intact"]),
        "rejected": decoder.corrupted,
        "rejected_by_code": {c.name.lower(): n for c, n in decoder.errors.items()},
        "frames_per_s": n_frames / elapsed,
    }


class FeedLink(Link):
    """A link fed one frame per read on a virtual 400 Hz clock."""

    def __init__(self) -> None:
        super().__init__(timesync_period_s=1e9)
        self.t_us, self.queue = 0, []

    def now_us(self) -> int:
        return self.t_us

    def _write(self, data: bytes) -> bool:
        return True

    def _wait_bytes(self, timeout_s: float) -> bytes:
        self.t_us += 2500
        return self.queue.pop(0) if self.queue else b""


def sensor_frame(seq: int) -> bytes:
    """An armed sensor frame ``seq`` of a 400 Hz stream (flat pressures, zero taps)."""
    return P.encode(
        P.Sensor(
            seq % 2**32,
            (seq * 2500) % 2**32,
            (1.0,) * 10,
            (0.0,) * 7,
            (0.0,) * 4,
            0,
            int(P.Status.ARMED),
        )
    )


def fuzz_link(trials: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    faults = ("forged", "reboot", "swap", "duplicate")
    out = {
        f: {"trials": 0, "max_frames_to_resync": 0, "over_40": 0, "miscounted": 0} for f in faults
    }
    for _ in range(trials):
        fault = faults[int(rng.integers(len(faults)))]
        link = FeedLink()
        start = int(rng.integers(0, 2**32))
        before = int(rng.integers(5, 400))
        seqs = [start + i for i in range(before)]
        real_after = [start + before + i for i in range(100)]
        wire = [sensor_frame(s) for s in seqs]
        expect_lost = 0
        if fault == "forged":  # half of them inside the window, where they cost a resync
            jump = int(rng.integers(2, 300)) if rng.random() < 0.5 else int(rng.integers(2**32))
            wire.append(sensor_frame(start + before - 1 + jump))
            stream = real_after
        elif fault == "reboot":
            stream = list(range(0, 100))
        elif fault == "swap":
            stream = [real_after[1], real_after[0], *real_after[2:]]
        else:
            stream = [real_after[0], real_after[0], *real_after[1:]]
        wire += [sensor_frame(s) for s in stream]
        got = []
        for w in wire:
            link.queue.append(w)
            fresh = [f for f, ok in link._receive(0.0) if ok]
            got.append(fresh[-1].seq if fresh else None)
            link.stats.returned += bool(fresh)
        tail = got[len(wire) - len(stream) :]
        want = [s % 2**32 for s in stream]
        wait = next((i for i, (g, w) in enumerate(zip(tail, want, strict=True)) if g == w), 100)
        if fault == "swap":
            wait = 0 if tail[0] == want[0] else wait
        s = link.stats
        once = s.sensor_frames == s.returned + s.skipped + s.stale + s.late + s.resync_dropped
        o = out[fault]
        o["trials"] += 1
        o["max_frames_to_resync"] = max(o["max_frames_to_resync"], wait)
        o["over_40"] += wait > 40
        o["miscounted"] += (not once) or s.lost != expect_lost
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--link-trials", type=int, default=5_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    load = open("/proc/loadavg").read().split()[:3]
    dec = fuzz_decoder(args.frames, args.seed)
    kinds = ", ".join(f"{k} {v}" for k, v in dec["by_damage"].items())
    print(f"decoder: {dec['frames']} frames ({kinds})")
    print(
        f"  crashes {dec['crashes']}, intact lost {dec['intact_lost']}, damaged accepted "
        f"{dec['damaged_accepted']} ({dec['damaged_accepted_rate']:.2e} of damaged; CRC-16 "
        f"passes about 1.5e-05 of the packets that reach it), rejected {dec['rejected']}, "
        f"CRC-rejected {dec['rejected_by_code'].get('crc', 0)}"
    )
    print(f"  rejected by code: {dec['rejected_by_code']}; {dec['frames_per_s']:.0f} frames/s")
    link = fuzz_link(args.link_trials, args.seed + 1)
    for fault, o in link.items():
        print(
            f"link {fault:9s}: {o['trials']} trials, at most {o['max_frames_to_resync']} frames "
            f"to resync, {o['over_40']} over 40, {o['miscounted']} miscounted"
        )
    print(f"load average {' '.join(load)}")
    result = {
        "decoder": dec,
        "link": link,
        "load_average": load,
        "python": platform.python_version(),
    }
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    ok = (
        dec["crashes"] == 0
        and dec["intact_lost"] == 0
        and all(o["over_40"] == 0 and o["miscounted"] == 0 for o in link.values())
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

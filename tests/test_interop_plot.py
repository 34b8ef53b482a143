"""tusk plot: what a figure holds, and the chatter measures it shows."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation.servo import SERVO_LIMIT_DEG, SERVO_RATE_DPS
from tusk.cli import main
from tusk.controller import ControllerSetup
from tusk.interop.plots import chatter, limits_of, plot_run
from tusk.runs import CONTROLS, TARGETS, TIME, WRENCH, Run, write_run

pytest.importorskip("matplotlib")
RATE_HZ = 100.0


def onboard_like(n: int = 300, *, bang: bool = True, flown=None) -> Run:
    """An onboard log at 100 Hz: the elevator bangs between +-150 deg/s every tick (chatter)
    or moves smoothly; the others follow slow sines; one tick skipped (seq jumps by 2). Its
    sidecar records the controller set-up ``flown`` (default the default) as `tusk onboard`
    does."""
    flown = flown or ControllerSetup()
    seq = np.arange(n, dtype=float)
    seq[150:] += 1  # a skipped frame: that tick's dt is 20 ms
    t = seq / RATE_HZ
    data = {TIME: t, "seq": seq, "compute_s": np.full(n, 3e-4), "latency_s": np.full(n, 6e-4)}
    for i, c in enumerate(CONTROLS):
        data[c] = 10 * np.sin(2 * np.pi * 0.5 * t + i)
    if bang:
        steps = 1.5 * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)  # 150 deg/s * 10 ms
        steps[150] *= 2  # the skipped tick moves two steps
        data["u_el_deg"] = np.concatenate([[0.0], np.cumsum(steps[1:])])
    for c in WRENCH:
        data[c] = np.cos(t)
    for c in TARGETS:
        data[c] = np.zeros(n)
    data["o_V0_mps"] = np.full(n, 10.0)
    meta = {"role": "tracking", "sample_rate_hz": RATE_HZ, "controller": flown.to_dict()}
    return Run(data, meta)


def test_chatter_is_measured_from_the_device_counter():
    stats = chatter(onboard_like(), limits_of(onboard_like()))
    el = stats["u_el_deg"]
    assert el["rate_bound_share"] == pytest.approx(1.0)  # every step at 150 deg/s, incl. the skip
    assert el["flips_per_s"] == pytest.approx(
        298 / 3.0, rel=1e-9
    )  # 299 steps of alternating sign over 3 s
    assert stats["u_la_deg"]["rate_bound_share"] == 0.0 and stats["u_la_deg"]["flips_per_s"] < 2
    smooth = chatter(onboard_like(bang=False), limits_of(onboard_like()))
    assert smooth["u_el_deg"]["rate_bound_share"] == 0.0


def test_limits_come_from_the_caller_then_the_logged_controller_then_the_reference():
    run = onboard_like()
    assert limits_of(run, (-10, 10, 60)).rate_dps.tolist() == [60.0] * 4
    flown = ControllerSetup(lower_deg=(-20, -20, -15, -30), upper_deg=12, rate_dps=60)
    lim = limits_of(onboard_like(flown=flown))
    assert lim.lower_deg.tolist() == [-20, -20, -15, -30] and lim.upper_deg.tolist() == [12] * 4
    assert lim.rate_dps.tolist() == [60.0] * 4 and "onboard log" in lim.source
    # a rate limit of inf is None in the JSON sidecar; a backend not installed here is not read
    fast = onboard_like(flown=flown.replace(rate_dps=float("inf")))
    fast.meta["controller"]["allocation"]["backend"] = "qpsolvers:not-here"
    assert np.isinf(limits_of(fast).rate_dps).all()
    tracked = Run(dict(run.data), {"tracking": {"controller": flown.to_dict()}})
    assert limits_of(tracked).rate_dps.tolist() == [60.0] * 4
    assert "tracking run" in limits_of(tracked).source
    bare = limits_of(Run(dict(run.data), {}))
    assert bare.source == "reference servos (assumed)"
    assert bare.upper_deg.tolist() == [SERVO_LIMIT_DEG] * 4
    assert bare.rate_dps.tolist() == [SERVO_RATE_DPS] * 4


def test_plot_run_draws_every_group_the_run_has(tmp_path):
    info = plot_run(onboard_like(), tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 10_000
    assert info["panels"].count("actuator") == 4 and info["panels"].count("wrench") == 2
    assert "timing" in info["panels"] and info["chatter"]["u_el_deg"]["rate_bound_share"] == 1.0


def test_cli_plot_and_bad_channels(tmp_path, capsys):
    path = write_run(onboard_like(), tmp_path / "log.csv")
    assert main(["plot", str(path), "--channels", "commands"]) == 0
    assert (tmp_path / "log.png").is_file()
    assert "100.0 % of ticks at the rate bound" in capsys.readouterr().out
    assert main(["plot", str(path), "--channels", "Fq_n"]) == 2
    err = capsys.readouterr().err
    assert "column 'Fq_n'" in err and "--channels" in err
    assert main(["plot", str(path), str(path), "--grid", "--out", str(tmp_path / "g.png")]) == 0
    assert (tmp_path / "g.png").is_file()

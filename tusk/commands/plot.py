"""``tusk plot``: draw runs and onboard logs (wrench, commands against limits, flow, timing)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import TuskError
from . import add_common, emit_json

EPILOG = """\
RUN is a run file (an onboard log, a tracking run, an imported log) or a campaign folder (every
run in it). Drawn where the run has the columns: the wrench measured, targeted and predicted;
per actuator the command against its position limits and its rate against the rate limits, with
the ticks at a bound marked, the share of ticks at the rate bound and the reversals per second
(chatter); the flow estimate; the loop's timing; every other column by unit. The limits are
--limits, else the controller set-up the run's sidecar records (tusk onboard's log, tusk
track's run), else the reference servos' (+-25 deg, 150 deg/s).

examples:
  tusk plot onboard/run.csv --out onboard.png
  tusk plot flight/ --out figures/ --channels commands,other
  tusk plot a.csv b.csv --grid --out both.png
"""


def register(commands) -> None:
    p = commands.add("plot", "draw runs and onboard logs as PNG", description=EPILOG)
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="run files or campaigns")
    p.add_argument(
        "--out",
        type=Path,
        metavar="PATH",
        help="the figure (one run, or --grid) or a folder (one PNG per run); default: beside "
        "each run, RUN.png",
    )
    p.add_argument(
        "--channels",
        help="comma list of groups (wrench, commands, flow, timing, other) "
        "and/or columns (default: everything the run has)",
    )
    p.add_argument(
        "--limits",
        metavar="LO,HI,RATE",
        help="position limits [deg] and rate limit [deg/s] to draw (default: the logged "
        "controller set-up's, else the reference servos' +-25 deg, 150 deg/s)",
    )
    p.add_argument("--grid", action="store_true", help="all runs in one figure, side by side")
    add_common(p)
    p.set_defaults(func=run)


def _limits(text: str | None):
    if text is None:
        return None
    try:
        lo, hi, rate = (float(v) for v in text.split(","))
    except ValueError:
        raise TuskError(f"--limits {text!r}: expected LO,HI,RATE, e.g. -25,25,150") from None
    if not lo < hi or rate <= 0:
        raise TuskError(f"--limits {text!r}: need LO < HI and RATE > 0")
    return lo, hi, rate


def _tile(paths: list[Path], out: Path) -> None:
    """Put the figures at ``paths`` side by side into one image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = [plt.imread(p) for p in paths]
    h = max(im.shape[0] for im in images) / 110
    w = sum(im.shape[1] for im in images) / 110
    fig, axes = plt.subplots(1, len(images), figsize=(w, h), squeeze=False)
    for ax, im in zip(axes[0], images, strict=True):
        ax.imshow(im)
        ax.axis("off")
    fig.subplots_adjust(0, 0, 1, 1, 0.01, 0)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    import tempfile

    from ..interop.plots import plot_run
    from ..runs import read_runs

    runs = [r for source in args.runs for r in read_runs(source).runs]
    channels = [c.strip() for c in args.channels.split(",")] if args.channels else None
    limits = _limits(args.limits)
    one_file = args.out is not None and (len(runs) == 1 or args.grid) and args.out.suffix
    drawn = []
    with tempfile.TemporaryDirectory() as tmp:
        for run_ in runs:
            if args.grid:
                path = Path(tmp) / f"{len(drawn)}.png"
            elif one_file:
                path = args.out
            elif args.out is not None:
                path = args.out / f"{run_.name}.png"
            else:
                path = run_.path.with_suffix(".png") if run_.path else Path(f"{run_.name}.png")
            info = plot_run(run_, path, channels=channels, limits=limits)
            drawn.append({"run": run_.name, **info})
            if not args.grid:
                print(f"wrote {path}")
            for col, s in info["chatter"].items():
                print(
                    f"  {run_.name} {col}: {100 * s['rate_bound_share']:.1f} % of ticks at the "
                    f"rate bound, {100 * s['position_bound_share']:.1f} % at a position bound, "
                    f"{s['flips_per_s']:.1f} reversals/s"
                )
        if args.grid:
            out = args.out if one_file else Path("runs.png")
            _tile([Path(d["path"]) for d in drawn], out)
            for d in drawn:
                d["path"] = str(out)
            print(f"wrote {out} ({len(drawn)} runs)")
    emit_json(args, {"figures": drawn})
    return 0

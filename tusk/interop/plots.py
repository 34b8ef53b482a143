"""A figure of one run: what was measured, asked for, predicted and commanded, against time.

Groups, each drawn when the run holds its columns:

- ``wrench``: forces and moments measured (solid), target (dashed), model prediction (dotted);
- ``commands``: per actuator, the commanded deflection (and the applied one) against the
  position limits, and the command's rate against the rate limits, with the ticks at a position
  bound and at a rate bound marked; the panel says what share of ticks sat at a rate bound and
  how often the command reversed direction (flips per second), so servos that bang between rate
  limits (chatter) are seen at a glance;
- ``flow``: the flow estimate (probe airspeeds, angles of attack and sideslip);
- ``timing``: the onboard loop's compute time and latency;
- ``other``: every other column, one panel per unit.

The limits come from the caller, else from the controller set-up the run's sidecar records
(``controller``, which `tusk onboard` writes, or a tracked run's ``tracking.controller``), else
the reference servos' (:mod:`tusk.allocation.servo`: +-25 deg, 150 deg/s), and the title says
which.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..allocation.servo import SERVO_LIMIT_DEG, SERVO_RATE_DPS
from ..errors import MissingOptionalDependency, RunFormatError
from ..io.host.loop import DEVICE_STATE_COLUMNS, LINK_COUNT_COLUMNS
from ..runs import APPLIED, CONTROLS, KNOWN_COLUMNS, TARGETS, TIME, WRENCH, Run
from .units import tusk_unit

GROUPS = ("wrench", "commands", "flow", "timing", "other")
PREDICTED = tuple(f"pred_{c}" for c in WRENCH)
FLOW = ("o_V0_mps", "o_V1_mps", "o_alpha0_deg", "o_alpha1_deg", "o_beta0_deg", "o_beta1_deg")
TIMING = ("compute_s", "latency_s")
_SKIP = {TIME, "seq", "sample_t_s", "device_t_s", "send_t_s", "run_t_s", "run_index"}
_COUNTERS = {
    *DEVICE_STATE_COLUMNS,
    *LINK_COUNT_COLUMNS,
    "obs_valid",
    "alloc_status",
    "alloc_saturated",
    "clock_offset_s",
    "age_s",
}
_BOOKKEEPING = ("true_", "host_", "tunnel_", "alloc_", "pred_", "target_", "applied_", "o_")
_NAMES = ("left flaperon", "right flaperon", "elevator", "rudder")


@dataclass(frozen=True)
class Limits:
    """Position limits [deg] and rate limit [deg/s] per actuator, and where they came from."""

    lower_deg: np.ndarray
    upper_deg: np.ndarray
    rate_dps: np.ndarray
    source: str


def limits_of(run: Run, given=None) -> Limits:
    """The limits to draw: ``given`` (lower, upper, rate), else those of the controller set-up
    the run's sidecar records (:func:`recorded_controller`), else the reference servos'
    (:mod:`tusk.allocation.servo`)."""

    def four(x):
        return np.broadcast_to(np.asarray(x, dtype=float), (4,)).copy()

    if given is not None:
        lo, hi, rate = given
        return Limits(four(lo), four(hi), four(rate), "given")
    recorded = recorded_controller(run)
    if recorded is not None:
        setup, source = recorded
        return Limits(four(setup.lower_deg), four(setup.upper_deg), four(setup.rate_dps), source)
    return Limits(
        four(-SERVO_LIMIT_DEG),
        four(SERVO_LIMIT_DEG),
        four(SERVO_RATE_DPS),
        "reference servos (assumed)",
    )


def recorded_controller(run: Run):
    """(the limits and trim of the controller set-up the run flew, where the sidecar says it),
    or None: ``controller`` of a `tusk onboard` log (the set-up as flown, cut to the device's
    limits; ``controller_file`` names its file) or ``tracking.controller`` of a `tusk track`
    run. Only ``[limits]`` and the trim are read: the backend it named need not be installed
    where the log is drawn. A record that is not a set-up raises ``ConfigError``."""
    from ..controller import ControllerSetup

    m = run.meta
    tracking = m.get("tracking")
    if isinstance(m.get("controller"), dict):
        d, where = m["controller"], "controller set-up of the onboard log"
        if m.get("controller_file"):
            where += f" ({m['controller_file']})"
    elif isinstance(tracking, dict) and isinstance(tracking.get("controller"), dict):
        d, where = tracking["controller"], "controller set-up of the tracking run"
    else:
        return None
    trim = d.get("allocation", {}).get("trim_deg", 0.0)
    part = {"limits": d.get("limits", {}), "allocation": {"trim_deg": trim}}
    return ControllerSetup.from_dict(part, source=where), where


def _tick_dt(run: Run) -> np.ndarray:
    """Time between ticks [s] as the allocator saw it: the device's frame counter over its rate
    in an onboard log (``seq`` and ``sample_rate_hz``), else the differences of ``t_s``."""
    rate = run.meta.get("sample_rate_hz")
    if "seq" in run and rate:
        dt = np.diff(run["seq"]) / float(rate)
    else:
        dt = np.diff(run[TIME])
    good = dt > 0
    return np.where(good, dt, np.median(dt[good]) if good.any() else 1.0)


def chatter(run: Run, limits: Limits) -> dict[str, dict]:
    """Per commanded actuator: share of ticks at a position bound and at a rate bound, and the
    command's direction reversals per second."""
    out = {}
    dt = _tick_dt(run)
    duration = float(run[TIME][-1] - run[TIME][0]) or 1.0
    for i, col in enumerate(CONTROLS):
        if col not in run:
            continue
        u = run[col]
        du = np.diff(u)
        at_pos = (u <= limits.lower_deg[i] + 1e-3) | (u >= limits.upper_deg[i] - 1e-3)
        at_rate = np.abs(du) >= 0.98 * limits.rate_dps[i] * dt
        moving = np.abs(du) > 1e-6
        s = np.sign(du[moving])
        flips = int(np.count_nonzero(s[1:] != s[:-1]))
        out[col] = {
            "position_bound_share": float(at_pos.mean()),
            "rate_bound_share": float(at_rate.mean()) if len(du) else 0.0,
            "flips_per_s": flips / duration,
            "at_position": at_pos,
            "at_rate": np.concatenate([[False], at_rate]),
        }
    return out


def _unit(col: str) -> str:
    """The column's unit for the axis label: tusk's, else its bare suffix (``_us``)."""
    return tusk_unit(col) or (col.rpartition("_")[2] if "_" in col else "")


def _pick(run: Run, channels) -> tuple[list[str], list[str]]:
    """(groups, extra columns) to draw, from ``channels`` (groups or column names) or all."""
    if not channels:
        return list(GROUPS), []
    groups = [c for c in channels if c in GROUPS]
    cols = [c for c in channels if c not in GROUPS]
    for c in cols:
        if c not in run:
            raise RunFormatError(
                run.path,
                "not in the run",
                column=c,
                fix=f"--channels takes groups ({', '.join(GROUPS)}) or columns of the run",
            )
    return groups, cols


def _other_columns(run: Run) -> list[str]:
    """A user's own channels (an imported log's airspeed, rates, accelerations): not the run
    format's known columns (pressures, rig, tunnel), the groups, the counters, nor the tunnel's
    and the loop's bookkeeping (``true_*``, ``host_*``, ``tunnel_*``, ``alloc_*``)."""
    drawn = set(CONTROLS + APPLIED + WRENCH + TARGETS + PREDICTED + FLOW + TIMING)
    skip = drawn | _SKIP | _COUNTERS | set(KNOWN_COLUMNS)
    return [
        c for c in run.columns if c not in skip and "_" in c and not c.startswith(_BOOKKEEPING)
    ]


def _panels(run: Run, groups, cols) -> list[tuple]:
    """[(kind, payload)]: the panels to draw, in order."""
    panels = []
    for g in groups:
        if g == "wrench":
            for axes, unit in ((WRENCH[:3], "N"), (WRENCH[3:], "N m")):
                if any(c in run or f"target_{c}" in run for c in axes):
                    panels.append(("wrench", (axes, unit)))
        elif g == "commands" and any(c in run for c in CONTROLS):
            panels += [("actuator", i) for i, c in enumerate(CONTROLS) if c in run]
        elif g == "flow" and any(c in run for c in FLOW):
            panels += [("lines", ([c for c in FLOW[:2] if c in run], "m/s", "flow estimate"))]
            panels += [("lines", ([c for c in FLOW[2:] if c in run], "deg", "flow angles"))]
        elif g == "timing" and any(c in run for c in TIMING):
            panels.append(("timing", [c for c in TIMING if c in run]))
        elif g == "other":
            cols = cols + _other_columns(run)
    by_unit: dict[str, list[str]] = {}
    for c in dict.fromkeys(cols):
        by_unit.setdefault(_unit(c), []).append(c)
    panels += [("lines", (cs, unit, "")) for unit, cs in by_unit.items()]
    return [p for p in panels if p[0] != "lines" or p[1][0]]


def _draw_wrench(ax, run, t, axes, unit) -> None:
    for k, c in enumerate(axes):
        color = f"C{k}"
        if c in run:
            ax.plot(t, run[c], color=color, lw=1.0, label=f"{c[:2]} measured")
        if f"target_{c}" in run:
            ax.plot(t, run[f"target_{c}"], color=color, ls="--", lw=1.0, label=f"{c[:2]} target")
        if f"pred_{c}" in run:
            ax.plot(t, run[f"pred_{c}"], color=color, ls=":", lw=1.2, label=f"{c[:2]} predicted")
    ax.set_ylabel(f"[{unit}]")
    ax.set_title("forces" if unit == "N" else "moments", loc="left", fontsize=9)


def _draw_actuator(axes, run, t, i, limits: Limits, stats) -> None:
    ax, ax_rate = axes
    col = CONTROLS[i]
    u = run[col]
    ax.plot(t, u, color="C0", lw=0.9, label="commanded")
    if APPLIED[i] in run:
        ax.plot(t, run[APPLIED[i]], color="C2", lw=0.8, alpha=0.8, label="applied")
    for y in (limits.lower_deg[i], limits.upper_deg[i]):
        ax.axhline(y, color="k", ls="--", lw=0.8)
    s = stats[col]
    if s["at_position"].any():
        ax.plot(
            t[s["at_position"]],
            u[s["at_position"]],
            "v",
            color="C3",
            ms=3,
            label="at a position bound",
        )
    ax.set_ylabel(f"{col} [deg]")
    ax.set_title(
        f"{_NAMES[i]}: limits {limits.lower_deg[i]:g} / {limits.upper_deg[i]:g} deg",
        loc="left",
        fontsize=9,
    )
    rate = np.concatenate([[np.nan], np.diff(u) / _tick_dt(run)])
    r = limits.rate_dps[i]
    ax_rate.plot(t, rate, color="C0", lw=0.6, label="command rate")
    if np.isfinite(r):
        for y in (-r, r):
            ax_rate.axhline(y, color="k", ls="--", lw=0.8)
        ax_rate.set_ylim(-1.6 * r, 1.6 * r)  # a jump after a hold would dwarf the bounds
    if s["at_rate"].any():
        shown = np.clip(rate[s["at_rate"]], -1.5 * r, 1.5 * r)
        ax_rate.plot(t[s["at_rate"]], shown, ".", color="C1", ms=3, label="at the rate bound")
    ax_rate.set_ylabel("[deg/s]")
    ax_rate.set_title(
        f"rate: {100 * s['rate_bound_share']:.0f} % of ticks at +-{r:g} deg/s, "
        f"{s['flips_per_s']:.1f} reversals/s",
        loc="left",
        fontsize=9,
    )


def _draw_lines(ax, run, t, cols, unit, title) -> None:
    for c in cols:
        ax.plot(t, run[c], lw=0.9, label=c)
    ax.set_ylabel(f"[{unit}]" if unit else "")
    if title:
        ax.set_title(title, loc="left", fontsize=9)


def _draw_timing(ax, run, t, cols) -> None:
    for c in cols:
        ax.plot(t, 1e3 * run[c], lw=0.7, label=c.replace("_s", " [ms]"))
    if "missed" in run and (run["missed"] > 0).any():
        m = run["missed"] > 0
        ax.plot(t[m], np.zeros(m.sum()), "x", color="C3", ms=4, label="missed deadline")
    ax.set_ylabel("[ms]")
    ax.set_title("loop timing", loc="left", fontsize=9)


def plot_run(run: Run, path: str | Path, *, channels=None, limits=None, title=None) -> dict:
    """Draw ``run`` to ``path`` (PNG, PDF or SVG by its suffix). Returns what was drawn:
    ``{"path", "panels", "limits", "chatter"}`` (chatter per actuator, without the masks)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise MissingOptionalDependency("matplotlib", "plots", "tusk plot") from exc
    path = Path(path)
    groups, cols = _pick(run, channels)
    panels = _panels(run, groups, cols)
    if not panels:
        raise RunFormatError(run.path, "nothing to plot", fix="choose --channels the run has")
    lim = limits_of(run, limits)
    stats = chatter(run, lim)
    t = run[TIME]
    fig = plt.figure(figsize=(12, 2.1 * len(panels) + 0.6))
    grid = fig.add_gridspec(len(panels), 2, width_ratios=(3, 2))
    first = None
    first_actuator = next((p for k, p in panels if k == "actuator"), None)
    for row, (kind, payload) in enumerate(panels):
        if kind == "actuator":
            axes = (
                fig.add_subplot(grid[row, 0], sharex=first),
                fig.add_subplot(grid[row, 1], sharex=first),
            )
            _draw_actuator(axes, run, t, payload, lim, stats)
        else:
            axes = (fig.add_subplot(grid[row, :], sharex=first),)
            draw = {"wrench": _draw_wrench, "lines": _draw_lines, "timing": _draw_timing}[kind]
            draw(axes[0], run, t, *(payload if isinstance(payload, tuple) else (payload,)))
        first = first or axes[0]
        legend = kind != "actuator" or payload == first_actuator  # the same entries in each
        for ax in axes:
            ax.grid(alpha=0.3)
            if legend:
                ax.legend(fontsize=7, loc="best", ncol=3, framealpha=0.6)
        if row == len(panels) - 1:
            for ax in axes:
                ax.set_xlabel("t [s]")
    head = title or f"run {run.name}" + (f" ({run.role})" if run.role else "")
    if any(k == "actuator" for k, _ in panels):
        head += f"\nactuator limits: {lim.source}"
    fig.suptitle(head)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    summary = {
        c: {k: v for k, v in s.items() if not k.startswith("at_")} for c, s in stats.items()
    }
    return {
        "path": str(path),
        "panels": [k for k, _ in panels],
        "limits": {
            "source": lim.source,
            "lower_deg": lim.lower_deg.tolist(),
            "upper_deg": lim.upper_deg.tolist(),
            "rate_dps": lim.rate_dps.tolist(),
        },
        "chatter": summary,
    }

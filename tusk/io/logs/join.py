"""Join an onboard log with the served tunnel's log, and the closed-loop tracking error.

The wire carries no balance (a Teensy does not read it), so the wrench the airframe actually
felt is only in the log of ``tusk tunnel serve --log`` (the emulator's log, one row per device
sample with its ``seq``). :func:`join_balance` matches the onboard log's rows to it by ``seq``
and writes one tracking run in the run format, sample by sample:

- ``t_s``: run time on the device's sample schedule (``run_t_s``); the host's arrival time is
  ``host_t_s``;
- ``u_*_deg``: the command the servos were told over that sample (the tunnel's input), so the
  run reads like any tunnel run (``tusk evaluate`` predicts with it); the command the host
  computed from that frame is ``host_u_*_deg`` (it acts from the next sample on);
- ``Fx_n .. Tz_nm``: the balance; ``true_*``, ``rig_*``, ``gust_*``, ``tunnel_speed_mps``:
  the tunnel's truth and set-up; the density the host used stays ``air_density_kgm3``, the
  tunnel's own is ``tunnel_air_density_kgm3``;
- everything else of the onboard log (pressures as the host received them, target, predicted
  wrench, loop timing, status) as it was.

Rows are those of one run (``run_index``): the frames the host received from the run's first
live sample on. :func:`tracking_metrics` gives the tracking RMSE (target vs balance) and the
RMSSD of the commands.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import RunFormatError
from ...runs import (
    APPLIED,
    CONTROLS,
    DENSITY,
    PROBE_PORTS,
    TAPS,
    TARGETS,
    TIME,
    TUNNEL_SPEED,
    WRENCH,
    Run,
    run_from_arrays,
)

HOST_CONTROLS = tuple(f"host_{c}" for c in CONTROLS)
# the frame carries these already (as float32); the tunnel's copies are left out
_ON_THE_WIRE = {"seq", TIME, *PROBE_PORTS, *TAPS, *APPLIED}


def run_rows(onboard: Run, run_index: int | None = None) -> np.ndarray:
    """Indices of the onboard log's rows in run ``run_index`` (default: the last run)."""
    onboard.require(["seq", "run_t_s", "run_index"], "joining with the tunnel log")
    started = onboard["run_t_s"] > 0
    if not started.any():
        raise RunFormatError(
            onboard.path,
            "no run started in this onboard log (the device never went live)",
            fix="arm the device: run tusk onboard longer",
        )
    index = onboard["run_index"]
    r = index[started].max() if run_index is None else float(run_index)
    rows = np.flatnonzero(started & (index == r))
    if not len(rows):
        raise RunFormatError(
            onboard.path,
            f"no rows of run {run_index}",
            fix=f"runs present: {sorted(set(index[started].astype(int)))}",
        )
    return rows


def join_balance(onboard: Run, tunnel: Run, *, run_index: int | None = None) -> Run:
    """One tracking run from an onboard log and the served tunnel's log (see the module doc).

    Onboard rows whose ``seq`` the tunnel log does not (yet) hold are left out; how many is in
    ``meta["join"]``.

    Raises
    ------
    RunFormatError
        A log lacks ``seq`` or the balance, no run started, or no row matched (logs of
        different sessions).
    """
    rows = run_rows(onboard, run_index)
    tunnel.require(["seq", *CONTROLS, *WRENCH], "joining with the onboard log")
    seq = onboard["seq"][rows]
    order = np.argsort(tunnel["seq"], kind="stable")
    pos = np.searchsorted(tunnel["seq"], seq, sorter=order)
    pos = np.minimum(pos, len(order) - 1)
    hit = tunnel["seq"][order[pos]] == seq
    if not hit.any():
        raise RunFormatError(
            tunnel.path,
            f"no sample matches the onboard log's seq {int(seq[0])}..{int(seq[-1])}",
            fix="join the logs of the same `tusk tunnel serve` session",
        )
    rows, t_rows = rows[hit], order[pos[hit]]
    data = {TIME: onboard["run_t_s"][rows], "host_t_s": onboard[TIME][rows]}
    for name, values in onboard.data.items():
        if name in (TIME, "run_t_s"):
            continue
        data[HOST_CONTROLS[CONTROLS.index(name)] if name in CONTROLS else name] = values[rows]
    for name, values in tunnel.data.items():
        if name in _ON_THE_WIRE:
            continue
        key = name if name in CONTROLS else (f"tunnel_{name}" if name in data else name)
        data[key] = values[t_rows]
    speed = tunnel.meta.get(TUNNEL_SPEED)
    if speed is None and TUNNEL_SPEED in tunnel:
        speed = float(np.median(tunnel[TUNNEL_SPEED][t_rows]))
    meta = {
        **{k: v for k, v in onboard.meta.items() if k != "loop_stats"},
        "role": "tracking",
        "description": "onboard log joined with the tunnel's balance",
        "join": {
            "onboard": str(onboard.path),
            "tunnel": str(tunnel.path),
            "rows": int(len(rows)),
            "unmatched": int((~hit).sum()),
            "run_index": int(onboard["run_index"][rows[0]]),
        },
    }
    if speed is not None:
        meta[TUNNEL_SPEED] = float(speed)
    if DENSITY in onboard.meta:
        meta.pop(DENSITY)  # the column holds it
    return run_from_arrays(data, meta)


def tracking_metrics(run: Run) -> dict:
    """Tracking error and command smoothness of a tracking run with a balance.

    ``rmse``: the paper's aggregate over the 6-D wrench (target vs balance) [N, N m mixed];
    ``rmse_per_channel`` in WRENCH order; ``rmssd_per_input``: root mean square of successive
    differences of each command ``u_*_deg`` [deg] and ``rmssd`` their mean.
    """
    run.require([*TARGETS, *WRENCH, *CONTROLS], "tracking metrics")
    e = run.matrix(WRENCH) - run.matrix(TARGETS)
    du = np.diff(run.matrix(CONTROLS), axis=0)
    rmssd = np.sqrt(np.mean(du**2, axis=0)) if len(du) else np.zeros(len(CONTROLS))
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "rmse_per_channel": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "rmssd_per_input": rmssd.tolist(),
        "rmssd": float(np.mean(rmssd)),
        "n_samples": int(len(e)),
    }


def newest_log(path: str | Path, pattern: str = "tunnel_*.csv") -> Path:
    """``path`` itself, or the newest file matching ``pattern`` in the folder ``path``."""
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob(pattern), key=lambda p: p.stat().st_mtime)
        if not found:
            raise RunFormatError(
                path,
                f"no {pattern} in this folder",
                fix="give the tunnel log file (tusk tunnel serve --log DIR)",
            )
        return found[-1]
    if not path.is_file():
        raise RunFormatError(path, "tunnel log not found")
    return path


def next_log_path(folder: str | Path, prefix: str) -> Path:
    """``folder/<prefix>_NNN.csv`` with the next free NNN (000, 001, ...)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    used = [p.stem[len(prefix) + 1 :] for p in folder.glob(f"{prefix}_*.csv")]
    numbers = [int(u) for u in used if u.isdigit()]
    return folder / f"{prefix}_{max(numbers, default=-1) + 1:03d}.csv"


def write_tracked(joined: Run, log_path: str | Path) -> Path:
    """Write ``joined`` beside its onboard log as ``<stem>_tracked.csv`` and list every such
    run of the folder in its ``campaign.json`` (role ``tracking``), so the folder is a campaign
    that ``tusk evaluate --role tracking`` reads."""
    import json

    from ...runs import CAMPAIGN_FILE, CONVENTIONS, sidecar_path, write_json, write_run

    log_path = Path(log_path)
    out = write_run(joined, log_path.with_name(f"{log_path.stem}_tracked.csv"))
    entries = []
    for path in sorted(log_path.parent.glob("*_tracked.csv")):
        side = sidecar_path(path)
        meta = json.loads(side.read_text()) if side.is_file() else {}
        entry = {"file": path.name, "role": "tracking"}
        if TUNNEL_SPEED in meta:
            entry[TUNNEL_SPEED] = meta[TUNNEL_SPEED]
        entries.append(entry)
    write_json(
        log_path.parent / CAMPAIGN_FILE,
        {"name": log_path.parent.name, "conventions": CONVENTIONS, "runs": entries},
    )
    return out

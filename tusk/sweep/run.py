"""Run a sweep: the data of each tunnel config once, every cell not yet done as a task, then
the table over seeds and the figures.

Layout of the output folder::

    cells/KEY.json        one finished cell: its axes, inputs and numbers (the results cache)
    models/KEY.safetensors  its model (with the calibration)
    data/KEY/calibration.safetensors  the probe calibration of one tunnel config
    sweep.json  sweep.csv  sweep_AXIS.png

A cell's file is written (atomically) as soon as the cell is done, by the process that runs the
sweep; a sweep that is stopped keeps every finished cell, and a rerun computes only the others.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from ..progress import Progress, stage
from ..runs import write_json
from .cells import run_cell
from .spec import AXES, Cell, SweepSpec, cell_key, digest
from .table import group_rows, write_csv


def _atomic_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _prepare(spec: SweepSpec, tunnel: str, out: Path, executor, quiet: bool):
    """Campaign (in parallel on the executor), calibration (cached on disk), arrays, set-ups."""
    from ..calibration import calibrate_campaign, load_calibration
    from ..learning import campaign_arrays
    from ..tracking import campaign_setups
    from ..tunnel import simulate_campaign

    folder = out / "data" / digest(spec.data_inputs(tunnel))
    campaign = simulate_campaign(
        spec.campaign,
        seed=spec.campaign_seed,
        config=tunnel,
        quick=spec.quick,
        quiet=quiet,
        executor=executor,
    )
    cal_path = folder / "calibration.safetensors"
    if not cal_path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        calibrate_campaign(campaign, seed=0, quiet=quiet).save(cal_path)
    calibration = load_calibration(cal_path)  # as a rerun reads it (the file keeps float32)
    train, val = (
        campaign_arrays(campaign, calibration, role=role, taps=True, purpose="tusk sweep")
        for role in ("training", "validation")
    )
    setups = campaign_setups(campaign) if spec.track else None  # each cell targets its own
    cal_arrays, cal_header = calibration.to_arrays()
    return train, val, cal_arrays, cal_header, setups


def _task(spec: SweepSpec, cell: Cell, data) -> tuple:
    train, val, cal_arrays, cal_header, setups = data
    track = {"controller": cell.controller, "track_s": spec.track_s} if spec.track else None
    return (
        cell.model,
        spec.training[cell.training].to_dict(),
        cell.seed,
        train,
        val,
        cal_arrays,
        cal_header,
        setups,
        track,
    )


def _record(spec: SweepSpec, cell: Cell, key: str, result: dict, out: Path) -> dict:
    _atomic_bytes(out / "models" / f"{key}.safetensors", result.pop("model_bytes"))
    record = {
        "key": key,
        "axes": {a: getattr(cell, a) for a in AXES},
        "inputs": spec.cell_inputs(cell),
        **result,
    }
    write_json(out / "cells" / f"{key}.json", record)
    return record


def run_sweep(spec: SweepSpec, out, *, executor=None, workers: int = 1, quiet: bool = False):
    """Run the cells of ``spec`` not yet in ``out/cells``; write the table and figures.

    Returns the content of ``sweep.json``: ``cells`` (every cell's record), ``groups`` (mean,
    std and values over seeds per combination of the other axes), ``swept`` axes, ``computed``
    and ``reused`` counts, ``executor`` and ``wall_time_s``.
    """
    import json

    from ..executor import using

    start = time.perf_counter()
    out = Path(out)
    keys = {cell: cell_key(spec, cell) for cell in spec.cells}
    todo = [c for c in spec.cells if not (out / "cells" / f"{keys[c]}.json").is_file()]
    stage(
        f"sweep: {len(spec.cells)} cells, {len(spec.cells) - len(todo)} already done",
        quiet=quiet,
    )
    with using(executor, workers) as pool:
        cells, tasks = [], []
        for tunnel in dict.fromkeys(c.tunnel for c in todo):
            stage(f"sweep: data of tunnel config {tunnel}", quiet=quiet)
            data = _prepare(spec, tunnel, out, pool, quiet)
            for cell in (c for c in todo if c.tunnel == tunnel):
                cells.append(cell)
                tasks.append(_task(spec, cell, data))
        with Progress(len(tasks), "sweep cells", quiet=quiet) as bar:
            for i, result in pool.as_completed(run_cell, tasks):
                _record(spec, cells[i], keys[cells[i]], result, out)
                bar.update(1, cells[i].label(spec.swept))
        where = pool.describe()
    records = [
        json.loads((out / "cells" / f"{keys[c]}.json").read_text(encoding="utf-8"))
        for c in spec.cells
    ]
    result = {
        "spec": str(spec.path),
        "swept": spec.swept,
        "cells": records,
        "groups": group_rows(records),
        "computed": len(todo),
        "reused": len(spec.cells) - len(todo),
        "executor": where,
        "wall_time_s": time.perf_counter() - start,
    }
    write_json(out / "sweep.json", result)
    write_csv(result["groups"], out / "sweep.csv")
    from .figures import plot_axes

    result["figures"] = [p.name for p in plot_axes(result, out)]
    write_json(out / "sweep.json", result)
    return result

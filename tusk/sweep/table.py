"""The sweep's table: cells grouped by every axis but the seed, mean and spread over seeds."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .spec import AXES

GROUP_AXES = tuple(a for a in AXES if a != "seed")


def _axis_text(value) -> str:
    """A controller or tunnel file shows as its file name; None as none."""
    if value is None:
        return "none"
    text = str(value)
    return Path(text).name if "/" in text else text


def group_rows(records: list[dict]) -> list[dict]:
    """One row per combination of the non-seed axes, in first-seen order: ``n_seeds``,
    ``seeds`` and, per number, ``mean``, ``std`` (population) and ``values`` over seeds."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault(tuple(r["axes"][a] for a in GROUP_AXES), []).append(r)
    rows = []
    for combo, members in groups.items():
        names = [
            k
            for k in members[0]["numbers"]
            if all(m["numbers"].get(k) is not None for m in members)
        ]
        stats = {}
        for k in names:
            v = np.array([m["numbers"][k] for m in members], dtype=float)
            stats[k] = {"mean": float(v.mean()), "std": float(v.std()), "values": v.tolist()}
        times = np.array([m["train_time_s"] for m in members], dtype=float)
        rows.append(
            {
                **{a: _axis_text(v) for a, v in zip(GROUP_AXES, combo, strict=True)},
                "n_seeds": len(members),
                "seeds": [m["axes"]["seed"] for m in members],
                "numbers": stats,
                "train_time_s": {"mean": float(times.mean()), "std": float(times.std())},
            }
        )
    return rows


def write_csv(rows: list[dict], path) -> Path:
    """``sweep.csv``: the axes, ``n_seeds``, then ``NAME_mean`` and ``NAME_std`` per number."""
    path = Path(path)
    names = list(dict.fromkeys(k for r in rows for k in r["numbers"]))
    header = [*GROUP_AXES, "n_seeds", *(f"{k}_{s}" for k in names for s in ("mean", "std"))]
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            cells = [r[a] for a in GROUP_AXES] + [r["n_seeds"]]
            for k in names:
                s = r["numbers"].get(k)
                cells += ["", ""] if s is None else [repr(s["mean"]), repr(s["std"])]
            w.writerow(cells)
    return path

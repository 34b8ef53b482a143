"""Import a user's logs into the run format: read the channels a map names, convert their units,
put them on one clock, validate, write a campaign.

The run's ``t_s`` starts at 0 at the first tick of the clock; the sidecar keeps where the run came
from and how (``import``: the source file and format, the clock, and per channel its source, its
original rate, span and largest gap, and the resampling method), so the provenance travels with
the data.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ImportMapError, RunFormatError, SourceError
from ..runs import TIME, Campaign, Run, validate_run, write_campaign
from .mapping import ImportMap
from .resample import ChannelReport, Series, overlap, report, sample, uniform_clock
from .sources import LogImportWarning, Stream, detect_format, open_source


@dataclass
class ImportResult:
    """One imported run and how it was made.

    Attributes
    ----------
    run : the run (``t_s`` from 0).
    channels : per mapped channel: source, original rate, span, largest gap in the run's span.
    clock : ``kind`` (``"uniform"`` or ``"channel"``), ``rate_hz``, ``samples``, and
        ``start_s`` / ``end_s`` on the source's clock.
    source : the file and its format.
    """

    run: Run
    channels: list[ChannelReport]
    clock: dict
    source: dict

    def as_dict(self) -> dict:
        return {
            "run": self.run.name,
            "source": self.source,
            "clock": self.clock,
            "channels": [c.as_dict() for c in self.channels],
        }


def inspect(
    path: str | Path, fmt: str | None = None, imap: ImportMap | None = None
) -> list[Stream]:
    """What ``path`` holds: its columns, or its topics with fields, rates and durations (a
    table's rates on the time column of ``imap`` when given)."""
    return open_source(path, fmt or (imap.format if imap else None)).streams(imap)


def _clock(imap: ImportMap, series: dict[str, Series], start: float, end: float, path):
    if imap.rate_hz is not None:
        return uniform_clock(start, end, imap.rate_hz), {
            "kind": "uniform",
            "rate_hz": imap.rate_hz,
        }
    if imap.clock is not None:
        t = series[imap.clock].t_s
        t = t[(t >= start) & (t <= end)]
        return t, {"kind": "channel", "channel": imap.clock}
    times = [s.t_s for s in series.values()]
    if all(len(t) == len(times[0]) and np.array_equal(t, times[0]) for t in times[1:]):
        return times[0], {"kind": "channel", "channel": next(iter(series))}
    raise ImportMapError(
        imap.path,
        "resample",
        f"the channels of {path} have different sample times, and the map gives no clock",
        fix='set [resample] rate_hz = ... (a uniform clock) or clock = "<column>"',
    )


def import_log(
    path: str | Path, imap: ImportMap, *, name: str | None = None, meta: dict | None = None
) -> ImportResult:
    """Read ``path`` with ``imap`` into one validated run (not written)."""
    path = Path(path)
    fmt = imap.format or detect_format(path)
    sourced = [c for c in imap.channels if c.value is None]
    if not sourced:
        raise ImportMapError(imap.path, "columns", "every column is a constant; map a channel")
    raw = open_source(path, fmt).read(sourced, imap)
    sources = {c.name: c.source for c in sourced}
    start, end = overlap(path, raw, sources)
    t, clock = _clock(imap, raw, start, end, path)
    if len(t) < 2:
        raise SourceError(path, f"the channels overlap for {end - start:.3g} s only, too short")
    # a uniform clock's times exactly k / rate (t - t[0] would carry the rounding of t)
    t_run = np.arange(len(t)) / imap.rate_hz if clock["kind"] == "uniform" else t - t[0]
    reports, data = [], {TIME: t_run}
    for ch in sourced:
        s = raw[ch.name]
        rep = report(ch.name, ch.source, s, ch.method, span=(start, end))
        if imap.max_gap_s is not None and rep.largest_gap_s > imap.max_gap_s:
            raise SourceError(
                path,
                f"a gap of {rep.largest_gap_s:.3g} s at {rep.gap_at_s:.6g} s, larger than "
                f"[resample] max_gap_s = {imap.max_gap_s:g}",
                where=f"{ch.source} (for '{ch.name}')",
                fix="import a span without the gap, or raise max_gap_s if the hold is fine",
            )
        reports.append(rep)
        data[ch.name] = ch.convert(sample(s, t, ch.method))
    for ch in imap.channels:
        if ch.value is not None:
            data[ch.name] = np.full(len(t), ch.convert(np.array(ch.value)))
    clock.update(samples=len(t), start_s=float(t[0]), end_s=float(t[-1]))
    source = {"file": str(path), "format": fmt}
    run_meta = {
        **imap.meta_for(path.stem),
        **(meta or {}),
        "name": name or path.stem,
        "import": {
            "source": source,
            "map": str(imap.path) if imap.path else None,
            "clock": clock,
            "channels": {r.name: r.as_dict() for r in reports},
        },
    }
    run = Run({k: np.asarray(v, dtype=float) for k, v in data.items()}, run_meta, None)
    try:
        validate_run(run)
    except RunFormatError as exc:
        raise ImportMapError(
            imap.path,
            f"columns.{exc.column}" if exc.column else "columns",
            f"the run imported from {path} breaks the run format: {exc.problem}",
            fix=exc.fix or "map the missing columns, or drop the role from [run]",
        ) from exc
    _warn_sparse(reports, clock, t)
    return ImportResult(run, reports, clock, source)


def _warn_sparse(reports: list[ChannelReport], clock: dict, t: np.ndarray) -> None:
    step = float(np.median(np.diff(t)))
    for r in reports:
        if r.largest_gap_s > 10 * max(step, 1.0 / r.rate_hz if r.rate_hz > 0 else 0.0):
            warnings.warn(
                f"'{r.name}' ({r.source}) has a gap of {r.largest_gap_s:.3g} s at "
                f"{r.gap_at_s:.6g} s; its values there are {r.method}-resampled across it",
                LogImportWarning,
                stacklevel=3,
            )


def import_logs(
    paths: Sequence[str | Path], imap: ImportMap, out: str | Path, *, meta: dict | None = None
) -> list[ImportResult]:
    """Import every file of ``paths`` with ``imap`` and write them as a campaign folder ``out``."""
    paths = [Path(p) for p in paths]
    stems = [p.stem for p in paths]
    if len(set(stems)) != len(stems):
        dup = next(s for s in stems if stems.count(s) > 1)
        raise SourceError(
            None, f"two files share the name '{dup}'; run names come from file names"
        )
    results = [import_log(p, imap, meta=meta) for p in paths]
    out = Path(out)
    write_campaign(Campaign(out.name, [r.run for r in results]), out)
    return results

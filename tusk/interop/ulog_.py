"""PX4 ULog flight logs, read with pyulog (the PX4 project's own parser).

A ULog holds uORB topics, each logged at its own rate, some in several instances (``multi_id``:
two airspeed sensors, the main and the auxiliary actuator outputs). A channel is ``topic`` +
``field`` (as pyulog names them: ``true_airspeed_m_s``, ``xyz[0]``, ``output[4]``) + ``instance``
(default 0). Times are the topic's ``timestamp`` field (microseconds since boot), on the log's
clock from its start [s]. PX4 logs SI units: m/s, Pa, rad, rad/s, rad/s^2, m/s^2, kg/m^3, degC;
actuator outputs are PWM pulse widths in microseconds (or normalized values on newer mixers).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import SourceError, require
from .mapping import Channel, ImportMap
from .resample import Series, clean
from .sources import LogImportWarning, Stream, missing, stream_of


def _label(name: str, instance: int) -> str:
    return name if instance == 0 else f"{name}[{instance}]"


class ULogSource:
    """A PX4 ULog file."""

    def __init__(self, path: Path, fmt: str = "ulog") -> None:
        self.path = path

    def _load(self, topics: Sequence[str] | None = None):
        pyulog = require("pyulog", "interop", "reading PX4 ULog files")
        try:
            ulog = pyulog.ULog(str(self.path), list(topics) if topics else None)
        except Exception as exc:  # pyulog raises bare Exception / struct errors on bad files
            raise SourceError(
                self.path,
                f"not a readable ULog file ({type(exc).__name__}: {exc})",
                fix="is it a complete .ulg from the vehicle's SD card?",
            ) from exc
        if not ulog.data_list and topics is None:
            raise SourceError(
                self.path,
                "the ULog holds no logged topics",
                fix="is it complete? a log cut off in its header or definitions holds no data",
            )
        if ulog.file_corruption:
            warnings.warn(
                f"{self.path}: pyulog found corrupt data in the log and skipped it; "
                "what it could read is imported",
                LogImportWarning,
                stacklevel=3,
            )
        return ulog

    def streams(self, imap: ImportMap | None = None) -> list[Stream]:
        ulog = self._load()
        t0 = ulog.start_timestamp
        out = []
        for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
            fields = [k for k in d.data if k != "timestamp"]
            t_s = (d.data["timestamp"].astype(np.int64) - t0) * 1e-6
            out.append(stream_of(_label(d.name, d.multi_id), "ulog", fields, t_s))
        return out

    def read(self, channels: Sequence[Channel], imap: ImportMap) -> dict[str, Series]:
        for ch in channels:
            if ch.topic is None:
                raise SourceError(
                    self.path,
                    f"'{ch.name}' names a table column, but a ULog has topics",
                    where=f"columns.{ch.name}",
                    fix=f'write {ch.name} = {{ topic = "...", field = "..." }}',
                )
        ulog = self._load(sorted({c.topic for c in channels}))
        t0 = ulog.start_timestamp
        data = {(d.name, d.multi_id): d.data for d in ulog.data_list}
        out = {}
        for ch in channels:
            key = (ch.topic, ch.instance)
            if key not in data:
                have = [_label(*k) for k in sorted(data)] or ["(none of the mapped topics)"]
                name = _label(ch.topic, ch.instance)
                if all(k[0] != ch.topic for k in data):
                    have = sorted({d.name for d in self._load().data_list})
                raise missing(self.path, "topic", name, ch, have)
            fields = data[key]
            if ch.field not in fields:
                raise missing(
                    self.path,
                    f"field of {_label(*key)}",
                    ch.field,
                    ch,
                    [k for k in fields if k != "timestamp"],
                )
            t_s = (fields["timestamp"].astype(np.int64) - t0) * 1e-6
            out[ch.name] = clean(t_s, fields[ch.field])
        return out

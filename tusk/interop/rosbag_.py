"""ROS 1 bags, ROS 2 bags (sqlite3 or MCAP) and bare MCAP files, read and written with rosbags.

Reading: one :class:`rosbags.highlevel.AnyReader` over the file (a ``.bag``, a ROS 2 bag folder,
a ``.db3`` or an ``.mcap``); message types come from the definitions the bag carries, else from
rosbags' ROS 1 Noetic or latest ROS 2 typestore. A channel is ``topic`` + ``field``: a dotted path
into the message with indices, ``wrench.force.z`` or ``data[3]``. Its time is the message's
``header.stamp`` where it has one (``[source] stamp = "header"``, the default) or the time the
recorder received it (``"receive"``); both on the bag's clock from its first message [s],
computed in integer nanoseconds so that nothing is lost to float rounding of epoch times.

Writing (:func:`write_bag`): a tusk run as a lab's ROS system would record it, so that the
importer can be tested on bags nobody hand-edited and a user can see what a map for a bag looks
like (examples/maps/tusk_bag.toml is the map of this layout). The layout is :data:`BAG_LAYOUT`:
each topic at its own decimation of the run's rate, the wrench in ROS's FLU body frame (y left,
z up), the servo commands in radians.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SourceError, TuskError, require
from ..runs import CONTROLS, DENSITY, PROBE_PORTS, TAPS, TARGETS, TIME, WRENCH, Run
from .mapping import Channel, ImportMap
from .resample import Series, clean
from .sources import Stream, missing, stream_of

_EXTRA = "interop"
_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_MAX_LISTED = 16  # array fields listed element by element up to this length


def _rosbags(purpose: str):
    require("rosbags", _EXTRA, purpose)
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    return AnyReader, Stores, get_typestore


def parse_field(path: str) -> list[str | int]:
    """``"wrench.force.z"`` -> ['wrench', 'force', 'z']; ``"data[3]"`` -> ['data', 3]."""
    out: list[str | int] = []
    for part in path.split("."):
        m = _INDEX.match(part)
        if m is None:
            raise ConfigError(
                "field", f"bad field path {path!r} at {part!r}; write fields as a.b.c or a.b[3]"
            )
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def get_field(msg, tokens: Sequence[str | int]):
    """The value at ``tokens`` in a deserialized message (AttributeError/IndexError if none)."""
    x = msg
    for tok in tokens:
        x = x[tok] if isinstance(tok, int) else getattr(x, tok)
    return x


def numeric_fields(msg, prefix: str = "") -> list[str]:
    """Field paths of the numbers in a message (arrays element by element, up to 16)."""
    if isinstance(msg, (bool, int, float, np.integer, np.floating)):
        return [prefix]
    if isinstance(msg, np.ndarray):
        if msg.dtype.kind not in "biuf":
            return []
        n = min(len(msg), _MAX_LISTED)
        more = [f"{prefix}[{n}..{len(msg) - 1}]"] if len(msg) > n else []
        return [f"{prefix}[{i}]" for i in range(n)] + more
    if dataclasses.is_dataclass(msg):
        out = []
        for f in dataclasses.fields(msg):
            out += numeric_fields(getattr(msg, f.name), f"{prefix}.{f.name}" if prefix else f.name)
        return out
    if isinstance(msg, (list, tuple)):
        out = []
        for i, item in enumerate(msg[:_MAX_LISTED]):
            out += numeric_fields(item, f"{prefix}[{i}]")
        return out
    return []


def _stamp_ns(msg) -> int | None:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return None
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class BagSource:
    """A ROS 1 bag, ROS 2 bag or MCAP file, read with rosbags."""

    def __init__(self, path: Path, fmt: str) -> None:
        self.path = path
        self.fmt = fmt

    def _reader(self):
        AnyReader, Stores, get_typestore = _rosbags("reading ROS bags and MCAP")
        default = Stores.ROS1_NOETIC if self.fmt == "ros1" else Stores.LATEST
        try:
            return AnyReader([self.path], default_typestore=get_typestore(default))
        except Exception as exc:  # rosbags' own reader errors, or a file that is not a bag
            raise self._corrupt(exc) from exc

    def _corrupt(self, exc: Exception) -> SourceError:
        return SourceError(
            self.path,
            f"not a readable {self.fmt} bag ({type(exc).__name__}: {exc})",
            fix="is it complete? a bag cut off while recording needs `ros2 bag reindex` "
            "or `rosbag reindex` first",
        )

    @contextmanager
    def _opened(self):
        """The open reader; any failure of rosbags' while reading is the file's (corrupt or cut
        off), closed on the way out."""
        reader = self._reader()
        try:
            reader.open()
        except Exception as exc:
            raise self._corrupt(exc) from exc
        try:
            yield reader
        except TuskError:
            raise
        except Exception as exc:
            raise self._corrupt(exc) from exc
        finally:
            reader.close()

    def streams(self, imap: ImportMap | None = None) -> list[Stream]:
        with self._opened() as reader:
            origin = reader.start_time
            out = []
            for conn in reader.connections:
                times, first = [], None
                for _, ts, raw in reader.messages(connections=[conn]):
                    times.append((ts - origin) * 1e-9)
                    if first is None:
                        first = raw
                fields = numeric_fields(reader.deserialize(first, conn.msgtype)) if first else []
                out.append(stream_of(conn.topic, conn.msgtype, fields, np.array(times)))
            return out

    def read(self, channels: Sequence[Channel], imap: ImportMap) -> dict[str, Series]:
        with self._opened() as reader:
            return self._read(reader, channels, imap)

    def _read(self, reader, channels, imap) -> dict[str, Series]:
        origin = reader.start_time
        topics = sorted({c.topic for c in reader.connections})
        by_topic: dict[str, list[Channel]] = {}
        for ch in channels:
            if ch.topic is None:
                raise SourceError(
                    self.path,
                    f"'{ch.name}' names a table column, but a bag has topics",
                    where=f"columns.{ch.name}",
                    fix=f'write {ch.name} = {{ topic = "...", field = "..." }}',
                )
            if ch.topic not in topics:
                raise missing(self.path, "topic", ch.topic, ch, topics)
            by_topic.setdefault(ch.topic, []).append(ch)
        out: dict[str, Series] = {}
        for topic, chans in by_topic.items():
            conns = [c for c in reader.connections if c.topic == topic]
            tokens = {ch.name: parse_field(ch.field) for ch in chans}
            times: list[int] = []
            values: dict[str, list[float]] = {ch.name: [] for ch in chans}
            for conn, ts, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = _stamp_ns(msg) if imap.stamp == "header" else None
                times.append((ts if stamp is None else stamp) - origin)
                for ch in chans:
                    try:
                        values[ch.name].append(float(get_field(msg, tokens[ch.name])))
                    except (AttributeError, IndexError, KeyError, TypeError) as exc:
                        raise missing(
                            self.path, f"field of {topic}", ch.field, ch, numeric_fields(msg)
                        ) from exc
            t_s = np.array(times, dtype=np.int64) * 1e-9
            for ch in chans:
                out[ch.name] = clean(t_s, np.array(values[ch.name]))
        return out


# -- writing ------------------------------------------------------------------------------

# topic -> (message type, tusk columns in message order); the wrench topics are FLU.
BAG_LAYOUT: dict[str, tuple[str, tuple[str, ...]]] = {
    "/probes/pressure": ("std_msgs/msg/Float64MultiArray", PROBE_PORTS),
    "/wing/taps": ("std_msgs/msg/Float64MultiArray", TAPS),
    "/servos/command": ("std_msgs/msg/Float64MultiArray", CONTROLS),
    "/balance/wrench": ("geometry_msgs/msg/WrenchStamped", WRENCH),
    "/target/wrench": ("geometry_msgs/msg/WrenchStamped", TARGETS),
    "/air/density": ("std_msgs/msg/Float64", (DENSITY,)),
}
_FLU = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])  # FRD <-> FLU, per wrench component


def _message(ts, msgtype: str, values: np.ndarray, stamp_ns: int):
    T = ts.types
    if msgtype == "std_msgs/msg/Float64":
        return T[msgtype](data=float(values[0]))
    if msgtype == "std_msgs/msg/Float64MultiArray":
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        return T[msgtype](layout=layout, data=np.asarray(values, dtype=np.float64))
    if msgtype == "geometry_msgs/msg/WrenchStamped":
        Time = T["builtin_interfaces/msg/Time"]
        stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        fields = {"stamp": stamp, "frame_id": "base_link"}
        if "seq" in [f.name for f in dataclasses.fields(T["std_msgs/msg/Header"])]:
            fields["seq"] = 0
        V = T["geometry_msgs/msg/Vector3"]
        w = values * _FLU
        wrench = T["geometry_msgs/msg/Wrench"](force=V(*w[:3]), torque=V(*w[3:]))
        return T[msgtype](header=T["std_msgs/msg/Header"](**fields), wrench=wrench)
    raise ValueError(f"no writer for {msgtype}")


def write_bag(
    run: Run,
    path: str | Path,
    *,
    storage: str = "sqlite3",
    every: dict[str, int] | None = None,
    skip: Sequence[str] = (),
    start_ns: int = 1_700_000_000_000_000_000,
) -> Path:
    """Write ``run`` as a bag in the layout :data:`BAG_LAYOUT` and return its path.

    Parameters
    ----------
    storage : ``"sqlite3"`` or ``"mcap"`` (a ROS 2 bag folder), or ``"ros1"`` (a ``.bag``).
    every : topic -> decimation: write every k-th sample only (topics at lower rates).
    skip : topics to leave out.
    start_ns : the bag time of the run's t = 0 [ns since the epoch].

    The servo commands are written in radians and the wrenches in the FLU frame; topics whose
    columns the run lacks are left out. The path must not exist.
    """
    require("rosbags", _EXTRA, "writing ROS bags")
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    every = every or {}
    t_ns = start_ns + np.round(run[TIME] * 1e9).astype(np.int64)
    if storage == "ros1":
        from rosbags.rosbag1 import Writer

        ts, writer, serialize = get_typestore(Stores.ROS1_NOETIC), Writer(path), "serialize_ros1"
    elif storage in ("sqlite3", "mcap"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        ts = get_typestore(Stores.ROS2_HUMBLE)
        writer, serialize = Writer(path, version=9, storage_plugin=plugin), "serialize_cdr"
    else:
        raise ConfigError("storage", f"{storage!r}; use 'sqlite3', 'mcap' or 'ros1'")
    with writer:
        for topic, (msgtype, columns) in BAG_LAYOUT.items():
            if topic in skip or not all(c in run for c in columns):
                continue
            conn = writer.add_connection(topic, msgtype, typestore=ts)
            values = run.matrix(columns)
            if columns == CONTROLS:
                values = np.deg2rad(values)
            for i in range(0, len(run), every.get(topic, 1)):
                msg = _message(ts, msgtype, values[i], int(t_ns[i]))
                writer.write(conn, int(t_ns[i]), getattr(ts, serialize)(msg, msgtype))
    return path

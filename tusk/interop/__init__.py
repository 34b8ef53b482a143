"""Real data in and out: import lab and flight logs, export a model for the Jetson, plot runs.

- :mod:`~tusk.interop.mapping`: the import map (TOML): source channels -> tusk columns, units,
  signs, PWM, the run's role and tunnel speed, the clock.
- :mod:`~tusk.interop.units`: the units a map may name and their conversions.
- :mod:`~tusk.interop.resample`: channels at different rates onto one clock.
- :mod:`~tusk.interop.sources`, :mod:`~tusk.interop.tables`, :mod:`~tusk.interop.rosbag_`,
  :mod:`~tusk.interop.ulog_`: the readers (CSV, Parquet; ROS 1, ROS 2, MCAP; PX4 ULog).
- :mod:`~tusk.interop.importer`: a log + a map -> a validated run, with a report per channel.
- :mod:`~tusk.interop.onnx_`: the wrench network as an ONNX graph.
- :mod:`~tusk.interop.plots`: a figure of a run or an onboard log.

The heavy dependencies (pyarrow, rosbags, pyulog, onnx, onnxruntime, matplotlib) are imported
only by what needs them; a missing one names the extra to install (``tusk-control[interop]``,
``[onnx]``, ``[plots]``).
"""

from .importer import ImportResult, import_log, import_logs, inspect
from .mapping import Channel, ImportMap, parse_map, read_map

__all__ = [
    "Channel",
    "ImportMap",
    "ImportResult",
    "import_log",
    "import_logs",
    "inspect",
    "parse_map",
    "read_map",
]

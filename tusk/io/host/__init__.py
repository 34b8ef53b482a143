"""The host loop and its link: what runs on the Jetson.

- :mod:`~tusk.io.host.link`: :class:`Link` with newest-frame reads and time sync
  (:mod:`~tusk.io.host.timesync`); :mod:`~tusk.io.host.serial_`: :class:`SerialLink` (pyserial,
  imported on first use) with reconnects; :class:`~tusk.io.host.mock.MockLink`, an in-memory link
  to a device core for unit tests.
- :mod:`~tusk.io.host.loop`: :class:`OnboardLoop`, one command per sensor frame, logged as a run.
- :mod:`~tusk.io.host.pipeline`: :class:`OnboardCompute`, the loop's per-frame compute
  (the controller behind the serial link's run and timing rules).
"""

from .link import Link, LinkEvent, LinkStats
from .loop import LoopStats, OnboardLoop, set_realtime
from .mock import MockLink
from .serial_ import SerialLink
from .timesync import ClockSync, Unwrapper

__all__ = [
    "ClockSync",
    "Link",
    "LinkEvent",
    "LinkStats",
    "LoopStats",
    "MockLink",
    "OnboardLoop",
    "SerialLink",
    "Unwrapper",
    "set_realtime",
]

"""The device side, for running without hardware: the firmware's logic in Python behind a pty.

- :mod:`~tusk.io.device.safety`: the device's arming, failsafe, watchdog, sequence and clamp logic.
- :mod:`~tusk.io.device.core`: :class:`DeviceCore`, the firmware's device logic (the Python twin
  of firmware/src/tusk_device.c).
- :mod:`~tusk.io.device.emulator`: :class:`DeviceEmulator`, the core behind a pseudo-terminal
  with a pluggable plant; :class:`StandInPlant`; :func:`serve_pty`.
- :mod:`~tusk.io.device.process`: :class:`PtyProcess`, a device served on a pty by another
  process (the C peer, ``python -m tusk.io``, ``tusk tunnel serve --pty``).
- :mod:`~tusk.io.device.tunnel_plant`: :class:`TunnelPlant`, the virtual tunnel as that plant.
"""

from .core import DeviceCore, Sample
from .emulator import DeviceEmulator, PlantPort, StandInPlant, serve_pty
from .process import PtyProcess
from .safety import Safety, SafetyConfig

__all__ = [
    "DeviceCore",
    "DeviceEmulator",
    "PlantPort",
    "PtyProcess",
    "Safety",
    "SafetyConfig",
    "Sample",
    "StandInPlant",
    "serve_pty",
]

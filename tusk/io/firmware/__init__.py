"""Build helpers for the firmware's C code (firmware/ in a source checkout).

- :mod:`~tusk.io.firmware.cpeer`: compile and run the firmware's host programs (the pty peer,
  the conformance-vector driver, the Teensy sketch on Arduino stand-ins) with a C compiler.
"""

from . import cpeer

__all__ = ["cpeer"]

"""Post-processing of onboard logs.

- :mod:`~tusk.io.logs.join`: join an onboard log with the served tunnel's log into one tracking
  run, and its tracking error.
- :mod:`~tusk.io.logs.inprocess`: the serial path's in-process reference and the timing a serial
  run had, read back from its logs.
"""

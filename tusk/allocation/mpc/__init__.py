"""MPC allocation over the servo dynamics (``backend = "mpc"``), on CasADi's conic interface.

- :class:`MpcAllocator`: the receding-horizon allocator, with the one-step
  :class:`~tusk.allocation.Allocator`'s loop interface and an optional target preview;
- :class:`ServoPrediction`: the servo model on the MPC grid (constant prediction matrices);
- :class:`ServoTrack`: the delay line and the open-loop servo position estimate.

See docs/mpc.md for the formulation, the choices and the figures.
"""

from .allocator import MpcAllocator, MpcSolver
from .prediction import ServoPrediction
from .servo_track import ServoTrack

__all__ = ["MpcAllocator", "MpcSolver", "ServoPrediction", "ServoTrack"]

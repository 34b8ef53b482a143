"""The controller: what turns a sensor frame into a command, the same in tracking and onboard.

- :mod:`~tusk.controller.step`: :class:`WrenchController` (the per-tick step: frame ->
  observation -> A(o), B(o) -> the allocator, re-weighted at the measured airspeed),
  :class:`WrenchTarget`, :class:`ControlStep`;
- :mod:`~tusk.controller.setup`: :class:`ControllerSetup`, everything that decides a command
  (backend, limits, weights rule, target rule, MPC and servo), validated, with its TOML file.
"""

from .setup import MPC_BACKEND, TARGET_RULES, WEIGHT_RULES, ControllerSetup
from .step import ControlStep, WrenchController, WrenchTarget

__all__ = [
    "MPC_BACKEND",
    "TARGET_RULES",
    "WEIGHT_RULES",
    "ControlStep",
    "ControllerSetup",
    "WrenchController",
    "WrenchTarget",
]

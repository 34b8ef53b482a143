"""The virtual wind tunnel: the airframe on a two-axis rig with a gust vane, probes, taps,
servos and a six-axis balance, and the campaigns generated in it (see docs/tunnel.md).

Public names:

- :class:`VirtualTunnel`: stateful tunnel; ``advance`` (a block of samples), ``step`` (one
  sample, closed loop), ``reset``, ``true_affine_terms``.
- :class:`TunnelConfig`: effect switches and parameters (presets ``paper``, ``clean``,
  ``ideal``), :data:`EFFECT_FAMILIES` (the undeclared-effect families).
- :func:`simulate_campaign`: the ``paper`` campaign (or its ``quick`` version) as a
  :class:`tusk.runs.Campaign`; :func:`generate_runs`: its runs one after the other (to write
  each and let it go: ``tusk tunnel simulate``).
"""

from .campaign import (
    CAMPAIGNS,
    generate_runs,
    paper_specs,
    simulate_campaign,
    simulate_run,
    tracking_target,
)
from .columns import COLUMNS
from .config import EFFECT_FAMILIES, PRESETS, TunnelConfig
from .tunnel import VirtualTunnel

__all__ = [
    "CAMPAIGNS",
    "COLUMNS",
    "EFFECT_FAMILIES",
    "PRESETS",
    "TunnelConfig",
    "VirtualTunnel",
    "generate_runs",
    "paper_specs",
    "simulate_campaign",
    "simulate_run",
    "tracking_target",
]

"""Force tracking in the virtual tunnel: probes and taps -> model -> allocator -> servos ->
balance, in closed loop, tick by tick (see docs/tracking.md).

- :func:`track_run`: one closed-loop run of a set-up with one model, recorded as a run;
- :func:`tracking_experiment`: several models x set-ups x rounds with one allocator, metrics
  and their mean and std over rounds;
- the controller every model shares is a :class:`tusk.controller.ControllerSetup` (weights by
  the ``coefficients`` rule of :mod:`tusk.tracking.weights` by default);
- :class:`TunnelOracle`: the tunnel's own quasi-steady wrench as a model (the reference);
- set-ups: :func:`campaign_setups`, :func:`tunnel_setups`, :func:`truncated`; targets:
  :func:`attitude_target` (the trim at each instant's rig attitude), :func:`with_target`;
- metrics: :func:`tracking_metrics`, :func:`group_metrics`, :func:`summarize_rounds`,
  :func:`paired_reduction`.

Importing this package imports neither torch nor matplotlib.
"""

from .experiment import tracking_experiment, write_tracking_runs
from .loop import round_seed, track_run
from .metrics import (
    balance_noise_floor,
    group_metrics,
    paired_reduction,
    summarize_rounds,
    tracking_metrics,
)
from .oracle import ORACLE, TunnelOracle
from .setups import campaign_setups, is_setup, select_setups, truncated, tunnel_setups
from .targets import TARGET_MODES, attitude_target, trim_wrench, with_target
from .weights import WEIGHT_RULES, coefficient_weights, reference_control_power

__all__ = [
    "ORACLE",
    "TARGET_MODES",
    "WEIGHT_RULES",
    "TunnelOracle",
    "attitude_target",
    "balance_noise_floor",
    "campaign_setups",
    "coefficient_weights",
    "group_metrics",
    "is_setup",
    "paired_reduction",
    "reference_control_power",
    "round_seed",
    "select_setups",
    "summarize_rounds",
    "track_run",
    "tracking_experiment",
    "tracking_metrics",
    "trim_wrench",
    "truncated",
    "tunnel_setups",
    "with_target",
    "write_tracking_runs",
]

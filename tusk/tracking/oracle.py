"""The tunnel's own quasi-steady wrench as a model: the reference a learned model is judged by.

:class:`TunnelOracle` answers ``affine_terms`` with :meth:`VirtualTunnel.true_affine_terms` at
the tunnel's current state (rig attitude, gust field, turbulence and applied deflection of the
last physics step), so allocation sees the noise-free quasi-steady truth. It is what a perfect
instantaneous model could do: whatever tracking error remains comes from the servos, the
unsteady lift, the balance and the limits, not from learning. ``tusk track --oracle`` and
``tusk demo`` report it beside the learned models; the noise-floor test drives it on a tunnel
with the dynamics switched off (docs/tunnel.md, "true_affine_terms").
"""

from __future__ import annotations

import numpy as np

ORACLE = "oracle"  # the name a model source gives to ask for the oracle


class TunnelOracle:
    """A "model" that reads the wrench law off the tunnel it is controlling.

    Parameters
    ----------
    tunnel : the :class:`~tusk.tunnel.VirtualTunnel` of the closed loop (it is read, never
        advanced, here).
    aero_only : leave the undeclared loads and balance zero shifts out of A (default: keep
        them, as the balance sees them).
    """

    name = ORACLE
    taps = True
    affine = True

    def __init__(self, tunnel, *, aero_only: bool = False) -> None:
        self.tunnel = tunnel
        self.aero_only = aero_only

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float) -> np.ndarray:
        """The frame itself (17 pressures and the density): the oracle needs no calibration."""
        return np.concatenate([np.ravel(pressures_pa), np.ravel(taps_pa), [float(rho_kgm3)]])

    def airspeed_mps(self, o=None) -> float:
        """The tunnel's airspeed [m/s] now (the oracle measures nothing; ``o`` is ignored)."""
        return float(self.tunnel.speed_mps)

    def affine_terms(self, o=None, u0=None) -> tuple[np.ndarray, np.ndarray]:
        """A (6,) [N, N m] and B (6, 4) [N/deg, N m/deg] of the tunnel now; ``o`` is ignored."""
        return self.tunnel.true_affine_terms(aero_only=self.aero_only)

    def __repr__(self) -> str:
        return f"TunnelOracle(aero_only={self.aero_only})"

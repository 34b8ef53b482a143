"""Five-hole probe and wing-tap pressure models (before tubing and sensors).

Probe: each port sees ``q_local (1 - k sin^2 g + dCp_i)`` plus the local static-pressure change,
with g the angle between the port normal and the local relative wind [Probe]. Ports 2-5 sit at
the cone angle, rolled to upper / lower / left / right seen from behind; each real probe has its
own small Cp offsets and cone-angle errors.

Taps: the thin-airfoil load (Glauert) of a section with a plain flap at 0.817 c, at the strip's
effective angle and flap deflection, over the zero-lift thickness pressure of NACA 0014 [TAT]:

.. math:: \\Delta C_p = 4 A_0 \\sqrt{(1 - x) / x} + \\frac{4 \\delta}{\\pi} \\ln\\left|
          \\frac{\\sin((\\theta + \\theta_h) / 2)}{\\sin((\\theta - \\theta_h) / 2)}\\right|,
   \\quad A_0 = \\alpha + \\delta (\\pi - \\theta_h) / \\pi,

scaled to the section lift slope and, past stall, by the attached share of the lift. Upper taps
read ``Cp_t - dCp / 2``, lower ``Cp_t + dCp / 2``.
"""

from __future__ import annotations

import numpy as np

from . import params as P


def port_normals(cone_deg: float, errors_deg=(0.0,) * 5) -> np.ndarray:
    """Unit outward normals (5, 3) of ports 1-5 in body axes (x forward, y right, z down)."""
    d = np.radians(cone_deg + np.asarray(errors_deg, dtype=float))
    normals = np.array(
        [
            [1.0, 0.0, 0.0],
            [np.cos(d[1]), 0.0, -np.sin(d[1])],  # 2 upper
            [np.cos(d[2]), 0.0, np.sin(d[2])],  # 3 lower
            [np.cos(d[3]), -np.sin(d[3]), 0.0],  # 4 left
            [np.cos(d[4]), np.sin(d[4]), 0.0],  # 5 right
        ]
    )
    return normals


class ProbeModel:
    """Both probes: port geometry and offsets from the ``probes`` config section."""

    def __init__(self, cfg) -> None:
        self.k = cfg.k
        errors = P.PORT_CONE_ERROR_DEG if cfg.asymmetry else ((0.0,) * 5, (0.0,) * 5)
        self.normals = np.stack([port_normals(cfg.cone_deg, e) for e in errors])  # (2, 5, 3)
        self.offsets = np.array(P.PORT_CP_OFFSET if cfg.asymmetry else np.zeros((2, 5)))

    def pressures(
        self, alpha: np.ndarray, beta: np.ndarray, q_pa: np.ndarray, static_pa: np.ndarray
    ) -> np.ndarray:
        """Port pressures (n, 10) [Pa] relative to tunnel static.

        Parameters
        ----------
        alpha, beta : (n, 2) local flow angles at each probe (with upwash) [rad].
        q_pa : (n, 2) local dynamic pressure; static_pa : (n, 2) local static minus tunnel static.
        """
        cb = np.cos(beta)
        d = (np.cos(alpha) * cb, np.sin(beta), np.sin(alpha) * cb)  # relative-wind direction
        cos_g = sum(d[j][..., None] * self.normals[None, :, :, j] for j in range(3))
        cp = 1.0 - self.k * (1.0 - np.minimum(cos_g * cos_g, 1.0)) + self.offsets
        return (static_pa[..., None] + q_pa[..., None] * cp).reshape(len(q_pa), 10)


class TapModel:
    """The seven taps ps0..ps6 on the right wing: strip index, chord station, surface."""

    def __init__(self, strip_y_m: np.ndarray, strip_edges_m: np.ndarray) -> None:
        y = np.array([t[0] for t in P.TAPS])
        self.strip = np.searchsorted(strip_edges_m, y) - 1
        self.x = np.array([t[1] for t in P.TAPS])
        self.side = np.array([t[2] for t in P.TAPS], dtype=float)
        self.thickness = np.array([P.THICKNESS_CP[x] for x in self.x])
        theta = np.arccos(1 - 2 * self.x)
        th = P.THETA_HINGE
        self.alpha_shape = 4 * np.sqrt((1 - self.x) / self.x)
        log = np.log(np.abs(np.sin((theta + th) / 2) / np.sin((theta - th) / 2)))
        # flap loading per rad of deflection: the A0 share plus the log term
        self.flap_shape = self.alpha_shape * (np.pi - th) / np.pi + 4 / np.pi * log
        self.scale = P.SECTION_LIFT_SLOPE / (2 * np.pi)

    def pressures(
        self,
        alpha_eff: np.ndarray,
        flap_rad: np.ndarray,
        attached: np.ndarray,
        q_pa: np.ndarray,
        static_pa: np.ndarray,
    ) -> np.ndarray:
        """Tap pressures (n, 7) [Pa] relative to tunnel static from the tap strips' state.

        Parameters
        ----------
        alpha_eff : (n, 7) effective angle without the local flap share [rad];
        flap_rad : (n, 7) effective flap deflection (trailing edge down, times effectiveness);
        attached : (n, 7) attached-flow share; q_pa, static_pa : (n, 7).
        """
        load = self.scale * attached * (self.alpha_shape * alpha_eff + self.flap_shape * flap_rad)
        cp = self.thickness - 0.5 * self.side * load
        return static_pa + q_pa * cp

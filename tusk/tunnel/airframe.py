"""Airframe aerodynamics: wing strips with a lifting-line correction, tail, fin and fuselage.

The wing is cut into spanwise strips (:data:`~tusk.tunnel.params.HALF_STRIP_EDGES_M` on each
side). Each strip has a local geometric angle (rig attitude, dihedral in sideslip, the gust
field) and a flap-equivalent angle (tau times the effective flaperon deflection on that strip).
A discrete Prandtl lifting line turns the strip angles into effective angles through one linear
operator ``M`` (tip loss, spanwise spreading of a flaperon's load), so that the nonlinear section
law (stall plateau, drag polar) acts on the effective angle. The tail, fin and fuselage are
lumped components at their arms. Everything is vectorized over a leading time axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import params as P

SURFACES = ("la", "ra", "el", "ru")


def lifting_line_operator(edges_m: np.ndarray, chord_m: float, slope: float) -> np.ndarray:
    """Matrix ``M`` with ``alpha_eff = M @ alpha_geo`` for a straight wing of horseshoe strips.

    Discrete Prandtl lifting line: strip j carries a horseshoe vortex between ``edges_m[j]`` and
    ``edges_m[j + 1]``; the downwash at strip centre i is ``sum_j D_ij Gamma_j``. With
    ``Gamma_i / V = c slope alpha_eff,i / 2`` and ``alpha_eff = alpha_geo - D Gamma / V`` the
    operator is ``M = (I + D c slope / 2)^-1``.
    """
    centres = 0.5 * (edges_m[:-1] + edges_m[1:])
    right = edges_m[1:][None, :] - centres[:, None]
    left = edges_m[:-1][None, :] - centres[:, None]
    downwash = (1.0 / right - 1.0 / left) / (4 * np.pi)
    return np.linalg.inv(np.eye(len(centres)) + downwash * 0.5 * chord_m * slope)


def stall_lift(alpha_eff: np.ndarray, *, slope: float, stall: bool = True,
               attached: np.ndarray | None = None) -> np.ndarray:
    """Section lift coefficient at effective angle [rad]: linear, blending to a flat plateau
    with the attached-flow share ``attached`` (computed when not given)."""
    linear = slope * alpha_eff
    if not stall:
        return linear
    if attached is None:
        attached = separation(alpha_eff)
    plateau = np.copysign(P.STALL_PLATEAU_CL, alpha_eff)
    return plateau + attached * (linear - plateau)


def separation(alpha_eff: np.ndarray) -> np.ndarray:
    """Attached-flow share in [0, 1] (1 attached): a logistic step at the stall angle."""
    z = (np.abs(alpha_eff) - P.STALL_ALPHA_RAD) / P.STALL_WIDTH_RAD
    return 1.0 / (1.0 + np.exp(np.minimum(z, 60.0)))


def fade(deflection_deg: np.ndarray, scale_deg: float | None) -> np.ndarray:
    """Physical fading of control power: ``s tanh(d / s)``; identity for ``scale_deg`` None."""
    if scale_deg is None:
        return np.asarray(deflection_deg, dtype=float)
    return scale_deg * np.tanh(np.asarray(deflection_deg, dtype=float) / scale_deg)


@dataclass(frozen=True)
class StripFlow:
    """Flow at each strip and at the tail and fin for a block of T physics steps.

    Attributes
    ----------
    alpha_eq : (T, N) flap-equivalent geometric angle after the unsteady filters [rad].
    alpha_wind, beta_wind : (T, N) local wind angles that orient the strip forces [rad].
    q_pa : (T, N) local dynamic pressure [Pa].
    flap_rad : (T, N) effective flap deflection on each strip, trailing edge down [rad].
    tail_alpha, fin_beta : (T,) local angles at the tail and fin [rad].
    q_inf_pa : (T,) free-stream dynamic pressure [Pa]; alpha, beta : (T,) rig attitude [rad].
    elevator_rad, rudder_rad : (T,) effective deflections [rad].
    """

    alpha_eq: np.ndarray
    alpha_wind: np.ndarray
    beta_wind: np.ndarray
    q_pa: np.ndarray
    flap_rad: np.ndarray
    tail_alpha: np.ndarray
    fin_beta: np.ndarray
    q_inf_pa: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    elevator_rad: np.ndarray
    rudder_rad: np.ndarray


class Airframe:
    """Strip geometry, control map and the lifting-line operator, built once.

    Attributes
    ----------
    y_m : (N,) strip centres, left tip to right tip [m]; ``width_m``, ``area_m2`` likewise.
    control_map : (N, 4) maps effective deflections [d_la, d_ra, d_el, d_ru] (command signs) to
        each strip's flap deflection, trailing edge down (+1 / -1 / 0).
    gain : (N,) surface effectiveness on each strip (flap or aileron factor, 0 elsewhere).
    flap_share : (N, 2) 1 where a strip is flap (column 0) or aileron (column 1).
    M : (N, N) lifting-line operator.
    """

    def __init__(self, *, stall: bool = True, surface_drag: bool = True) -> None:
        half = P.HALF_STRIP_EDGES_M
        edges = np.concatenate([-half[::-1], half[1:]])
        self.edges_m = edges
        self.y_m = 0.5 * (edges[:-1] + edges[1:])
        self.width_m = np.diff(edges)
        self.area_m2 = self.width_m * P.CHORD_M
        self.n = len(self.y_m)
        ay = np.abs(self.y_m)
        is_flap = (ay > P.FLAP_SPAN_M[0]) & (ay < P.FLAP_SPAN_M[1])
        is_ail = (ay > P.AILERON_SPAN_M[0]) & (ay < P.AILERON_SPAN_M[1])
        self.flap_share = np.stack([is_flap, is_ail], axis=1).astype(float)
        gain = is_flap * P.FLAP_EFFECTIVENESS + is_ail * P.AILERON_EFFECTIVENESS
        left = self.y_m < 0
        self.control_map = np.zeros((self.n, 4))
        self.gain = gain
        self.control_map[left, 0] = (gain[left] > 0) * 1.0  # +d_la: left trailing edge down
        self.control_map[~left, 1] = (gain[~left] > 0) * -1.0  # +d_ra: right trailing edge up
        self.drag_per_rad = self.flap_share @ [P.CD_PER_RAD["flap"], P.CD_PER_RAD["aileron"]]
        self.flap_alpha_gain = P.FLAP_TAU * gain  # flap deflection -> equivalent angle
        self.flap_cm = P.FLAP_CM_PER_RAD * gain
        self.M = lifting_line_operator(edges, P.CHORD_M, P.SECTION_LIFT_SLOPE)
        self.dihedral_sign = np.sign(self.y_m)
        self.dihedral_gain = P.EFFECTIVE_DIHEDRAL_RAD * self.dihedral_sign
        self.points_m = np.stack([np.full(self.n, P.WING_AC_X_M), self.y_m, np.zeros(self.n)], 1)
        self.stall = stall
        self.surface_drag = surface_drag

    def geometric_alpha(self, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
        """Motion part of each strip's angle [rad]: rig alpha, incidence, dihedral in sideslip."""
        return (alpha + P.WING_INCIDENCE_RAD)[:, None] + (P.EFFECTIVE_DIHEDRAL_RAD * np.sin(beta))[
            :, None
        ] * self.dihedral_sign

    def flap_angle(self, effective_deg: np.ndarray) -> np.ndarray:
        """(T, N) strip flap deflection [rad], trailing edge down."""
        return np.radians(effective_deg) @ self.control_map.T

    def section(self, alpha_eff: np.ndarray, flap_rad: np.ndarray):
        """Section coefficients (c_l, c_d, c_m about the quarter chord) at effective angles."""
        if self.stall:
            attached = separation(alpha_eff)
            cl = stall_lift(alpha_eff, slope=P.SECTION_LIFT_SLOPE, attached=attached)
            sin_a = np.sin(alpha_eff)
            cd = P.WING_CD0 + P.SECTION_POLAR_K * (cl - P.SECTION_CL_MIN_DRAG) ** 2 + (
                (1.0 - attached) * P.SEPARATED_DRAG) * (sin_a * sin_a)
        else:
            cl = P.SECTION_LIFT_SLOPE * alpha_eff
            cd = P.WING_CD0 + P.SECTION_POLAR_K * (cl - P.SECTION_CL_MIN_DRAG) ** 2
        if self.surface_drag:
            cd = cd + self.drag_per_rad * np.abs(flap_rad)
        return cl, cd, self.flap_cm * flap_rad

    def loads(self, flow: StripFlow) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wrench (T, 6) at the moment reference centre, body axes [N, N m], with the strips'
        effective angles (T, N) [rad] and lift coefficients (T, N)."""
        alpha_eff = flow.alpha_eq @ self.M.T
        cl, cd, cm = self.section(alpha_eff, flow.flap_rad)
        qa = flow.q_pa * self.area_m2
        lift, drag = qa * cl, qa * cd
        # lift is normal to the local wind tilted by the induced angle (induced drag, adverse
        # yaw); the profile drag acts along the local wind
        tilt = flow.alpha_wind - (flow.alpha_eq - alpha_eff)
        sl, cl_dir = np.sin(tilt), np.cos(tilt)
        sa, ca = np.sin(flow.alpha_wind), np.cos(flow.alpha_wind)
        sb, cb = np.sin(flow.beta_wind), np.cos(flow.beta_wind)
        fx = lift * sl - drag * ca * cb
        fy = -drag * sb
        fz = -lift * cl_dir - drag * sa * cb
        x = P.WING_AC_X_M
        out = np.empty((len(fx), 6))
        out[:, 0], out[:, 1], out[:, 2] = fx.sum(axis=1), fy.sum(axis=1), fz.sum(axis=1)
        out[:, 3] = fz @ self.y_m
        out[:, 4] = -x * out[:, 2] + (qa * cm).sum(axis=1) * P.CHORD_M
        out[:, 5] = x * out[:, 1] - fx @ self.y_m
        wing_cl = lift.sum(axis=1) / (flow.q_inf_pa * P.WING_AREA_M2)
        self._add_body(out, flow, wing_cl)
        return out, alpha_eff, cl

    def wrench(self, flow: StripFlow) -> np.ndarray:
        """(T, 6) aerodynamic wrench at the moment reference centre, body axes [N, N m]."""
        return self.loads(flow)[0]

    def _add_body(self, out: np.ndarray, flow: StripFlow, wing_cl: np.ndarray) -> None:
        """Add the tail, fin and fuselage loads to ``out`` (T, 6); the tail sees the wing's
        downwash."""
        qs = flow.q_inf_pa * P.WING_AREA_M2
        s = P.HTAIL_STALL_RAD
        tail_alpha = flow.tail_alpha - P.DOWNWASH_PER_CL * wing_cl
        lift_t = qs * (P.HTAIL_LIFT_SLOPE * s * np.tanh(tail_alpha / s)
                       + P.CL_DE * flow.elevator_rad)
        cy = (P.VTAIL_CY_BETA * np.sin(flow.fin_beta) + P.CY_DR * flow.rudder_rad) * qs
        cy_fus = P.FUSELAGE_CY_BETA * np.sin(flow.beta) * qs
        cd = P.BODY_CD0
        if self.surface_drag:
            cd = cd + (P.CD_PER_RAD["elevator"] * np.abs(flow.elevator_rad)
                       + P.CD_PER_RAD["rudder"] * np.abs(flow.rudder_rad))
        drag = qs * cd
        cb = np.cos(flow.beta)
        lift_x, lift_z = lift_t * np.sin(flow.tail_alpha), -lift_t * np.cos(flow.tail_alpha)
        out[:, 0] += lift_x - drag * np.cos(flow.alpha) * cb
        out[:, 1] += cy + cy_fus - drag * np.sin(flow.beta)
        out[:, 2] += lift_z - drag * np.sin(flow.alpha) * cb
        out[:, 3] -= P.VTAIL_Z_M * cy
        out[:, 4] += -P.HTAIL_X_M * lift_z + qs * P.CHORD_M * P.BODY_CM0
        out[:, 5] += P.VTAIL_X_M * cy + P.FUSELAGE_SIDE_X_M * cy_fus

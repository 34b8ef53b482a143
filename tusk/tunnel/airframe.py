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

import math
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


def stall_lift(
    alpha_eff: np.ndarray, *, slope: float, stall: bool = True, attached: np.ndarray | None = None
) -> np.ndarray:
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
        # per-strip (fx, fy, fz, section pitching moment / c) -> wrench at the reference centre
        n, x, y = self.n, P.WING_AC_X_M, self.y_m
        g = np.zeros((4 * n, 6))
        g[:n, 0], g[n : 2 * n, 1], g[2 * n : 3 * n, 2] = 1.0, 1.0, 1.0
        g[2 * n : 3 * n, 3] = y  # Tx = y Fz - z Fy, strips at z = 0
        g[2 * n : 3 * n, 4], g[3 * n :, 4] = -x, P.CHORD_M  # Ty = z Fx - x Fz + M_section
        g[n : 2 * n, 5], g[:n, 5] = x, -y  # Tz = x Fy - y Fx
        self.strip_to_wrench = g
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
            cd = (
                P.WING_CD0
                + P.SECTION_POLAR_K * (cl - P.SECTION_CL_MIN_DRAG) ** 2
                + ((1.0 - attached) * P.SEPARATED_DRAG) * (sin_a * sin_a)
            )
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
        out = np.concatenate([fx, fy, fz, qa * cm], axis=1) @ self.strip_to_wrench
        wing_cl = lift.sum(axis=1) / (flow.q_inf_pa * P.WING_AREA_M2)
        self._add_body(out, flow, wing_cl)
        return out, alpha_eff, cl

    def wrench(self, flow: StripFlow) -> np.ndarray:
        """(T, 6) aerodynamic wrench at the moment reference centre, body axes [N, N m]."""
        return self.loads(flow)[0]

    def _add_body(self, out: np.ndarray, flow: StripFlow, wing_cl: np.ndarray) -> None:
        """Add the tail, fin and fuselage loads to ``out`` (T, 6); the tail sees the wing's
        downwash. One step (T = 1) runs on Python floats, a block on arrays: the same
        formulas through ``math`` or ``numpy``."""
        args = (
            flow.q_inf_pa,
            flow.tail_alpha,
            wing_cl,
            flow.elevator_rad,
            flow.fin_beta,
            flow.rudder_rad,
            flow.alpha,
            flow.beta,
        )
        if len(out) == 1:
            out[0] += body_loads(
                *(float(a[0]) for a in args), xp=math, surface_drag=self.surface_drag
            )
            return
        loads = body_loads(
            *args,
            xp=np,
            surface_drag=self.surface_drag,
        )
        for i, value in enumerate(loads):
            out[:, i] += value


def body_loads(
    q_pa,
    tail_alpha,
    wing_cl,
    elevator_rad,
    fin_beta,
    rudder_rad,
    alpha,
    beta,
    *,
    xp,
    surface_drag: bool = True,
):
    """Tail, fin and fuselage wrench components (Fx, Fy, Fz, Tx, Ty, Tz) [N, N m].

    ``xp`` is ``math`` (floats) or ``numpy`` (arrays); the tail angle is reduced by the wing's
    downwash, DOWNWASH_PER_CL * CL_wing.
    """
    qs = q_pa * P.WING_AREA_M2
    s = P.HTAIL_STALL_RAD
    tail_eff = tail_alpha - P.DOWNWASH_PER_CL * wing_cl
    lift_t = qs * (P.HTAIL_LIFT_SLOPE * s * xp.tanh(tail_eff / s) + P.CL_DE * elevator_rad)
    cy = (P.VTAIL_CY_BETA * xp.sin(fin_beta) + P.CY_DR * rudder_rad) * qs
    cy_fus = P.FUSELAGE_CY_BETA * xp.sin(beta) * qs
    cd = P.BODY_CD0
    if surface_drag:
        cd = cd + (
            P.CD_PER_RAD["elevator"] * abs(elevator_rad) + P.CD_PER_RAD["rudder"] * abs(rudder_rad)
        )
    drag = qs * cd
    cb = xp.cos(beta)
    lift_z = -lift_t * xp.cos(tail_alpha)
    return (
        lift_t * xp.sin(tail_alpha) - drag * xp.cos(alpha) * cb,
        cy + cy_fus - drag * xp.sin(beta),
        lift_z - drag * xp.sin(alpha) * cb,
        -P.VTAIL_Z_M * cy,
        -P.HTAIL_X_M * lift_z + qs * P.CHORD_M * P.BODY_CM0,
        P.VTAIL_X_M * cy + P.FUSELAGE_SIDE_X_M * cy_fus,
    )

"""Physical parameters of the virtual tunnel, each with its source.

Sources (docs/references.md):

[UMN]   University of Minnesota UAV lab, ``UASLab/OpenFlight``,
        ``Simulation/Libraries/UltraStick25e_config.m`` and ``UASLab/OpenFlightSim``
        ``AeroOpenFlight.xml``: Ultra Stick 25e geometry and derivatives (per rad), servo model.
[FASER] NASA FASER Ultra Stick 120 tables (``UltraStick120_Aero.mat``): stall shape,
        CL_max about 1.0 near 14.5 deg with a flat post-stall plateau.
[Probe] Sphere pressure model fitted to real Aeroprobe files (shared/data/aeroprobe):
        Cp = 1 - k sin^2 g, k about 2.0, cone angle about 29 deg; port asymmetry 0.01-0.02.
[Tube]  Bergh-Tijdeman for 30 cm x 0.3 mm tubing: first-order lag tau 3-20 ms by dead volume
        plus about 0.9 ms acoustic delay.
[Jones] R. T. Jones' Wagner approximation; [Sears] Sears-Sparks Kussner approximation.
[Vane]  Shed circulation dGamma = 0.5 V c_v dCL_v convecting at about V; bluff shedding at
        St = f c sin(psi) / V of about 0.15 past 25-30 deg.
[Hobby] Hobby servo ranges: deadband 0.2-1.4 deg, backlash 0.2-1 deg.
[TAT]   Thin-airfoil theory (Glauert; Abbott & von Doenhoff, *Theory of Wing Sections*).
[Schl]  Schlichting, *Boundary-Layer Theory*: plane far wake u_d/V = 0.98 sqrt(CD d / x),
        half width b = 0.25 sqrt(x CD d).

Numbers marked *tuned* are set so that the tunnel's own finite-difference derivatives meet the
[UMN] table (checked by tests/test_tunnel_physics.py); the tuning is described next to them.
"""

from __future__ import annotations

import numpy as np

from ..allocation.servo import (  # noqa: F401 - re-exported: the reference servos, defined once
    SERVO_BACKLASH_DEG,
    SERVO_DELAY_S,
    SERVO_LAG_S,
    SERVO_LIMIT_DEG,
    SERVO_RATE_DPS,
)

DEG = np.pi / 180.0

# ---------------------------------------------------------------- geometry [UMN]
WING_AREA_M2 = 0.3097
SPAN_M = 1.27
CHORD_M = 0.25
HALF_SPAN_M = SPAN_M / 2
FLAP_SPAN_M = (0.079, 0.305)  # each side
AILERON_SPAN_M = (0.305, 0.565)  # each side
HINGE_XC = 0.817  # hinge line at 0.817 c, both surfaces

# Strip edges on one side [m]: aligned with the surface edges so each strip is wholly flap,
# aileron or plain wing; finer near the tip where the lifting-line load falls off.
HALF_STRIP_EDGES_M = np.concatenate(
    [
        [0.0],
        np.linspace(FLAP_SPAN_M[0], FLAP_SPAN_M[1], 5),
        np.linspace(AILERON_SPAN_M[0], AILERON_SPAN_M[1], 6)[1:],
        [0.600, HALF_SPAN_M],
    ]
)

# Moment reference centre (balance) = origin. Wing quarter-chord line ahead of it (*tuned* with
# the tail so Cm_alpha = -0.723 [UMN]: x_ac = (tail Cm_alpha - total) / wing CL_alpha * c).
WING_AC_X_M = 0.0210
WING_LE_X_M = WING_AC_X_M + CHORD_M / 4

# ---------------------------------------------------------------- wing sections
# Section lift slope *tuned* (NACA 0014 at Re ~ 1.7e5 has about 0.95 x 2 pi); with the discrete
# lifting line (tip loss) and the tail it gives CL_alpha = 4.58 /rad [UMN].
SECTION_LIFT_SLOPE = 5.724  # [1/rad]
# Wing incidence *tuned* so CL(alpha = 0, u = 0) = CL0 = 0.1086 [UMN].
WING_INCIDENCE_RAD = 1.556 * DEG
# Effective dihedral (with wing-fuselage interference) *tuned* so Cl_beta = -0.0545 [UMN].
EFFECTIVE_DIHEDRAL_RAD = 3.35 * DEG

# Thin-airfoil flap theory for a hinge at 0.817 c [TAT]: theta_h = acos(1 - 2 x_h),
# tau = 1 - (theta_h - sin theta_h) / pi (alpha-equivalent of a flap deflection),
# c_m,c/4 per rad = -sin(theta_h) (1 - cos(theta_h)) / 2.
THETA_HINGE = float(np.arccos(1 - 2 * HINGE_XC))
FLAP_TAU = 1 - (THETA_HINGE - np.sin(THETA_HINGE)) / np.pi
FLAP_CM_PER_RAD = -0.5 * np.sin(THETA_HINGE) * (1 - np.cos(THETA_HINGE))
# Effectiveness factors on tau (gap, viscous and 3-D losses) *tuned* so one side's flap gives
# CL_flap = 0.370 and one side's aileron CL_ail = 0.2376 /rad [UMN]. The identified data make
# the inboard flap more effective per metre than the aileron; these factors keep that split.
FLAP_EFFECTIVENESS = 0.943
AILERON_EFFECTIVENESS = 0.524

# Stall [FASER] *tuned*: section lift blends from the linear law to a plateau around the
# effective angle STALL_ALPHA_RAD over STALL_WIDTH_RAD; the aircraft CL peaks near 1.0 at about
# 14.5 deg and stays flat past it.
STALL_ALPHA_RAD = 10.75 * DEG
STALL_WIDTH_RAD = 1.5 * DEG
STALL_PLATEAU_CL = 0.82
SEPARATED_DRAG = 1.2  # post-stall section drag c_d -> 1.2 sin^2(alpha), flat-plate value

# Drag polar [UMN]: CD = CD0 + 0.0815 (CL - 0.23)^2. The strips carry the induced drag
# themselves (lift normal to the wind tilted by the lifting-line induced angle, e about 0.97),
# so the section polar holds only the viscous rest; its three constants are *tuned* so the
# whole airframe follows the reference polar over alpha -4..10 deg.
CD0 = 0.0434
POLAR_K = 0.0815
POLAR_CL_MIN_DRAG = 0.23
WING_CD0 = 0.012
SECTION_POLAR_K = 0.0217
SECTION_CL_MIN_DRAG = 0.896
BODY_CD0 = 0.0185
# Per-surface drag per rad of |deflection|, each side [UMN].
CD_PER_RAD = {"aileron": 0.0151, "flap": 0.0734, "elevator": 0.0135, "rudder": 0.0303}

# ---------------------------------------------------------------- tail and fuselage
# The horizontal tail is a lumped component at its arm. Its lift slope (referred to S, with
# downwash and tail efficiency) and arm are typical of the Ultra Stick 25e layout.
HTAIL_X_M = -0.78
# The tail angle is alpha - eps0 - DOWNWASH_PER_CL * CL_wing (downwash d eps / d alpha about
# 0.4 at CL_alpha,wing about 4.2), so the effective tail slope is 0.58 (1 - 0.4) = 0.35 /rad and
# a flaperon's extra lift also unloads the tail (its nose-up share of Cm_flap [UMN]).
HTAIL_LIFT_SLOPE = 0.58  # [1/rad] referred to S, without downwash
DOWNWASH_PER_CL = 0.095
HTAIL_STALL_RAD = 16.0 * DEG
# Elevator: the checked derivative Cm_de = -0.849 [UMN] at the tail arm fixes the elevator lift
# CL_de = -Cm_de c / l_t = 0.272 (the flight-identified CL_de = 0.0983 is not consistent with a
# force at the tail arm; the moment is what the tunnel keeps).
CM_DE = -0.849
CL_DE = -CM_DE * CHORD_M / -HTAIL_X_M
# Fuselage/tail pitching moment at zero alpha and deflection *tuned* so Cm0 = -0.0278 [UMN].
BODY_CM0 = -0.0572
# Vertical tail at its arm and height above the reference (z < 0 is up).
VTAIL_X_M = -0.80
VTAIL_Z_M = -0.0507
# Rudder: Cn_dr = -0.181 [UMN] at the fin arm fixes CY_dr = Cn_dr b / x_v = 0.287 (identified
# 0.191); the fin height gives Cl_dr = CY_dr (-z_v) / b = 0.0115 [UMN].
CN_DR = -0.181
CY_DR = CN_DR * SPAN_M / VTAIL_X_M
VTAIL_CY_BETA = -0.20  # [1/rad] fin side-force slope referred to S
# Fuselage side force: the rest of CY_beta = -0.489 [UMN], centred ahead of the reference so
# the total Cn_beta = +0.0723 [UMN] (fin +0.126, fuselage -0.054).
FUSELAGE_CY_BETA = -0.489 - VTAIL_CY_BETA
FUSELAGE_SIDE_X_M = (0.0723 - VTAIL_CY_BETA * VTAIL_X_M / SPAN_M) * SPAN_M / FUSELAGE_CY_BETA

# Physical control fading: effective deflection s tanh(d / s); about 86 % of linear at 25 deg.
FADING_SCALE_DEG = 35.0

# ---------------------------------------------------------------- unsteady lift
# Wagner phi(s) = 1 - 0.165 exp(-0.0455 s) - 0.335 exp(-0.3 s) [Jones];
# Kussner psi(s) = 1 - 0.5 exp(-0.13 s) - 0.5 exp(-s) [Sears]; s = 2 V t / c.
WAGNER = ((0.165, 0.0455), (0.335, 0.3))
KUSSNER = ((0.5, 0.13), (0.5, 1.0))

# ---------------------------------------------------------------- gust vane [Vane]
VANE_SPAN_M = 1.2
VANE_CHORD_M = 0.25
VANE_PIVOT_M = (0.7, 0.7)  # (upstream, right) of the model centre, pivot at quarter chord
VANE_LIFT_SLOPE = 2 * np.pi * (VANE_SPAN_M / VANE_CHORD_M) / (VANE_SPAN_M / VANE_CHORD_M + 2)
VANE_STALL_RAD = 14.0 * DEG
VANE_CD0 = 0.02
VANE_FLAT_PLATE_CN = 1.9  # post-stall normal-force coefficient of a flat plate, CN ~ 1.9 sin(psi)
# End of the shed-vortex window in tunnel X [m], 0.4 m behind the tail, with a taper before it.
WAKE_WINDOW_END_X_M = -1.2
WAKE_TAPER_M = 0.3

# ---------------------------------------------------------------- probes [Probe]
PROBE_X_M = WING_LE_X_M + 0.28  # boom tips 0.28 m ahead of the leading edge (0.25-0.3 m)
PROBE_Y_M = (0.60, -0.60)  # probe 0 right, probe 1 left
PROBE_K = 2.0
PROBE_CONE_DEG = 29.0
# Port roll angles seen from behind: 2 upper, 3 lower, 4 left, 5 right; port 1 central.
# Fixed per-probe port Cp offsets at zero angle (probes differ by 0.01-0.02 [Probe]).
PORT_CP_OFFSET = ((0.0, 0.012, -0.015, 0.018, -0.010), (0.0, -0.014, 0.010, -0.011, 0.016))
# Per-port cone-angle errors [deg] (machining), a fraction of the 29 deg.
PORT_CONE_ERROR_DEG = ((0.0, 0.4, -0.3, 0.2, -0.5), (0.0, -0.2, 0.5, -0.4, 0.3))
UPWASH_FRACTION = 0.10  # upwash at the boom tips about 10 % of alpha [Probe]
# Tubing lag tau by port [s] from dead volumes 5-100 mm^3 [Tube]; taps have short lines.
PROBE_TAU_S = ((0.004, 0.006, 0.009, 0.012, 0.016), (0.005, 0.007, 0.011, 0.014, 0.019))
TAP_TAU_S = (0.004, 0.005, 0.006, 0.004, 0.005, 0.006, 0.004)
TUBING_DELAY_S = 0.0009

# ---------------------------------------------------------------- wing taps (the paper's layout)
# (span y [m], chord x/c, surface +1 upper / -1 lower): ps0-ps3 near the tip, ps4-ps6 mid-span.
TAPS = (
    (0.50, 0.05, 1),
    (0.50, 0.50, 1),
    (0.50, 0.90, 1),
    (0.50, 0.05, -1),
    (0.25, 0.05, 1),
    (0.25, 0.50, 1),
    (0.25, 0.05, -1),
)
# NACA 0014 zero-lift Cp from linearized thickness theory with the Riegels factor [TAT],
# computed from the 4-digit thickness form at x/c = 0.05, 0.5, 0.9.
THICKNESS_CP = {0.05: -0.391, 0.50: -0.260, 0.90: 0.049}

# ---------------------------------------------------------------- servos [UMN], [Hobby]
# SERVO_LIMIT_DEG, SERVO_DELAY_S, SERVO_LAG_S, SERVO_RATE_DPS, SERVO_BACKLASH_DEG: the
# reference servos, defined once in tusk.allocation.servo (imported above)
SERVO_DEADBAND_DEG = 0.2

# ---------------------------------------------------------------- sensors and balance
# Pressure sensors: noise 0.5-1 Pa dominates at q = 30-120 Pa [Probe]; 14-bit over +-1250 Pa
# (a 5 inch H2O differential sensor) gives an LSB of about 0.15 Pa.
PRESSURE_NOISE_PA = 0.7
PRESSURE_LSB_PA = 0.15
# Six-axis balance (a small ATI-class transducer): resolution and noise of a few 0.01 N and
# a few 0.001 N m; the model on its sting has a first bending mode near 40 Hz.
BALANCE_NOISE = (0.03, 0.03, 0.04, 0.003, 0.004, 0.003)
BALANCE_MODE_HZ = 40.0
BALANCE_DAMPING = 0.5
BALANCE_SAMPLE_HZ = 1000.0

# ---------------------------------------------------------------- air
AIR_TEMP_C = 20.0
STATIC_PA = 101325.0

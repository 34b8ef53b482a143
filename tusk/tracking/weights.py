"""The tracking allocator's weights, by a rule stated from the airframe, never from tracking.

The allocator minimizes ||W (y_des - A - B u)||^2 + l1 ||u - u_prev||^2 + l0 ||u - u_trim||^2
(docs/allocation.md). The paper's W, l0, l1 are not published. Rule ``coefficients`` (the
tracking experiment's; docs/tracking.md gives the reasons):

- **W**: the error of each channel the four surfaces control, as an aerodynamic coefficient:
  1 / (q S) for Fz, 1 / (q S b) for Tx and Tz, 1 / (q S c) for Ty (C_Z, C_l, C_n, C_m), with q =
  rho0 V^2 / 2 at the set-up's tunnel speed. **Fx and Fy get weight 0**: no surface sets drag
  (the flaperons' linear effect on Fx is under 1/25 of theirs on Fz) and the one
  rudder makes side force and yaw moment in a fixed ratio, so a weight on Fy would spend the
  rudder on the sideslip's side force (C_Y,beta is 7 times C_n,beta) and leave the yaw moment
  worse than no rudder at all. Four weighted channels, four surfaces: in steady state, with no
  bound active, the allocation meets all four whatever the scale of W; W matters where a
  bound binds, and through its ratio to l1.
- **l1** = kappa * lambda0, lambda0 = trace(B0' W0' W0 B0) / n: the mean squared control power
  of the surfaces in coefficients per deg^2, with B0 the tunnel's own noise-free B at the
  reference condition (10 m/s, alpha = beta = 0, zero deflection, vane parked) and W0 the W at
  10 m/s. In a direction of control power lambda the command moves a fraction
  lambda / (lambda + l1) of the way to the unsmoothed optimum each tick, a first-order filter
  of time constant -dt / ln(l1 / (lambda + l1)). kappa = 1: half-way each tick at the mean power,
  dt / ln 2 = 1.44 ticks (14 ms at 100 Hz), faster than the servos' own 30 ms lag and 700 times
  faster than the 0.1 Hz target; the output's response to white noise in A(o) falls to
  sqrt(1/3) in RMS and sqrt(1/6) in successive differences.
- **l0**, per surface: 0.1 lambda0 on the flaperons, 1e-3 lambda0 on the elevator and the
  rudder. On the tail surfaces only for uniqueness (a model whose B loses rank: under 0.1 % of
  pull toward trim at the mean power). On the flaperons it keeps the loop through the
  observation stable: the wing taps (and the probes' upwash) see the flaperons, so A(o) moves
  with the command, while the one-step allocation takes A(o) as fixed and repeats the step
  u_k+1 = argmin ||W (y_des - A(o(u_k)) - B u)||^2 + ... each tick. Where the model's total
  control power (B and what the deflection does to A through o) is weak or inverted, as at
  high alpha with the flap strips near stall, that step runs away to the position bound and
  stays there; a pull toward trim l0 larger than the shortfall (l0 > (c - 1) lambda for a
  direction whose deflection A(o) takes back a share c of) stops it. The price is a steady
  pull of l0 / (lambda + l0) toward trim along the flaperons (4 % of the symmetric, lift
  direction; docs/controller.md, "Why l0 on the flaperons", has the measurements). The
  elevator and the rudder, which the wing taps do not see, keep the tiny l0: on the rudder's
  weak direction a pull of 0.1 lambda0 would leave half the yaw moment of a sideslip.

Since W scales with 1 / q(V) and B with q(V), W B is the same coefficient matrix at every speed
and so are the time constants. The weights are the same for every model. The controller
applies the rule at the airspeed it measures each tick (:class:`tusk.controller.ControllerSetup`).
``fixed`` keeps the allocation defaults: W = I, l0 = 1e-4, l1 = 1e-3 N^2/deg^2 (tusk.allocation);
``explicit`` takes W, l0, l1 as given.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..controller.setup import DEFAULT_KAPPA, DEFAULT_L0_REL, WEIGHT_RULES  # noqa: F401
from ..tunnel import params as P

REFERENCE_MPS = 10.0  # the training speed, in distribution (tusk.learning.comparison)
CONTROLLED = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])  # Fx, Fy out; Fz, Tx, Ty, Tz in
# coefficient normalization of each channel: S for forces, S b for roll and yaw, S c for pitch
# (span b 1.27 m, chord c 0.25 m, area S 0.3097 m^2: docs/references.md, "Airframe")
CHANNEL_AREA_M2 = P.WING_AREA_M2 * np.array([1.0, 1.0, 1.0, P.SPAN_M, P.CHORD_M, P.SPAN_M])


@lru_cache(maxsize=1)
def reference_control_power() -> dict:
    """The reference condition's B0 (6, 4) [N/deg, N m/deg], air density, W0 (6,), lambda0 and
    the control power and one-tick time constant of each direction at kappa = 1."""
    from .targets import reference_tunnel

    tunnel = reference_tunnel(REFERENCE_MPS)
    tunnel.reset()
    _, B0 = tunnel.true_affine_terms(aero_only=True)
    rho0 = float(tunnel.last["rho"][0])
    w0 = channel_weights(REFERENCE_MPS, rho0)
    Bw = w0[:, None] * B0
    lam0 = float(np.trace(Bw.T @ Bw) / B0.shape[1])
    eig = np.linalg.eigvalsh(Bw.T @ Bw) / lam0  # relative control power of each direction
    return {
        "speed_mps": REFERENCE_MPS,
        "rho_kgm3": rho0,
        "B0": B0.tolist(),
        "weights_ref": w0.tolist(),
        "lambda0": lam0,
        "relative_power": eig.tolist(),
        "time_constant_ticks": (-1.0 / np.log(1.0 / (1.0 + eig))).tolist(),
    }


def channel_weights(speed_mps: float, rho_kgm3: float) -> np.ndarray:
    """W (6,) of the coefficients rule at ``speed_mps`` [m/s]: 1 / (q S_i) on Fz, Tx, Ty, Tz,
    0 on Fx and Fy [1/N, 1/(N m)]."""
    q_pa = 0.5 * float(rho_kgm3) * float(speed_mps) ** 2
    return CONTROLLED / (q_pa * CHANNEL_AREA_M2)


def coefficient_weights(
    speed_mps: float, *, kappa: float = DEFAULT_KAPPA, l0_rel=DEFAULT_L0_REL
) -> tuple[np.ndarray, float | np.ndarray, float]:
    """(W (6,), l0 (a float, or (4,) for a per-surface ``l0_rel``), l1) of the coefficients
    rule at ``speed_mps`` (module docstring)."""
    ref = reference_control_power()
    w = channel_weights(speed_mps, ref["rho_kgm3"])
    l0 = np.asarray(l0_rel, dtype=float) * ref["lambda0"]  # a scalar or one per surface
    return w, (float(l0) if l0.ndim == 0 else l0), kappa * ref["lambda0"]

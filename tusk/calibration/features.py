"""Five-hole probe features, exactly as the paper defines them, and the way back to airspeed.

For the five port pressures p_1..p_5 of one sample (relative to static, [Pa]):

.. math::

    p_{max} = \\max_i p_i, \\quad p_{min} = \\min_i p_i, \\quad \\Delta p = p_{max} - p_{min},

    C_{p,i} = (p_{max} - p_i) / \\Delta p, \\qquad
    C_d = \\tfrac12 \\rho V^2 / \\Delta p = q / \\Delta p,

and back :math:`V = \\sqrt{2 \\Delta p C_d / \\rho}`. The Cp vector does not depend on the
dynamic pressure, so a calibration f(Cp) -> (Cd, alpha, beta) holds across speeds.

A spread :math:`\\Delta p` near zero (tunnel off, a blocked or disconnected port) makes every
feature meaningless; :func:`probe_features` either raises :class:`~tusk.errors.CalibrationError`
or, with ``on_low_dp="nan"``, returns NaN features for those rows and flags them in ``valid``.
It never divides by a tiny number silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CalibrationError, ConfigError, DimensionError

N_PORTS = 5
# Default smallest usable spread [Pa]. At the paper's slowest speed (7 m/s, q about 30 Pa) the
# spread is about half of q, about 15 Pa; sensor noise is 0.5-1 Pa (docs/references.md,
# "Five-hole probe").
MIN_DP_PA = 1.0
_ON_LOW = ("raise", "nan")


def as_pressures(pressures_pa, *, name: str = "pressures_pa") -> np.ndarray:
    """``pressures_pa`` as a float (N, 5) array (a single sample of 5 becomes (1, 5))."""
    p = np.asarray(pressures_pa, dtype=float)
    if p.ndim == 1 and p.shape[0] == N_PORTS:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != N_PORTS:
        raise DimensionError(f"{name} must have shape (N, 5) (ports 1..5), got {p.shape}")
    return p


@dataclass
class ProbeFeatures:
    """Features of N samples.

    Attributes
    ----------
    p_max_pa, p_min_pa, dp_pa : (N,) largest, smallest port pressure and their spread [Pa].
    cp : (N, 5) pressure coefficients Cp_i = (p_max - p_i) / dp (NaN where not ``valid``).
    valid : (N,) False where dp was below the threshold.
    """

    p_max_pa: np.ndarray
    p_min_pa: np.ndarray
    dp_pa: np.ndarray
    cp: np.ndarray
    valid: np.ndarray


def _check_low_dp(
    dp_pa: np.ndarray,
    min_dp_pa: float,
    on_low_dp: str,
    what: str = "port pressure spread dp = p_max - p_min",
) -> np.ndarray:
    if on_low_dp not in _ON_LOW:
        raise ConfigError("on_low_dp", f"{on_low_dp!r}; use one of {_ON_LOW}")
    valid = np.isfinite(dp_pa) & (dp_pa >= min_dp_pa)
    if on_low_dp == "raise" and not valid.all():
        rows = np.flatnonzero(~valid)
        shown = ", ".join(map(str, rows[:5])) + (", ..." if len(rows) > 5 else "")
        raise CalibrationError(
            f"{what} is below {min_dp_pa:g} Pa (or not finite) "
            f"in {len(rows)} of {len(dp_pa)} samples (rows {shown}, smallest "
            f"{np.nanmin(dp_pa):.3g} Pa): the tunnel is off or a port is blocked; drop those "
            "samples, or pass on_low_dp='nan' to get NaN for them"
        )
    return valid


def probe_features(
    pressures_pa, *, min_dp_pa: float = MIN_DP_PA, on_low_dp: str = "raise"
) -> ProbeFeatures:
    """Cp features of port pressures ``pressures_pa`` (N, 5) [Pa].

    Parameters
    ----------
    pressures_pa : (N, 5) port pressures, ports 1..5, relative to static [Pa].
    min_dp_pa : smallest usable spread p_max - p_min [Pa].
    on_low_dp : ``"raise"`` (default) raises :class:`~tusk.errors.CalibrationError` when a
        sample's spread is below ``min_dp_pa``; ``"nan"`` returns NaN Cp for it and flags it
        in ``valid``.
    """
    p = as_pressures(pressures_pa)
    p_max = p.max(axis=1)
    p_min = p.min(axis=1)
    dp = p_max - p_min
    valid = _check_low_dp(dp, min_dp_pa, on_low_dp)
    safe_dp = np.where(valid, dp, np.nan)
    cp = (p_max[:, None] - p) / safe_dp[:, None]
    return ProbeFeatures(p_max, p_min, dp, cp, valid)


def cd_from_q(q_pa, dp_pa) -> np.ndarray:
    """Cd = q / dp (q = 0.5 rho V^2 [Pa], dp = p_max - p_min [Pa])."""
    return np.asarray(q_pa, dtype=float) / np.asarray(dp_pa, dtype=float)


def q_from_cd(cd, dp_pa) -> np.ndarray:
    """Dynamic pressure q = Cd dp [Pa]."""
    return np.asarray(cd, dtype=float) * np.asarray(dp_pa, dtype=float)


def speed_from_q(q_pa, rho_kgm3) -> np.ndarray:
    """Airspeed V = sqrt(2 q / rho) [m/s]; NaN where q < 0 (no real speed)."""
    q = np.asarray(q_pa, dtype=float)
    rho = np.asarray(rho_kgm3, dtype=float)
    if np.any(rho <= 0):
        raise CalibrationError(f"air density must be positive, got min {np.min(rho):g} kg/m^3")
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.where(q >= 0, 2.0 * q / rho, np.nan))


def speed_from_cd(cd, dp_pa, rho_kgm3) -> np.ndarray:
    """V = sqrt(2 dp Cd / rho) [m/s]."""
    return speed_from_q(q_from_cd(cd, dp_pa), rho_kgm3)


def flow_angles_deg(theta_deg, phi_deg) -> tuple[np.ndarray, np.ndarray]:
    """Pitch-yaw from cone-roll angles: alpha = atan(tan th cos ph), beta = atan(tan th sin ph)."""
    th = np.radians(np.asarray(theta_deg, dtype=float))
    ph = np.radians(np.asarray(phi_deg, dtype=float))
    t = np.tan(th)
    return np.degrees(np.arctan(t * np.cos(ph))), np.degrees(np.arctan(t * np.sin(ph)))


def treaster_yocum(pressures_pa, *, min_dp_pa: float = MIN_DP_PA, on_low_dp: str = "raise"):
    """Treaster-Yocum coefficients of (N, 5) port pressures relative to static [Pa].

    With the centre port p_1 and the mean of the outer four pbar = (p_2 + p_3 + p_4 + p_5) / 4,
    D = p_1 - pbar:

    .. math::

        C_\\alpha = (p_3 - p_2) / D, \\quad C_\\beta = (p_5 - p_4) / D,
        \\quad C_t = (p_1 - p_t) / D, \\quad C_s = (p_1 - p_s) / D = p_1 / D,

    the last with p_s = 0 as the pressures are relative to static. (Treaster and Yocum, ISA
    Trans. 1979.) ``C_t`` needs the total pressure, so it is a fit target, not returned here.

    Returns
    -------
    c_alpha, c_beta, c_s, d_pa : (N,) arrays; ``d_pa`` is D [Pa]. The guard on D works like the
        one on dp in :func:`probe_features`.
    """
    p = as_pressures(pressures_pa)
    d = p[:, 0] - p[:, 1:].mean(axis=1)
    valid = _check_low_dp(d, min_dp_pa, on_low_dp, "centre minus outer mean D = p_1 - pbar")
    safe = np.where(valid, d, np.nan)
    return (p[:, 2] - p[:, 1]) / safe, (p[:, 4] - p[:, 3]) / safe, p[:, 0] / safe, d


def treaster_yocum_from_cp(cp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Treaster-Yocum coefficients from the Cp features alone (exact algebra).

    With p_i = p_max - Cp_i dp: p_3 - p_2 = dp (Cp_2 - Cp_3), p_5 - p_4 = dp (Cp_4 - Cp_5) and
    D = p_1 - pbar = dp E, E = mean(Cp_2..Cp_5) - Cp_1. So C_alpha = (Cp_2 - Cp_3) / E and
    C_beta = (Cp_4 - Cp_5) / E, the same numbers :func:`treaster_yocum` gives from pressures.

    Returns
    -------
    c_alpha, c_beta, e : (N,) arrays; ``e`` = D / dp (NaN rows of ``cp`` stay NaN).
    """
    cp = np.asarray(cp, dtype=float)
    e = cp[:, 1:].mean(axis=1) - cp[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (cp[:, 1] - cp[:, 2]) / e, (cp[:, 3] - cp[:, 4]) / e, e

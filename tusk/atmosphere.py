"""Air density from the ideal gas law.

Dry air, R = 287.05 J/(kg K) (ICAO Standard Atmosphere, Doc 7488). The humidity correction is
under 1 % at tunnel temperatures and is left out on purpose: the probes' own error is larger.
"""

from __future__ import annotations

import numpy as np

R_DRY_AIR_JKGK = 287.05  # [J/(kg K)], ICAO Doc 7488
KELVIN_OFFSET = 273.15  # [K] at 0 degC
TORR_PA = 101325.0 / 760.0  # [Pa] per Torr, exact by definition
SEA_LEVEL_DENSITY_KGM3 = 1.225  # [kg/m^3], ISA at 15 degC, 101325 Pa


def air_density_kgm3(static_pa, temp_c):
    """Density of dry air in [kg/m^3] from absolute static pressure [Pa] and temperature [degC].

    .. math:: \\rho = p / (R (T + 273.15))
    """
    static_pa = np.asarray(static_pa, dtype=float)
    temp_k = np.asarray(temp_c, dtype=float) + KELVIN_OFFSET
    return static_pa / (R_DRY_AIR_JKGK * temp_k)

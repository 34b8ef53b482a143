"""Five-hole probe calibration: pressures -> airspeed, angle of attack, sideslip.

- :func:`read_pcf`: Aeroprobe PCF calibration files (calibration and test points).
- :class:`ProbeCalibrator`: one probe, ``method="nn"`` (the paper's neural calibration on
  Cp features) or ``"polynomial"`` (the Treaster-Yocum baseline); scikit-learn contract.
- :class:`AircraftCalibration` / :func:`calibrate_campaign`: the aircraft's two probes,
  calibrated in vivo on a campaign's calibration runs; :func:`evaluate_campaign`.
- :func:`load_calibration`: reads either kind of saved calibration.
- :func:`probe_features`: the features p_max, p_min, dp, Cp_i (and Cd = q / dp).

Importing this package imports neither torch nor matplotlib.
"""

from .aircraft import (
    AircraftCalibration,
    calibrate_campaign,
    calibration_points,
    evaluate_campaign,
)
from .calibrator import ProbeCalibrator, ProbeEstimate
from .features import (
    ProbeFeatures,
    cd_from_q,
    flow_angles_deg,
    probe_features,
    q_from_cd,
    speed_from_cd,
    speed_from_q,
    treaster_yocum,
)
from .pcf import PcfFile, PcfFormatError, PcfWarning, ProbePoints, read_pcf
from .persistence import load_calibration, save_calibration

__all__ = [
    "AircraftCalibration",
    "PcfFile",
    "PcfFormatError",
    "PcfWarning",
    "ProbeCalibrator",
    "ProbeEstimate",
    "ProbeFeatures",
    "ProbePoints",
    "calibrate_campaign",
    "calibration_points",
    "cd_from_q",
    "evaluate_campaign",
    "flow_angles_deg",
    "load_calibration",
    "probe_features",
    "q_from_cd",
    "read_pcf",
    "save_calibration",
    "speed_from_cd",
    "speed_from_q",
    "treaster_yocum",
]

"""The observation o the wrench models see, from a run or from one onboard frame.

.. math::

    o = [V_0, \\alpha_0, \\beta_0, V_1, \\alpha_1, \\beta_1, p_{s0}, \\dots, p_{s6}]

V [m/s], alpha and beta [deg] of probe 0 (right wing tip) and probe 1 (left), from the probe
calibration; ps0..ps6 [Pa] the wing taps as recorded. The "w/o WS" models use the first six.

A calibration is any object with ``flow(pressures_pa, rho_kgm3) -> (N, 6)``: pressures (N, 10)
with columns in :data:`tusk.runs.PROBE_PORTS` order, density (N,) [kg/m^3], result
[V0, alpha0, beta0, V1, alpha1, beta1]. :class:`tusk.calibration.AircraftCalibration` is one.
"""

from __future__ import annotations

import numpy as np

from ..contract import FlowCalibration
from ..errors import CalibrationError, ConfigError, DimensionError, RunFormatError
from ..runs import CONTROLS, PROBE_PORTS, TAPS, WRENCH, Run, air_density
from .specs import N_FLOW, N_OBS

__all__ = ["FlowCalibration", "controls", "observation", "observation_frame", "wrench"]


def _flow(
    calibration: FlowCalibration,
    pressures_pa: np.ndarray,
    rho_kgm3: np.ndarray,
    where: str,
    invalid: str = "raise",
) -> np.ndarray:
    if calibration is None:
        raise CalibrationError(
            f"{where}: no probe calibration given; pass one (for example "
            "tusk.calibration.load_calibration(path)) or use a model file "
            "that carries its calibration"
        )
    flow = np.asarray(calibration.flow(pressures_pa, rho_kgm3), dtype=float)
    if flow.shape != (len(pressures_pa), N_FLOW):
        raise DimensionError(
            f"{where}: calibration {type(calibration).__name__}.flow returned "
            f"shape {flow.shape}, expected ({len(pressures_pa)}, {N_FLOW})"
        )
    bad = ~np.isfinite(flow).all(axis=1)
    if bad.any() and invalid == "raise":
        rows = np.flatnonzero(bad)
        raise CalibrationError(
            f"{where}: the probe calibration gives non-finite flow in "
            f"{len(rows)} of {len(flow)} samples (first at row {rows[0] + 1}); "
            "check the probe pressures there (tunnel off, blocked port, flow outside "
            "the calibrated range)"
        )
    return flow


def observation(
    run: Run,
    calibration: FlowCalibration,
    *,
    taps: bool = True,
    invalid: str = "raise",
    extra: tuple[str, ...] = (),
) -> np.ndarray:
    """The observation of every sample of ``run``: (N, 13), or (N, 6) with ``taps=False``, then
    the ``extra`` columns as recorded (a model trained with ``--inputs +COLUMN``).

    Parameters
    ----------
    run : a run with the probe port columns, the air density (a column, temperature and static
        pressure, or sidecar metadata; see :func:`tusk.runs.air_density`) and, with ``taps``, the
        wing tap columns.
    calibration : the probe calibration (see the module docstring).
    taps : include ps0..ps6.
    invalid : ``"raise"``: a sample without a flow estimate (the calibration gives NaN, as
        outside its calibrated range) raises; ``"nan"``: such rows are returned with NaN.

    Raises
    ------
    RunFormatError
        A needed column is missing (the message names it and the file).
    CalibrationError
        No calibration, or it gives non-finite flow.
    """
    run.require(PROBE_PORTS + (TAPS if taps else ()), "observation for the wrench model")
    missing = [c for c in extra if c not in run]
    if missing:
        raise RunFormatError(
            run.path,
            f"missing column {missing[0]}, an extra input of the wrench model (tusk train "
            f"--inputs +{missing[0]})",
            column=missing[0],
            fix=f"record '{missing[0]}' in every run, or use (or train) a model without it",
        )
    if invalid not in ("raise", "nan"):
        raise ConfigError("invalid", f"{invalid!r}; use 'raise' or 'nan'")
    flow = _flow(
        calibration, run.matrix(PROBE_PORTS), air_density(run), f"run '{run.name}'", invalid
    )
    parts = [flow, run.matrix(TAPS)] if taps else [flow]
    if extra:
        parts.append(run.matrix(tuple(extra)))
    return np.hstack(parts) if len(parts) > 1 else flow


def observation_frame(
    pressures_pa,
    taps_pa,
    rho_kgm3: float,
    calibration: FlowCalibration,
    *,
    taps: bool = True,
    invalid: str = "nan",
) -> np.ndarray:
    """The observation of one onboard frame: (13,), or (6,) with ``taps=False``.

    Parameters
    ----------
    pressures_pa : (10,) probe port pressures [Pa] in :data:`tusk.runs.PROBE_PORTS` order.
    taps_pa : (7,) wing tap pressures ps0..ps6 [Pa] (ignored with ``taps=False``; may be None).
    rho_kgm3 : air density [kg/m^3].
    calibration : the probe calibration; its ``flow_one(pressures (10,), rho)`` is used when it
        has one (a calibration's single-sample fast path), else ``flow``.
    invalid : ``"nan"`` (default): a frame without a flow estimate gives NaN flow entries, so
        the onboard loop does not raise (``tusk.allocation.Allocator.step`` answers a NaN
        observation with a safe command); ``"raise"``: raise :class:`CalibrationError`.
    """
    if len(pressures_pa) != len(PROBE_PORTS):
        raise DimensionError(
            f"pressures_pa must hold {len(PROBE_PORTS)} values, got {len(pressures_pa)}"
        )
    one = getattr(calibration, "flow_one", None)  # a calibration's own single-sample path
    # the frame as it comes (a tuple from the wire): the fast path converts only what it uses
    flow = None if one is None else one(pressures_pa, float(rho_kgm3))
    if (
        flow is None
        or flow.shape != (N_FLOW,)
        or (invalid == "raise" and not np.isfinite(flow).all())
    ):
        p = np.asarray(pressures_pa, dtype=float).reshape(1, -1)
        flow = _flow(calibration, p, np.array([float(rho_kgm3)]), "onboard frame", invalid)[0]
    if not taps:
        return flow
    t = np.asarray(taps_pa, dtype=float).ravel()
    if t.shape != (len(TAPS),):
        raise DimensionError(f"taps_pa must hold {len(TAPS)} values, got shape {t.shape}")
    out = np.empty(N_OBS)
    out[:N_FLOW] = flow
    out[N_FLOW:] = t
    return out


def missing_frame_channel(model_name: str, column: str, where: str = "") -> ConfigError:
    """The error of a model that reads a channel an onboard frame does not carry (``where``:
    the model's file, named first)."""
    return ConfigError(
        where or column,
        f"model '{model_name}' reads the channel '{column}', which the onboard sensor frame "
        "does not carry (it holds the probe ports and the wing taps); give the frame that "
        "channel (observation_frame(..., extra={column: value})), or fly a model trained "
        "without it",
    )


def controls(run: Run) -> np.ndarray:
    """The commanded deflections u = [d_la, d_ra, d_el, d_ru] of every sample, (N, 4) [deg]."""
    return run.matrix(CONTROLS)


def wrench(run: Run) -> np.ndarray:
    """The measured wrench y = [Fx, Fy, Fz, Tx, Ty, Tz] of every sample, (N, 6) [N, N m]."""
    return run.matrix(WRENCH)

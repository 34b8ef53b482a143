"""The model contract: every model kind offers the protocols of tusk.contract."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.contract import FrameModel, WrenchModelContract, measured_speed_mps

pytest.importorskip("torch")

from .test_learning_models import random_model  # noqa: E402


def test_a_trained_model_and_the_oracle_satisfy_the_frame_contract():
    from tusk.tracking.oracle import TunnelOracle
    from tusk.tunnel import VirtualTunnel

    model = random_model("affine-sym")
    assert isinstance(model, WrenchModelContract) and isinstance(model, FrameModel)
    oracle = TunnelOracle(VirtualTunnel(seed=0, speed_mps=12.0))
    assert isinstance(oracle, FrameModel)
    assert oracle.airspeed_mps() == 12.0


def test_measured_speed_is_the_mean_probe_speed_and_nan_without_flow():
    o = np.array([10.0, 1.0, 0.0, 12.0, -1.0, 0.0])
    assert measured_speed_mps(o) == 11.0
    assert np.isnan(measured_speed_mps(np.full(6, np.nan)))
    assert np.isnan(measured_speed_mps(np.array([-1.0, 0, 0, -1.0, 0, 0])))  # not a flow
    assert np.isnan(measured_speed_mps(np.full(1, np.nan)))  # the controller's bad-frame o
    model = random_model("affine-sym")
    assert model.airspeed_mps(np.r_[o, np.zeros(7)]) == 11.0


def test_flow_and_predict_run_are_the_calibrated_probes_and_predict_along_the_run():
    from tusk.learning.synthetic import LinearProbeCalibration, synthetic_run
    from tusk.runs import CONTROLS, DENSITY, PROBE_PORTS

    model = random_model("affine-sym")
    model.calibration = LinearProbeCalibration()
    run = synthetic_run(np.random.default_rng(0), speed_mps=10.0, role="validation", name="v")
    p, rho = run.matrix(PROBE_PORTS), run[DENSITY]
    np.testing.assert_array_equal(model.flow(p, rho), model.calibration.flow(p, rho))
    o = model.observation(run)
    np.testing.assert_array_equal(model.predict_run(run), model.predict(o, run.matrix(CONTROLS)))
    speed = model.airspeed_mps(o[0])
    assert 9.0 < speed < 11.0  # the synthetic run flies at 10 m/s

"""The diagnosis closes the loop: runs recorded with servo lag are diagnosed, and a tracking
set-up is flown again through the lag-aware command built from the estimate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

tunnel = pytest.importorskip("tusk.tunnel")
tracking = pytest.importorskip("tusk.tracking")

from tusk import runs  # noqa: E402
from tusk.residuals import LinearAffineModel  # noqa: E402
from tusk.residuals.closing import diagnosis_section  # noqa: E402

pytestmark = pytest.mark.slow


def test_diagnosis_section_and_tracking_before_after(tmp_path):
    cfg = tunnel.TunnelConfig.preset("clean").with_effect("actuator-dynamics", 1.0)
    specs = tunnel.paper_specs()
    train = [dataclasses.replace(s, duration_s=30.0) for s in specs if s.role == "training"][:2]
    val = [dataclasses.replace(s, duration_s=15.0) for s in specs if s.role == "validation"][:6]
    model = LinearAffineModel().fit([tunnel.simulate_run(s, cfg, 0) for s in train])
    recorded = [tunnel.simulate_run(s, cfg, 0) for s in val]
    setup = tracking.truncated(
        tunnel.simulate_run(next(s for s in specs if s.role == "tracking"), cfg, 0), 6.0
    )
    out = diagnosis_section(
        model,
        recorded,
        tmp_path / "diagnosis",
        setups=[setup],
        config=cfg,
        tracking_model="oracle",
    )
    assert out["payload"]["verdict"] == "actuator-dynamics"
    assert "## Diagnosis" in out["markdown"] and "then with the augmented model" in out["markdown"]
    assert (tmp_path / "diagnosis" / "report.md").is_file()
    before, after = out["tracking"]["before"]["overall"], out["tracking"]["after"]["overall"]
    assert np.isfinite([before["rmse"], after["rmse"]]).all()
    assert out["tracking"]["servo"] == out["payload"]["servo"]
    assert out["payload"]["final_verdict"] == "none"


def test_lag_aware_commands_stay_within_the_allocator_limits():
    from tusk.residuals import ServoModel
    from tusk.residuals.closing import lag_aware_filter

    setup = tracking.truncated(
        tunnel.simulate_run(
            next(s for s in tunnel.paper_specs() if s.role == "tracking"),
            tunnel.TunnelConfig.preset("clean"),
            0,
        ),
        2.0,
    )
    f = lag_aware_filter(ServoModel(0.02, 0.05), setup)
    f.reset(np.zeros(4))
    wanted = np.vstack([np.zeros((5, 4)), np.full((50, 4), 24.0)])
    commands = np.array([f.step(w) for w in wanted])
    assert commands.max() <= 25.0 and commands[5:10].max() > 24.0  # leads, within the limit
    assert setup[runs.TIME][1] - setup[runs.TIME][0] == pytest.approx(f.dt_s)

"""In-vivo calibration on the virtual tunnel's calibration runs (the `paper` campaign, quick)."""

from __future__ import annotations

import pytest

from tusk import runs
from tusk.calibration import calibrate_campaign, evaluate_campaign

tunnel = pytest.importorskip(
    "tusk.tunnel", reason="the virtual tunnel (tusk.tunnel) is not installed"
)


@pytest.fixture(scope="module")
def campaign():
    """The calibration runs of the quick `paper` campaign, as simulate_campaign makes them."""
    specs = [s for s in tunnel.paper_specs(quick=True) if s.role == "calibration"]
    config = tunnel.TunnelConfig.coerce(None)
    return runs.Campaign(
        "paper-quick-calibration", [tunnel.simulate_run(s, config, 0) for s in specs]
    )


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nn", "polynomial"])
def test_tunnel_targets_and_gust(campaign, method):
    cal = calibrate_campaign(campaign, method=method, seed=0)
    ev = evaluate_campaign(cal, campaign)
    for probe in ("probe0", "probe1"):
        clean = ev["clean"].stats[probe]["points"]
        # issue 3's targets on held-out grid points without gust, noise on
        assert clean["speed_rms_pct"] < 1.0, clean
        assert clean["alpha_rms_deg"] < 0.3 and clean["beta_rms_deg"] < 0.3, clean
    # the gust disturbs probe 0, next to the vane, far more than probe 1
    g0, g1 = ev["gust"].stats["probe0"]["points"], ev["gust"].stats["probe1"]["points"]
    assert g0["speed_rms_pct"] > 5 * g1["speed_rms_pct"]
    assert g0["beta_rms_deg"] > 3 * g1["beta_rms_deg"]

"""The materiality rule of the diagnosis: aggregate or one channel's share, with the channels
where every airframe has the effect left out of the per-channel rule."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.residuals import Settings
from tusk.residuals.candidates.common import MODEL_TERM, Finding
from tusk.residuals.candidates.nonlinear import DRAG_CHANNELS
from tusk.residuals.diagnose import p_threshold, significant
from tusk.runs import WRENCH


def finding(share, per_channel, *, p=0.001, p_channel=0.001, immaterial=()):
    return Finding(
        "control-nonlinearity",
        MODEL_TERM,
        share,
        np.asarray(per_channel, float),
        p,
        np.zeros(300),
        {},
        np.zeros((1, 6)),
        {},
        p_channel=p_channel,
        immaterial_channels=immaterial,
    )


S = Settings()  # min_share 0.10, alpha 0.05
M = 7  # families in the first step


def test_one_channel_share_makes_a_finding_material():
    f = finding(0.05, [0.0, 0.0, 0.25, 0.02, 0.0, 0.0])
    assert significant(f, M, S)
    assert not significant(finding(0.05, [0.0, 0.0, 0.08, 0.02, 0.0, 0.0]), M, S)


@pytest.mark.parametrize("channel", DRAG_CHANNELS)
def test_drag_channels_alone_do_not_make_an_even_nonlinearity_material(channel):
    shares = [0.02] * 6
    shares[channel] = 0.286  # the clean tunnel's own deflection drag on Fx
    assert significant(finding(0.06, shares), M, S)  # without the rule it would pass
    assert not significant(finding(0.06, shares, immaterial=DRAG_CHANNELS), M, S)
    # the aggregate share still counts, and so do the lift and moment channels
    assert significant(finding(0.12, shares, immaterial=DRAG_CHANNELS), M, S)
    shares[WRENCH.index("Fz_n")] = 0.15
    assert significant(finding(0.06, shares, immaterial=DRAG_CHANNELS), M, S)


def test_drag_channels_are_fx_and_tz():
    assert tuple(WRENCH[i] for i in DRAG_CHANNELS) == ("Fx_n", "Tz_nm")


def test_two_statistics_per_family_halve_the_p_threshold():
    assert p_threshold(finding(0.2, [0.2] * 6), M, S) == pytest.approx(S.alpha / (2 * M))
    assert p_threshold(finding(0.2, [0.2] * 6, p_channel=None), M, S) == pytest.approx(S.alpha / M)
    assert not significant(finding(0.3, [0.3] * 6, p=0.004, p_channel=0.004), M, S)

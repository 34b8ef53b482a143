"""The design card's promise, literally: every installed backend, fed a trained Affine Sym model's
A(o), B(o) along validation runs (not random matrices), returns the closed-form solution where
no bound is active and the exact reference (``box``) where one is."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import available_backends, make_backend
from tusk.allocation.bench import closed_form_where_free
from tusk.allocation.family import problem_set_from_terms
from tusk.allocation.solve import classify

from .test_allocation_backends import rel_err, tolerance

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def model_terms():
    from tusk.learning import TrainConfig, fit
    from tusk.learning.synthetic import LinearProbeCalibration, synthetic_campaign

    campaign = synthetic_campaign(seed=4, n_training=3, duration_s=6.0, rate_hz=25.0)
    model = fit(
        campaign,
        "affine-sym",
        calibration=LinearProbeCalibration(),
        seed=0,
        quiet=True,
        config=TrainConfig(width=16, max_epochs=20, patience=5),
    )
    runs = campaign.by_role("validation")
    assert runs and model.name == "affine-sym"
    o = np.concatenate([model.observation(r) for r in runs])
    o = o[np.linspace(0, len(o) - 1, 300).astype(int)]
    A, B = model.affine_terms(o)
    return problem_set_from_terms(A, B, seed=2, source="affine-sym along validation runs")


@pytest.mark.parametrize("name", available_backends())
def test_every_backend_on_model_terms_is_the_closed_form_when_free_and_box_when_bound(
    name, model_terms
):
    qps = model_terms.qps()
    box = make_backend("box", 4)
    exact = [box.solve(qp).u for qp in qps]
    free = closed_form_where_free(qps)
    bound = [i for i in range(len(qps)) if i not in free]
    assert len(free) >= 50 and len(bound) >= 50  # both cases, many times
    backend = make_backend(name, 4)
    tol = tolerance(name)
    for i, qp in enumerate(qps):
        sol = classify(qp, backend.solve(qp), name, 0.0)
        if name == "closed-form" and i not in free:
            continue  # the unconstrained closed form is only claimed where nothing binds
        if name == "closed-form-clip" and i not in free:
            continue  # clipping is not the constrained optimum
        ref = free[i] if i in free else exact[i]
        assert rel_err(sol.u, ref) <= tol, (name, i, "free" if i in free else "bound")

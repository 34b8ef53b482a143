"""AllocationProblem: checks that name the field, the standard form, the rate-box policy."""

from __future__ import annotations

import numpy as np
import pytest

from tusk.allocation import (
    ActuatorLimits,
    AllocationProblem,
    BackendNotFound,
    available_backends,
    build_allocation_problem,
    make_backend,
    solve_allocation,
)
from tusk.allocation.problem import affine_terms_at, rate_box
from tusk.errors import AllocationError

B = np.vstack([np.eye(4), np.zeros((2, 4))])


def make(**changes):
    fields = {"A": np.zeros(6), "B": B, "y_des": np.ones(6), "lb": -25, "ub": 25}
    fields.update(changes)
    return AllocationProblem(**fields)


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"A": np.zeros(5)}, "A"),
        ({"B": np.zeros((6,))}, "B"),
        ({"y_des": [1, 2, np.nan, 0, 0, 0]}, "y_des"),
        ({"u_prev": np.zeros(3)}, "u_prev"),
        ({"u_trim": [0, 0, np.inf, 0]}, "u_trim"),
        ({"W": np.ones((6, 5))}, "W"),
        ({"l0": -1.0}, "l0"),
        ({"l1": np.nan}, "l1"),
        ({"l0": 0.0, "l1": 0.0}, "l0, l1"),
        ({"lb": [0, 0, 0, 30]}, "lb"),
        ({"rate": -1.0, "dt": 0.01}, "rate"),
        ({"rate": 150.0}, "dt"),
        ({"rate": 150.0, "dt": -0.01}, "dt"),
        ({"G": np.ones((1, 4))}, "G, h"),
        ({"G": np.ones((1, 3)), "h": [1.0]}, "G"),
        ({"B": np.full((6, 4), "x")}, "B"),
    ],
)
def test_validation_errors_name_the_field(changes, field):
    with pytest.raises(AllocationError) as info:
        make(**changes)
    assert str(info.value).startswith(field)
    assert isinstance(info.value, ValueError)  # callers can catch the builtin


def test_standard_form_has_the_objective_s_minimizer_and_differences():
    rng = np.random.default_rng(0)
    p = AllocationProblem(
        A=rng.normal(size=6),
        B=rng.normal(size=(6, 4)),
        y_des=rng.normal(size=6),
        u_prev=rng.normal(size=4),
        u_trim=rng.normal(size=4),
        W=rng.uniform(0.5, 2, 6),
        l0=0.1,
        l1=0.2,
    )
    qp = p.to_qp()
    q = lambda u: 0.5 * u @ qp.H @ u - qp.f @ u  # noqa: E731
    u1, u2 = rng.normal(size=4), rng.normal(size=4)
    # J = 2 q + const: differences match exactly up to rounding
    assert np.isclose(p.objective(u1) - p.objective(u2), 2 * (q(u1) - q(u2)), rtol=1e-10)
    u_star = p.closed_form()
    assert np.allclose(qp.H @ u_star, qp.f)
    W = np.diag(p.W)
    grad = (
        -2 * p.B.T @ W.T @ W @ (p.y_des - p.A - p.B @ u_star)
        + 2 * p.l1 * (u_star - p.u_prev)
        + 2 * p.l0 * (u_star - p.u_trim)
    )
    assert np.max(np.abs(grad)) < 1e-10


def test_weight_matrix_and_diagonal_weights_agree():
    w = np.array([1, 2, 3, 0.5, 1, 1.5])
    p1, p2 = make(W=w), make(W=np.diag(w))
    assert np.allclose(p1.to_qp().H, p2.to_qp().H) and np.allclose(p1.to_qp().f, p2.to_qp().f)


def test_rate_box_policy():
    u_prev = np.array([0.0, 24.0, 40.0, -40.0, 25.5])
    lo, hi, rec = rate_box(u_prev, -25.0, 25.0, np.full(5, 1.5))
    assert lo.tolist() == [-1.5, 22.5, 38.5, -38.5, 24.0]
    assert hi.tolist() == [1.5, 25.0, 38.5, -38.5, 25.0]
    assert rec.tolist() == [False, False, True, True, False]
    # dt = 0: the command holds; no rate limit: just the position limits
    lo, hi, rec = rate_box(u_prev, -25.0, 25.0, np.zeros(5))
    assert np.array_equal(lo, np.where(rec, u_prev, np.maximum(u_prev, -25))) and rec[2]
    lo, hi, rec = rate_box(u_prev, -25.0, 25.0, np.full(5, np.inf))
    assert lo.tolist() == [-25.0] * 5 and hi.tolist() == [25.0] * 5 and rec is None


def test_infinite_rate_needs_no_dt_and_defaults_are_unlimited():
    p = AllocationProblem(A=np.zeros(6), B=B, y_des=np.full(6, 100.0))
    sol = solve_allocation(p)
    assert sol.status == "optimal" and np.all(sol.u > 99)


def test_limits_coercion():
    assert ActuatorLimits.coerce(None) == ActuatorLimits(-25.0, 25.0, 150.0)
    assert ActuatorLimits.coerce({"lb": -10}).lb == -10
    with pytest.raises(AllocationError, match="unknown keys"):
        ActuatorLimits.coerce({"lower": -10})


class _Model:
    """A model whose terms depend on o; batched like a learned model, or not."""

    def __init__(self, batched: bool):
        self.batched = batched
        self.calls = []

    def affine_terms(self, o):
        self.calls.append(np.shape(o))
        A = np.full(6, float(np.sum(o)))
        Bm = B * (1.0 + 0.1 * float(np.sum(o)))
        return (A[None], Bm[None]) if self.batched else (A, Bm)


@pytest.mark.parametrize("batched", [True, False])
def test_affine_terms_at_one_observation(batched):
    model = _Model(batched)
    A, Bm = affine_terms_at(model, np.arange(13.0))
    assert model.calls == [(13,)]  # called with o as given
    assert A.shape == (6,) and Bm.shape == (6, 4) and A[0] == 78.0
    A2, B2 = affine_terms_at(model, np.arange(13.0)[None])  # a batch of one works too
    assert np.array_equal(A2, A) and np.array_equal(B2, Bm)


def test_affine_terms_bad_shapes_and_build_problem():
    class Bad:
        def affine_terms(self, o):
            return np.zeros((2, 6)), np.zeros((2, 6, 4))

    with pytest.raises(AllocationError, match="affine_terms"):
        affine_terms_at(Bad(), np.zeros(13))
    p = build_allocation_problem(_Model(True), np.zeros(13), np.ones(6), dt=0.01)
    assert p.ub.tolist() == [25.0] * 4 and p.rate.tolist() == [150.0] * 4


def test_backend_registry_errors():
    with pytest.raises(BackendNotFound, match=r"unknown allocation backend 'nope'.*'box'"):
        make_backend("nope", 4)
    with pytest.raises(BackendNotFound, match="qpsolvers:"):
        make_backend("qpsolvers", 4)
    with pytest.raises(AllocationError, match="unknown options"):
        make_backend("box", 4, eps=1e-3)
    assert available_backends()[:3] == ["closed-form", "closed-form-clip", "box"]


def test_missing_library_names_the_extra(monkeypatch):
    from tusk.allocation import backends

    real = backends._installed
    monkeypatch.setattr(backends, "_installed", lambda pkg: pkg != "osqp" and real(pkg))
    with pytest.raises(BackendNotFound, match=r"needs 'osqp'.*tusk-control\[osqp\]"):
        make_backend("osqp", 4)


def test_casadi_hpipm_is_refused_with_the_reason():
    pytest.importorskip("casadi")
    with pytest.raises(BackendNotFound, match="hpipm"):
        make_backend("casadi:hpipm", 4)


def test_import_stays_light():
    import subprocess
    import sys

    code = (
        "import sys, tusk.allocation; "
        "print(sorted(m for m in ('torch', 'cvxpy', 'casadi', 'qpsolvers', 'osqp', "
        "'tusk.learning') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"


def test_save_and_replay(tmp_path):
    problem = make(
        u_prev=[1, 2, 3, 4], W=np.arange(1.0, 7.0), rate=150, dt=0.01, G=np.ones((1, 4)), h=[2.0]
    )
    path = problem.save(tmp_path / "tick.safetensors")
    again = AllocationProblem.load(path)
    for name in ("A", "B", "y_des", "u_prev", "u_trim", "W", "lb", "ub", "rate", "G", "h"):
        assert np.array_equal(getattr(again, name), getattr(problem, name)), name
    assert (again.l0, again.l1, again.dt) == (problem.l0, problem.l1, problem.dt)

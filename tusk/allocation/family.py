"""Problem sets for benchmarks and tests: a documented random family, or targets for given terms.

The random family ``tusk-random-1`` (:func:`random_family`) is the default of
``tusk allocate bench``. Each problem has the reference airframe's structure and a target that
makes bounds inactive or active in known proportions:

- ``B`` (6 x 4, per deg; columns left flaperon, right flaperon, elevator, rudder) from the Ultra
  Stick 25e control derivatives (docs/references.md, "Airframe"; per-side flaperon CL 0.608,
  Cl 0.117, Cn 0.039, Cm 0.047 per rad; CL_de 0.0983, Cm_de -0.849; CY_dr 0.191, Cl_dr 0.0115,
  Cn_dr -0.181) at a dynamic pressure for 7-14 m/s, signs per the tusk conventions, each entry
  scaled by ``1 + 0.2 N(0, 1)`` plus a 2 % fill, so every problem differs and B has full rank;
- ``A`` a plausible zero-deflection wrench (lift and drag at alpha in -5..10 deg);
- ``u_prev`` uniform in +-20 deg; a per-problem target deflection ``u_t`` by class, a third
  each: *inside* (within the rate box, ``dt = 0.01`` s: no bound active), *rate*
  (2-6 rate steps away, ``dt = 0.01`` s: rate bounds active), *position* (targets at 26-45 deg,
  ``u_prev`` at 15-24 deg on that side, ``dt = 0.05`` s: position bounds active); in the last
  two, each actuator is pushed with probability 1/2 (at least one), the others stay inside;
- ``y_des = A + B u_t`` plus, outside the *inside* class, a wrench error of 5 % of ``|B u_t|``
  that no deflection can meet;
- limits +-25 deg and 150 deg/s (the reference servos), ``l0 = 1e-4``, ``l1 = 1e-3``, ``W = 1``.

:func:`problem_set_from_terms` applies the same target recipe to given ``(A, B)`` sequences,
for example a model's terms along a tracking run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import AllocationError
from .problem import DEFAULT_L0, DEFAULT_L1, AllocationProblem, AllocationQP
from .servo import SERVO_LIMIT_DEG, SERVO_RATE_DPS

FAMILY = "tusk-random-1"
_RHO = 1.2  # air density [kg/m^3]
_S, _B_SPAN, _C = 0.3097, 1.27, 0.25  # wing area [m^2], span [m], mean chord [m] (REFERENCES)
_PER_DEG = np.pi / 180.0
CLASSES = ("inside", "rate", "position")


def airframe_B(q_pa: float) -> np.ndarray:
    """Control effectiveness (6, 4) per deg at dynamic pressure ``q_pa`` [Pa] (FRD body axes).

    Columns: d_la (TE down), d_ra (TE up), d_el (TE down), d_ru (TE left); a positive command on
    either flaperon rolls right wing down (the conventions of tusk.runs).
    """
    qS, qSb, qSc = q_pa * _S, q_pa * _S * _B_SPAN, q_pa * _S * _C
    B = np.zeros((6, 4))
    # flaperons (each side): lift (Fz = -L), roll, adverse yaw, pitch, a little drag
    B[:, 0] = [-0.02 * qS, 0.0, -0.608 * qS, 0.117 * qSb, 0.047 * qSc, -0.039 * qSb]
    B[:, 1] = [0.02 * qS, 0.0, 0.608 * qS, 0.117 * qSb, -0.047 * qSc, -0.039 * qSb]
    B[:, 2] = [-0.01 * qS, 0.0, -0.0983 * qS, 0.0, -0.849 * qSc, 0.0]
    B[:, 3] = [-0.01 * qS, 0.191 * qS, 0.0, 0.0115 * qSb, 0.0, -0.181 * qSb]
    return B * _PER_DEG


@dataclass(frozen=True, eq=False)
class ProblemSet:
    """N allocation problems with shared limits and weights (arrays, problem axis first)."""

    A: np.ndarray  # (N, k)
    B: np.ndarray  # (N, k, n)
    y_des: np.ndarray  # (N, k)
    u_prev: np.ndarray  # (N, n)
    dt: np.ndarray  # (N,)
    lb: float = -SERVO_LIMIT_DEG
    ub: float = SERVO_LIMIT_DEG
    rate: float = SERVO_RATE_DPS
    l0: float = DEFAULT_L0
    l1: float = DEFAULT_L1
    kind: np.ndarray | None = None  # (N,) class names, when known
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.A.shape[0]

    def problem(self, i: int) -> AllocationProblem:
        """Problem ``i`` as an :class:`AllocationProblem`."""
        return AllocationProblem(
            A=self.A[i],
            B=self.B[i],
            y_des=self.y_des[i],
            u_prev=self.u_prev[i],
            l0=self.l0,
            l1=self.l1,
            lb=self.lb,
            ub=self.ub,
            rate=self.rate,
            dt=float(self.dt[i]),
        )

    def qps(self) -> list[AllocationQP]:
        """Every problem in standard form (built once, shared by all backends of a benchmark)."""
        return [self.problem(i).to_qp() for i in range(len(self))]

    def batch_kwargs(self) -> dict:
        """Keyword arguments for :func:`~tusk.allocation.allocate_batch`."""
        return {
            "A": self.A,
            "B": self.B,
            "y_des": self.y_des,
            "u_prev": self.u_prev,
            "l0": self.l0,
            "l1": self.l1,
            "lb": self.lb,
            "ub": self.ub,
            "rate": self.rate,
            "dt": self.dt,
        }


def problem_set_from_terms(
    A,
    B,
    *,
    seed: int = 0,
    lb: float = -SERVO_LIMIT_DEG,
    ub: float = SERVO_LIMIT_DEG,
    rate: float = SERVO_RATE_DPS,
    l0: float = DEFAULT_L0,
    l1: float = DEFAULT_L1,
    source: str = "terms",
) -> ProblemSet:
    """Targets and previous commands, by this module's recipe, for given terms.

    ``A`` (N, k) and ``B`` (N, k, n) are sequences of terms (e.g. a model's ``affine_terms``
    along a run); problems cycle through the three classes inside/rate/position.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or B.ndim != 3 or B.shape[:2] != A.shape:
        raise AllocationError(f"terms: A {A.shape}, B {B.shape}; expected (N, k), (N, k, n)")
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        raise AllocationError("terms: non-finite values in A or B")
    rng = np.random.default_rng(seed)
    N, _, n = B.shape
    kind = np.array(CLASSES)[np.arange(N) % 3]
    u_prev = rng.uniform(-20.0, 20.0, (N, n))
    dt = np.where(kind == "position", 0.05, 0.01)
    step = rate * dt[:, None]
    sign = rng.choice([-1.0, 1.0], (N, n))
    inside = u_prev + rng.uniform(-0.8, 0.8, (N, n)) * step
    near = np.clip(u_prev + sign * rng.uniform(2.0, 6.0, (N, n)) * step, lb + 1.0, ub - 1.0)
    far = sign * rng.uniform(26.0, 45.0, (N, n))
    # outside the inside class, each actuator is pushed with probability 1/2 (at least one)
    pushed = rng.random((N, n)) < 0.5
    pushed[np.arange(N), rng.integers(0, n, N)] = True
    u_t = np.where((kind == "rate")[:, None] & pushed, near, inside)
    u_t = np.where((kind == "position")[:, None] & pushed, far, u_t)
    pos = kind == "position"
    u_prev[pos] = sign[pos] * rng.uniform(15.0, 24.0, (int(pos.sum()), n))
    y_reach = np.einsum("nkj,nj->nk", B, u_t)
    scale = np.linalg.norm(y_reach, axis=1, keepdims=True) / np.sqrt(A.shape[1])
    error = 0.05 * scale * rng.normal(size=A.shape) * (kind != "inside")[:, None]
    return ProblemSet(
        A=A,
        B=B,
        y_des=A + y_reach + error,
        u_prev=u_prev,
        dt=dt,
        lb=lb,
        ub=ub,
        rate=rate,
        l0=l0,
        l1=l1,
        kind=kind,
        meta={"family": FAMILY if source == FAMILY else source, "seed": seed},
    )


def random_family(n_problems: int, *, seed: int = 0) -> ProblemSet:
    """The ``tusk-random-1`` family (module doc): ``n_problems`` problems from ``seed``."""
    if n_problems < 1:
        raise AllocationError(f"n_problems: {n_problems}, need at least 1")
    rng = np.random.default_rng(seed)
    V = rng.uniform(7.0, 14.0, n_problems)  # airspeed [m/s]
    q = 0.5 * _RHO * V**2
    base = np.stack([airframe_B(qi) for qi in q])
    scale = np.abs(base).max(axis=(1, 2), keepdims=True)
    B = base * (1.0 + 0.2 * rng.normal(size=base.shape)) + 0.02 * scale * rng.normal(
        size=base.shape
    )
    alpha = np.radians(rng.uniform(-5.0, 10.0, n_problems))
    lift = q * _S * (0.1086 + 4.58 * alpha)  # CL0 + CL_alpha alpha [N]
    drag = q * _S * (0.0434 + 0.0815 * (0.1086 + 4.58 * alpha - 0.23) ** 2)
    A = np.zeros((n_problems, 6))
    A[:, 0], A[:, 2] = -drag, -lift
    A[:, 4] = q * _S * _C * (-0.0278 - 0.723 * alpha)  # Cm0 + Cm_alpha alpha [N m]
    ps = problem_set_from_terms(A, B, seed=seed + 1, source=FAMILY)
    ps.meta.update({"n_problems": n_problems, "seed": seed})
    return ps

"""Numpy evaluation of a trained wrench model, for the onboard loop: no torch needed.

The normalization is folded into the weights once (first layer: ``W / o_scale`` and
``b - W o_mean / o_scale``; output layer: rows times ``y_scale`` and, for B, over ``u_scale``),
the weights are stored transposed and contiguous in float64, and the single-sample path reuses
preallocated buffers, so one call is a few small matmuls in place. The results equal the torch
network's to float32 rounding (checked by the tests within 1e-5 relative).

For an affine model ``affine_terms`` is exact; for an unstructured one it is the linearization at
``u0`` by forward-mode differentiation through the tanh layers:
``J_1 = diag(1 - h_1^2) W_1u``, ``J_l = diag(1 - h_l^2) W_l J_{l-1}``, ``B = W_out J``,
``A = F(o, u0) - B u0``.

With ``scaling="dynamic-pressure"`` (:mod:`tusk.learning.scaling`) the folded network takes the
scaled observation o~ and every output (A, B, y) is multiplied by V_r^2; the single-sample path
scales o in a preallocated buffer with the same floating-point operations as
:func:`~tusk.learning.scaling.scale_observation`, and a sample without a usable V_r gives NaN.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .scaling import V0_COL, V1_COL, scale_observation
from .specs import N_FLOW, N_U, N_Y, check_scaling


def _layers(weights: dict, prefix: str = "hidden") -> list[tuple[np.ndarray, np.ndarray]]:
    out, i = [], 0
    while f"{prefix}.{i}.weight" in weights:
        out.append(
            (
                np.asarray(weights[f"{prefix}.{i}.weight"], dtype=float),
                np.asarray(weights[f"{prefix}.{i}.bias"], dtype=float),
            )
        )
        i += 1
    return out


class FastWrench:
    """Folded float64 weights of one model and its numpy evaluation.

    Parameters
    ----------
    structure : ``"affine"`` or ``"unstructured"``.
    weights : the network's state dict as numpy arrays (names of :mod:`tusk.learning.nets`).
    norm : normalization arrays ``o_mean, o_scale, u_scale, y_mean, y_scale``.
    u0_deg : (4,) linearization point of unstructured models [deg].
    scaling : ``"dynamic-pressure"`` or ``"none"`` (the parameterization the weights are in).
    """

    def __init__(
        self, structure: str, weights: dict, norm: dict, u0_deg, scaling: str = "none"
    ) -> None:
        self.structure = structure
        self.scaled = check_scaling(scaling) != "none"
        o_mean, o_scale = (np.asarray(norm[k], dtype=float) for k in ("o_mean", "o_scale"))
        u_scale, y_mean, y_scale = (
            np.asarray(norm[k], dtype=float) for k in ("u_scale", "y_mean", "y_scale")
        )
        self.n_obs = len(o_mean)
        self.u0 = np.array(u0_deg, dtype=float)
        hidden = _layers(weights)
        W1, b1 = hidden[0]
        W1o = W1[:, : self.n_obs] / o_scale
        b1 = b1 - W1o @ o_mean
        if structure == "affine":
            Wa, ba = (np.asarray(weights[f"head_a.{k}"], dtype=float) for k in ("weight", "bias"))
            Wb, bb = (np.asarray(weights[f"head_b.{k}"], dtype=float) for k in ("weight", "bias"))
            c = (y_scale[:, None] / u_scale[None, :]).ravel()  # B is (6, 4) row-major in head_b
            W_out = np.vstack([y_scale[:, None] * Wa, c[:, None] * Wb])
            b_out = np.concatenate([y_mean + y_scale * ba, c * bb])
        elif structure == "unstructured":
            W, b = (np.asarray(weights[f"head.{k}"], dtype=float) for k in ("weight", "bias"))
            W_out, b_out = y_scale[:, None] * W, y_mean + y_scale * b
            self.W1u = np.ascontiguousarray(W1[:, self.n_obs :] / u_scale)  # (H, 4)
            self.W1uT = np.ascontiguousarray(self.W1u.T)
        else:
            raise ConfigError("structure", f"unknown {structure!r}; use affine or unstructured")
        self.b1 = b1
        self.WT = [np.ascontiguousarray(W1o.T)] + [
            np.ascontiguousarray(W.T) for W, _ in hidden[1:]
        ]
        self.b = [b1] + [b for _, b in hidden[1:]]
        self.W = [W1o] + [W for W, _ in hidden[1:]]  # untransposed, for the Jacobian
        self.W_outT = np.ascontiguousarray(W_out.T)
        self.W_out = np.ascontiguousarray(W_out)
        self.b_out = b_out
        self._buf = [np.empty(W.shape[1]) for W in self.WT]
        self._out = np.empty(len(b_out))
        self._den = np.ones(self.n_obs)  # single-sample divisors of o: V_r, 1, ..., V_r^2
        self._os = np.empty(self.n_obs)  # and the scaled observation
        if structure == "unstructured":  # single-sample Jacobian buffers and the default b1
            self._jt = [np.empty((N_U, W.shape[1])) for W in self.WT]
            self._d = [np.empty(W.shape[1]) for W in self.WT]
            self._b1_u0 = b1 + self.W1u @ self.u0

    # -- dynamic-pressure scaling ----------------------------------------------------------
    def _scale_one(self, o: np.ndarray) -> tuple[np.ndarray, float]:
        """(o~, V_r^2) of one sample in the buffers; V_r^2 NaN without a usable V_r."""
        v0, v1 = o[V0_COL], o[V1_COL]
        vr = v0 if v0 >= v1 else v1  # NaN in v1 gives NaN, in v0 a NaN o~ column
        if not 0.0 < vr < np.inf:
            return o, np.nan
        q = vr * vr
        den = self._den
        den[V0_COL] = den[V1_COL] = vr
        den[N_FLOW:] = q
        return np.divide(o, den, out=self._os), q

    def _scale(self, o: np.ndarray):
        """(o~, V_r^2 (N, 1)) of a batch, or (o, None) unscaled."""
        if not self.scaled:
            return o, None
        o_s, q = scale_observation(o)
        return o_s, q[:, None]

    # -- hidden stack --------------------------------------------------------------------
    def _trunk_one(self, o: np.ndarray, b1: np.ndarray) -> list[np.ndarray]:
        x = o
        for i, (WT, buf) in enumerate(zip(self.WT, self._buf, strict=True)):
            np.dot(x, WT, out=buf)
            buf += b1 if i == 0 else self.b[i]
            np.tanh(buf, out=buf)
            x = buf
        return self._buf

    def _trunk(self, o: np.ndarray, b1: np.ndarray) -> list[np.ndarray]:
        hs, x = [], o
        for i, WT in enumerate(self.WT):
            x = np.tanh(x @ WT + (b1 if i == 0 else self.b[i]))
            hs.append(x)
        return hs

    # -- public --------------------------------------------------------------------------
    def affine_terms(self, o: np.ndarray, u0: np.ndarray | None = None):
        """(A, B): o (n_obs,) -> ((6,), (6, 4)); o (N, n_obs) -> ((N, 6), (N, 6, 4))."""
        if self.structure == "affine":
            if o.ndim == 1:
                return self._affine_one(o)
            o, q = self._scale(o)
            out = self._trunk(o, self.b1)[-1] @ self.W_outT + self.b_out
            if q is not None:
                out *= q
            return out[:, :N_Y], out[:, N_Y:].reshape(-1, N_Y, N_U)
        return self._linearize(o, self.u0 if u0 is None else np.asarray(u0, dtype=float))

    def _affine_one(self, o: np.ndarray):
        q = None
        if self.scaled:
            o, q = self._scale_one(o)
        h = self._trunk_one(o, self.b1)[-1]
        out = np.dot(h, self.W_outT, out=self._out)
        out += self.b_out
        if q is not None:
            out *= q
        return out[:N_Y].copy(), out[N_Y:].reshape(N_Y, N_U).copy()

    def _linearize(self, o: np.ndarray, u0: np.ndarray):
        if o.ndim == 1:
            return self._linearize_one(o, u0)
        # Jacobians kept transposed, (N, 4, H), so each layer is one (4N, H) @ (H, H) product
        n = len(o)
        u0 = np.broadcast_to(u0, (n, N_U))
        o, q = self._scale(o)
        hs = self._trunk(o, self.b1 + u0 @ self.W1uT)
        Jt = self.W1uT[None] * (1.0 - hs[0] ** 2)[:, None, :]
        for h, WT in zip(hs[1:], self.WT[1:], strict=True):
            Jt = (Jt.reshape(n * N_U, -1) @ WT).reshape(n, N_U, -1) * (1.0 - h**2)[:, None, :]
        F = hs[-1] @ self.W_outT + self.b_out
        B = (Jt.reshape(n * N_U, -1) @ self.W_outT).reshape(n, N_U, N_Y).transpose(0, 2, 1)
        if q is not None:  # F and B of the scaled function y = V_r^2 F~
            F, B = q * F, q[:, :, None] * B
        return F - np.einsum("nij,nj->ni", B, u0), np.ascontiguousarray(B)

    def _linearize_one(self, o: np.ndarray, u0: np.ndarray):
        default = u0 is self.u0
        q = None
        if self.scaled:
            o, q = self._scale_one(o)
        hs = self._trunk_one(o, self._b1_u0 if default else self.b1 + self.W1u @ u0)
        for i, (h, jt, d) in enumerate(zip(hs, self._jt, self._d, strict=True)):
            np.multiply(h, h, out=d)
            np.subtract(1.0, d, out=d)
            if i == 0:
                np.multiply(self.W1uT, d, out=jt)
            else:
                np.dot(self._jt[i - 1], self.WT[i], out=jt)
                jt *= d
        F = np.dot(hs[-1], self.W_outT, out=self._out)
        F += self.b_out
        B = np.dot(self._jt[-1], self.W_outT).T.copy()
        if q is not None:
            F *= q
            B *= q
        return F - np.dot(B, u0), B

    def predict(self, o: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The wrench for o (N, n_obs) or (n_obs,) and u (N, 4) or (4,)."""
        if self.structure == "affine":
            A, B = self.affine_terms(o)
            return A + np.einsum("...ij,...j->...i", B, u)
        o2, q = self._scale(np.atleast_2d(o))
        hs = self._trunk(o2, self.b1 + np.atleast_2d(u) @ self.W1uT)
        y = hs[-1] @ self.W_outT + self.b_out
        if q is not None:
            y *= q
        return y[0] if o.ndim == 1 and np.ndim(u) == 1 else y

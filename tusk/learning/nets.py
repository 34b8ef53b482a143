"""The torch networks: control-affine and unstructured wrench models.

Both work internally in normalized units (``x_n = (o - o_mean) / o_scale``, ``u_n = u /
u_scale``, ``y_n = (y - y_mean) / y_scale``; controls are scaled, not centred, so u = 0 stays
u = 0) and expose physical-unit ``forward(o, u) -> y`` and ``affine_terms(o) -> (A, B)``. The
normalization lives in buffers, set from the training data by :func:`set_normalization`.

Layer names are part of the model file format (``hidden.{i}``, ``head_a``, ``head_b``, ``head``);
:mod:`tusk.learning.fastpath` reads them.
"""

from __future__ import annotations

import torch
from torch import nn

from .scaling import scale_observation
from .specs import N_U, N_Y, check_scaling

_NORM = ("o_mean", "o_scale", "u_scale", "y_mean", "y_scale")


def _hidden(n_in: int, width: int, n_layers: int) -> nn.ModuleList:
    return nn.ModuleList(nn.Linear(n_in if i == 0 else width, width) for i in range(n_layers))


class _WrenchNet(nn.Module):
    """Shared parts: normalization buffers and the hidden tanh stack."""

    structure = ""

    def __init__(
        self, n_obs: int, n_in: int, *, width: int, depth: int, scaling: str = "none"
    ) -> None:
        super().__init__()
        self.n_obs = n_obs
        self.scaling = check_scaling(scaling)
        self.hidden = _hidden(n_in, width, depth - 1)
        for name, size in zip(_NORM, (n_obs, n_obs, N_U, N_Y, N_Y), strict=True):
            fill = torch.zeros if name.endswith("mean") else torch.ones
            self.register_buffer(name, fill(size), persistent=False)

    def _trunk(self, h: torch.Tensor) -> torch.Tensor:
        for layer in self.hidden:
            h = torch.tanh(layer(h))
        return h

    def scale(self, o: torch.Tensor):
        """(o~, V_r^2 (N, 1)) with dynamic-pressure scaling, else (o, None)."""
        if self.scaling == "none":
            return o, None
        o_s, q = scale_observation(o)
        return o_s, q[..., None]

    def normalize(self, o: torch.Tensor, u: torch.Tensor | None = None):
        """Normalized inputs of o (in the parameterization's units: o~ when scaled)."""
        x = (o - self.o_mean) / self.o_scale
        return x if u is None else (x, u / self.u_scale)

    def denormalize_terms(self, A_n: torch.Tensor, B_n: torch.Tensor):
        """Normalized (A_n, B_n) -> physical (A, B)."""
        A = self.y_mean + self.y_scale * A_n
        B = B_n * self.y_scale[:, None] / self.u_scale[None, :]
        return A, B

    def forward(self, o: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The wrench y (N, 6) [N, N m] for o (N, n_obs) and controls u (N, 4) [deg]."""
        o, q = self.scale(o)
        x, v = self.normalize(o, u)
        y_n, _ = self.forward_normalized(x, v)
        y = self.y_mean + self.y_scale * y_n
        return y if q is None else q * y


class AffineWrenchNet(_WrenchNet):
    """y = A(o) + B(o) u: ``depth - 1`` shared tanh layers, then linear heads for A and B."""

    structure = "affine"

    def __init__(
        self, n_obs: int, *, width: int = 64, depth: int = 3, scaling: str = "none"
    ) -> None:
        super().__init__(n_obs, n_obs, width=width, depth=depth, scaling=scaling)
        self.head_a = nn.Linear(width, N_Y)
        self.head_b = nn.Linear(width, N_Y * N_U)

    def terms_normalized(self, x: torch.Tensor):
        """(A_n (N, 6), B_n (N, 6, 4)) in normalized units."""
        h = self._trunk(x)
        return self.head_a(h), self.head_b(h).view(-1, N_Y, N_U)

    def forward_normalized(self, x: torch.Tensor, v: torch.Tensor):
        """(y_n, B_n) for normalized inputs; B_n feeds the symmetry loss."""
        A_n, B_n = self.terms_normalized(x)
        return A_n + torch.bmm(B_n, v.unsqueeze(-1)).squeeze(-1), B_n

    def affine_terms(
        self, o: torch.Tensor, u0: torch.Tensor | None = None, *, create_graph: bool = False
    ):
        """Exact (A (N, 6), B (N, 6, 4)) in [N, N m] and [N/deg, N m/deg]; ``u0`` is ignored.

        Detached unless ``create_graph`` (then differentiable, for gradcheck).
        """
        o, q = self.scale(o)
        A, B = self.denormalize_terms(*self.terms_normalized(self.normalize(o)))
        if q is not None:
            A, B = q * A, q[..., None] * B
        return (A, B) if create_graph else (A.detach(), B.detach())


class UnstructuredWrenchNet(_WrenchNet):
    """An MLP (o, u) -> y of the same depth and width."""

    structure = "unstructured"

    def __init__(
        self, n_obs: int, *, width: int = 64, depth: int = 3, scaling: str = "none"
    ) -> None:
        super().__init__(n_obs, n_obs + N_U, width=width, depth=depth, scaling=scaling)
        self.head = nn.Linear(width, N_Y)

    def forward_normalized(self, x: torch.Tensor, v: torch.Tensor):
        return self.head(self._trunk(torch.cat([x, v], dim=-1))), None

    def affine_terms(
        self, o: torch.Tensor, u0: torch.Tensor | None = None, *, create_graph: bool = False
    ):
        """The linearization at ``u0`` (default zero) by autograd.

        B = dF/du at (o, u0) and A = F(o, u0) - B u0, so that A + B u0 = F(o, u0).
        ``create_graph`` keeps the graph for derivatives of (A, B) (gradcheck).
        """
        n = o.shape[0]
        u = (
            torch.zeros(n, N_U, dtype=o.dtype, device=o.device)
            if u0 is None
            else u0.expand(n, N_U)
        )
        u = u.detach().clone().requires_grad_(True)
        with torch.enable_grad():
            y = self.forward(o, u)
            rows = [
                torch.autograd.grad(
                    y[:, i].sum(), u, retain_graph=True, create_graph=create_graph
                )[0]
                for i in range(N_Y)
            ]
        B = torch.stack(rows, dim=1)
        A = y - torch.bmm(B, u.unsqueeze(-1)).squeeze(-1)
        if not create_graph:
            A, B = A.detach(), B.detach()
        return A, B


NETS = {"affine": AffineWrenchNet, "unstructured": UnstructuredWrenchNet}


def build_net(
    structure: str, n_obs: int, *, width: int, depth: int, scaling: str = "none"
) -> _WrenchNet:
    """A fresh network of ``structure`` (``"affine"`` or ``"unstructured"``) with ``scaling``."""
    return NETS[structure](n_obs, width=width, depth=depth, scaling=scaling)


def set_normalization(net: _WrenchNet, norm: dict) -> None:
    """Copy normalization arrays (``o_mean, o_scale, u_scale, y_mean, y_scale``) into ``net``."""
    for name in _NORM:
        buf = getattr(net, name)
        buf.copy_(torch.as_tensor(norm[name], dtype=buf.dtype))


def weights(net: _WrenchNet) -> dict:
    """The learned weights as float numpy arrays, named as in the model file."""
    return {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}

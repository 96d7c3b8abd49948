"""Vector-neuron layers (Deng et al. 2021): features are lists of 3-vectors, so a rotation of the input
rotates every feature and nothing else.

Layout: (..., 3, C) -- the vector axis second to last, channels last, so that a layer is one matmul
over contiguous channels. Every layer here commutes with any rotation Q acting on the 3-axis.
"""
from __future__ import annotations

import math

import torch
from torch import nn

EPS = 1e-6


def _init(weight: torch.Tensor) -> None:
    # std 1 / sqrt(fan_in) keeps feature norms of the unit-radius canonical cloud near 1 through the
    # layers; nn.Linear's default (a third of that variance) shrinks them ~1.7x per layer
    nn.init.normal_(weight, 0.0, 1.0 / math.sqrt(weight.shape[1]))


class VNLinear(nn.Module):
    """Channel mixing without bias (a bias vector would not rotate): (..., 3, Cin) -> (..., 3, Cout)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels))
        _init(self.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.weight.t()


class VNLinearLeakyReLU(nn.Module):
    """q = W x and a learned direction d = U x; the component of q against d is removed where q points
    away from d (the vector analogue of ReLU), blended with q by `slope` (leaky). One fused matmul."""

    def __init__(self, in_channels: int, out_channels: int, slope: float = 0.2, shared_direction: bool = False):
        super().__init__()
        self.out_channels = out_channels
        self.dir_channels = 1 if shared_direction else out_channels
        self.weight = nn.Parameter(torch.empty(out_channels + self.dir_channels, in_channels))
        _init(self.weight)
        self.slope = slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        qd = x @ self.weight.t()
        q, d = qd[..., :self.out_channels], qd[..., self.out_channels:]
        dot = (q * d).sum(dim=-2, keepdim=True)
        dnorm = (d * d).sum(dim=-2, keepdim=True)
        removed = q - (dot / (dnorm + EPS)) * d
        act = torch.where(dot >= 0, q, removed)
        return self.slope * q + (1.0 - self.slope) * act


class VNRadialLift(nn.Module):
    """Point x -> C vectors x * g_c(|x|) with a small MLP g. Without neighbours a VN layer only ever
    scales x by a constant per channel, so the mean over a centred cloud would be exactly zero; a
    radial gain makes the pooled features the cloud's radially weighted first moments instead,
    which is what later layers (and the learned frame) build on."""

    def __init__(self, channels: int, hidden: int = 32):
        super().__init__()
        self.gain = nn.Sequential(nn.Linear(1, hidden), nn.SiLU(), nn.Linear(hidden, channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(..., 3) -> (..., 3, C)"""
        r = x.norm(dim=-1, keepdim=True)
        return x[..., None] * self.gain(r)[..., None, :]


class VNMaxPool(nn.Module):
    """Per channel, the point whose feature projects most on a learned direction of its own (Deng et
    al.'s VN max-pool). Unlike the mean over a centred cloud, whose first moment is zero by
    construction, it picks out extremal points (the far end of an object, a handle), which is where
    the pose information is. The choice depends only on invariant dot products, so it is
    equivariant."""

    def __init__(self, channels: int):
        super().__init__()
        self.direction = VNLinear(channels, channels)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        """(B, N, 3, C) -> (B, 3, C)"""
        dot = (f * self.direction(f)).sum(dim=-2)                     # (B, N, C)
        idx = dot.argmax(dim=1)                                       # (B, C)
        return torch.gather(f, 1, idx[:, None, None, :].expand(-1, 1, f.shape[2], -1)).squeeze(1)


def vn_mean_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean over points (or neighbours): permutation invariant and rotation equivariant."""
    return x.mean(dim=dim)

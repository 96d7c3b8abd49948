"""DP3-style network (Ze et al. 2024): per-point MLP + max-pool on the world-frame cloud, a two-layer
proprioception MLP, Diffusion Policy's FiLM U-Net. Not equivariant: actions and state are min-max
normalized per dimension to [-1, 1] in the world frame, as Diffusion Policy's LinearNormalizer does,
but per predicted step as well: every step of a keypose sequence (or of the whole-task dense
trajectory) is a different phase of the task, and pooling their ranges would leave each keypose's
few centimetres of variation a small part of the workspace-wide range.
"""
from __future__ import annotations

import torch

from ...actions import ActionLayout
from ...blocks.pointnet import MLPPointNet
from ...config import PolicyConfig
from ...diffusion import DiffusionHead
from ...modeling import DiffusionPolicy, state_mlp


def _limits(values: torch.Tensor, dims: tuple[int, ...], min_half: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-dimension [lo, hi] with a half-range of at least min_half around the middle."""
    lo, hi = values.amin(dim=dims), values.amax(dim=dims)
    mid = (lo + hi) / 2
    half = ((hi - lo) / 2).clamp_min(min_half)
    return mid - half, mid + half


# Actions: a dimension that never varies (a keypose height fixed by the object) gets a 1 mm / 0.001
# half-range, so that the network's residual error on it stays negligible in metres. Inputs
# (proprioception): a constant dimension keeps a unit half-range, so that a deviation at test time
# is not blown up.
ACTION_MIN_HALF = 1e-3
STATE_MIN_HALF = 1.0


class DP3Policy(DiffusionPolicy):
    def __init__(self, config: PolicyConfig, layout: ActionLayout):
        super().__init__(config, layout)
        enc = config.encoder
        self.encoder = MLPPointNet(tuple(enc.widths), enc.out_dim)
        self.state_encoder = state_mlp(config.unet.state_dim)
        self.head = DiffusionHead(layout, self.x_dim, enc.out_dim + config.unet.state_dim, config.unet,
                                  config.diffusion)
        self.register_buffer("act_lo", -torch.ones(layout.steps, layout.groups, 9))
        self.register_buffer("act_hi", torch.ones(layout.steps, layout.groups, 9))
        self.register_buffer("state_lo", -torch.ones(26))
        self.register_buffer("state_hi", torch.ones(26))

    def observe(self, points: torch.Tensor, state: torch.Tensor,
                labels: torch.Tensor | None = None) -> tuple[torch.Tensor, None]:
        s = 2 * (state - self.state_lo) / (self.state_hi - self.state_lo) - 1
        return torch.cat([self.encode(points), self.state_encoder(s)], dim=-1), None

    def to_x(self, feats: torch.Tensor, ctx: None) -> torch.Tensor:
        B, S, G, _ = feats.shape
        body = 2 * (feats[..., :9] - self.act_lo) / (self.act_hi - self.act_lo) - 1
        return torch.cat([body, 2 * feats[..., 9:10] - 1], dim=-1).reshape(B, S, G * 10)

    def from_x(self, x: torch.Tensor, ctx: None) -> torch.Tensor:
        B, S = x.shape[:2]
        x = x.reshape(B, S, self.groups, 10)
        body = (x[..., :9] + 1) / 2 * (self.act_hi - self.act_lo) + self.act_lo
        return torch.cat([body, (x[..., 9:10] + 1) / 2], dim=-1)

    def _fit(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor, labels=None) -> None:
        lo, hi = _limits(feats[..., :9], (0,), ACTION_MIN_HALF)
        self.act_lo.copy_(lo)
        self.act_hi.copy_(hi)
        lo, hi = _limits(state, (0,), STATE_MIN_HALF)
        self.state_lo.copy_(lo)
        self.state_hi.copy_(hi)

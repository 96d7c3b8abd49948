"""The FiLM-conditioned 1D convolutional U-Net noise predictor of Diffusion Policy (Chi et al. 2023).

Input (B, T, Cin) noisy action sequence, a diffusion timestep per sample and a global condition
vector; every residual block is modulated by FiLM (per-channel scale and bias from the timestep
embedding concatenated with the condition). T must be divisible by 2 ** (len(down_dims) - 1);
the policies pad their sequences to that (see DiffusionHead).
"""
from __future__ import annotations

import math

import torch
from torch import nn


def _groups(channels: int, wanted: int) -> int:
    g = min(wanted, channels)
    while channels % g:
        g -= 1
    return g


class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device, dtype=torch.float32) * -(math.log(10000.0) / (half - 1)))
        arg = t.float()[:, None] * freq[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Module):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int):
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2),
                                   nn.GroupNorm(_groups(cout, groups), cout), nn.Mish())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks; FiLM (scale, bias) from the condition between them; 1x1 residual."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.blocks = nn.ModuleList([Conv1dBlock(cin, cout, kernel, groups), Conv1dBlock(cout, cout, kernel, groups)])
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.cout = cout
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def film(self, cond: torch.Tensor) -> torch.Tensor:
        """(B, cond_dim) -> (B, 2 * cout, 1): scale then bias."""
        return self.cond_encoder(cond)[..., None]

    def forward(self, x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        out = self.blocks[0](x)
        out = out * film[:, :self.cout] + film[:, self.cout:]
        out = self.blocks[1](out)
        return out + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """forward(x, timestep, cond) = apply(x, film(timestep, cond)). Sampling computes film() for all
    DDIM timesteps in one batched pass and then only apply() per step: the FiLM projections are a
    third of the U-Net's operator calls, and on a CPU at batch 1 the calls, not the arithmetic,
    are what a denoising step costs."""

    def __init__(self, input_dim: int, output_dim: int, global_cond_dim: int, step_embed_dim: int = 128,
                 down_dims: tuple[int, ...] = (256, 512, 1024), kernel_size: int = 5, n_groups: int = 8):
        super().__init__()
        self.down_factor = 2 ** (len(down_dims) - 1)
        self.step_encoder = nn.Sequential(SinusoidalPosEmb(step_embed_dim), nn.Linear(step_embed_dim, 4 * step_embed_dim),
                                          nn.Mish(), nn.Linear(4 * step_embed_dim, step_embed_dim))
        cond_dim = step_embed_dim + global_cond_dim
        dims = [input_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:]))
        res = lambda a, b: ConditionalResidualBlock1D(a, b, cond_dim, kernel_size, n_groups)  # noqa: E731
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([res(a, b), res(b, b),
                                            nn.Conv1d(b, b, 3, 2, 1) if not last else nn.Identity()]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([res(mid, mid), res(mid, mid)])
        self.up = nn.ModuleList()
        for i, (a, b) in enumerate(reversed(pairs[1:])):
            self.up.append(nn.ModuleList([res(2 * b, a), res(a, a), nn.ConvTranspose1d(a, a, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   nn.Conv1d(down_dims[0], output_dim, 1))

    def _blocks(self) -> list[ConditionalResidualBlock1D]:
        out = []
        for level in list(self.down) + list(self.up):
            out += [level[0], level[1]]
        return out[:2 * len(self.down)] + list(self.mid) + out[2 * len(self.down):]

    def film(self, timestep: torch.Tensor, global_cond: torch.Tensor) -> list[torch.Tensor]:
        """timestep (B,), global_cond (B, G) -> one (B, 2C, 1) FiLM tensor per residual block."""
        emb = self.step_encoder[0](timestep).to(global_cond.dtype)
        cond = torch.cat([self.step_encoder[1:](emb), global_cond], dim=-1)
        return [blk.film(cond) for blk in self._blocks()]

    def apply(self, x: torch.Tensor, films: list[torch.Tensor]) -> torch.Tensor:
        """x (B, T, Cin) and film() output -> (B, T, Cout)."""
        if x.shape[1] % self.down_factor:
            raise ValueError(f"sequence length {x.shape[1]} is not a multiple of {self.down_factor}")
        f = iter(films)
        h = x.transpose(1, 2)
        skips = []
        for r1, r2, down in self.down:
            h = r2(r1(h, next(f)), next(f))
            skips.append(h)
            h = down(h)
        for m in self.mid:
            h = m(h, next(f))
        for r1, r2, up in self.up:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(r2(r1(h, next(f)), next(f)))
        return self.final(h).transpose(1, 2)

    def forward(self, x: torch.Tensor, timestep: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        """x (B, T, Cin), timestep (B,) or scalar, global_cond (B, G) -> (B, T, Cout)."""
        if timestep.ndim == 0:
            timestep = timestep.expand(x.shape[0])
        return self.apply(x, self.film(timestep, global_cond))

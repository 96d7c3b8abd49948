"""Exponential moving average of the weights, with Diffusion Policy's warm-up schedule
decay = 1 - (1 + step) ** -power (0 at the first step, 0.99 after ~450 steps at power 0.75),
capped at max_decay. The EMA weights are what a trained policy plans with."""
from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999):
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.power = power
        self.max_decay = max_decay

    def decay(self, step: int) -> float:
        return float(min(self.max_decay, max(0.0, 1.0 - (1.0 + step) ** -self.power)))

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        d = self.decay(step)
        for pe, p in zip(self.model.parameters(), model.parameters()):
            pe.mul_(d).add_(p.detach(), alpha=1.0 - d)
        for be, b in zip(self.model.buffers(), model.buffers()):
            be.copy_(b)

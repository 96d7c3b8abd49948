"""The diffusion head shared by every policy: the U-Net noise predictor over the (padded) action
sequence, the training loss, and DDIM sampling with diffusers' DDIMScheduler.

A policy turns its observation into a global condition vector and its action sequence into
normalized network coordinates x (B, S, X); this head does the rest. Sequences are padded to a
multiple of the U-Net's down factor; padded steps are zeros in x0 and stay in the loss, so the
network learns to denoise them to zero and they look at inference as they did in training (left
out of the loss, their predictions would be arbitrary and would leak into the real steps through
the convolutions). Beside x the U-Net sees each step's invariant descriptors
(ActionLayout.step_features: time, arm, and a flag that is 0 on padding).
"""
from __future__ import annotations

import numpy as np
import torch
from diffusers.schedulers.scheduling_ddim import DDIMScheduler
from torch import nn

from .actions import ActionLayout
from .blocks.unet import ConditionalUnet1D
from .config import DiffusionConfig, UNetConfig


def make_scheduler(cfg: DiffusionConfig) -> DDIMScheduler:
    # "trailing" spacing starts sampling at the last training timestep (pure noise), which the default
    # "leading" spacing misses by train_timesteps / inference_steps steps
    sched = DDIMScheduler(num_train_timesteps=cfg.train_timesteps, beta_schedule=cfg.beta_schedule,
                          clip_sample=cfg.clip_sample, set_alpha_to_one=True, steps_offset=0,
                          prediction_type=cfg.prediction_type, timestep_spacing="trailing")
    sched.set_timesteps(cfg.inference_steps)
    return sched


class DiffusionHead(nn.Module):
    def __init__(self, layout: ActionLayout, x_dim: int, cond_dim: int, unet: UNetConfig, diffusion: DiffusionConfig):
        super().__init__()
        self.layout = layout
        self.cfg = diffusion
        self.x_dim = x_dim
        factor = 2 ** (len(unet.down_dims) - 1)
        self.steps = layout.steps
        self.padded = int(np.ceil(self.steps / factor) * factor)
        feats = np.zeros((self.padded, 4), dtype=np.float32)
        feats[:self.steps] = layout.step_features()
        self.register_buffer("step_feats", torch.from_numpy(feats), persistent=False)
        self.unet = ConditionalUnet1D(x_dim + feats.shape[1], x_dim, cond_dim, unet.step_embed_dim,
                                      tuple(unet.down_dims), unet.kernel_size, unet.n_groups)
        self.scheduler = make_scheduler(diffusion)
        self.register_buffer("alphas_cumprod", self.scheduler.alphas_cumprod.clone().float(), persistent=False)
        self._traced: tuple[int, object] | None = None   # (batch size, traced U-Net apply) for planning

    def _pad(self, x: torch.Tensor) -> torch.Tensor:
        if self.padded == self.steps:
            return x
        return torch.cat([x, x.new_zeros(x.shape[0], self.padded - self.steps, x.shape[2])], dim=1)

    def _net(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        feats = self.step_feats.to(x.dtype).expand(x.shape[0], -1, -1)
        return self.unet(torch.cat([x, feats], dim=-1), t, cond)

    def loss(self, x0: torch.Tensor, cond: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """x0 (B, S, X) normalized targets, cond (B, C): mean squared error of the prediction."""
        x0 = self._pad(x0)
        B = x0.shape[0]
        t = torch.randint(0, self.cfg.train_timesteps, (B,), generator=generator).to(x0.device)
        noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype).to(x0.device)
        ac = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype)[:, None, None]
        xt = ac.sqrt() * x0 + (1 - ac).sqrt() * noise
        pred = self._net(xt, t, cond)
        target = noise if self.cfg.prediction_type == "epsilon" else x0
        return (pred - target).pow(2).mean()

    def _denoise(self, cond: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The DDIM loop from initial noise x (B, padded, X) -> x0 (B, S, X)."""
        B = cond.shape[0]
        steps = self.scheduler.timesteps
        n = len(steps)
        # FiLM for every timestep at once: (n * B, ...) then one slice per step
        films = self.unet.film(steps.to(cond.device).repeat_interleave(B), cond.repeat(n, 1))
        feats = self.step_feats.to(x.dtype).expand(B, -1, -1)
        for i, t in enumerate(steps):
            out = self.unet.apply(torch.cat([x, feats], dim=-1), [f[i * B:(i + 1) * B] for f in films])
            x = self.scheduler.step(out, t, x, eta=0.0).prev_sample
        return x[:, :self.steps]

    @torch.no_grad()
    def sample(self, cond: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """DDIM (eta 0: deterministic given the initial noise) -> (B, S, X)."""
        B = cond.shape[0]
        x = torch.randn((B, self.padded, self.x_dim), generator=generator, dtype=cond.dtype).to(cond.device)
        if self._traced is not None and self._traced[0] == B and not torch.is_grad_enabled():
            return self._traced[1](cond, x)
        return self._denoise(cond, x)

    def trace_for_planning(self, batch: int = 1) -> bool:
        """Replace the whole DDIM loop (FiLM, 8 U-Net passes, 8 scheduler steps; the timesteps are
        fixed, so the trace is exact) by one frozen TorchScript trace for this batch size -- planning
        only, training never uses it. At batch 1 on a CPU a denoising step costs more in Python and
        operator dispatch than in arithmetic. Returns False (and stays eager) where tracing fails or
        the trace disagrees with the eager loop."""
        import warnings

        head = self

        class _Loop(nn.Module):
            def __init__(self):
                super().__init__()
                self.unet = head.unet

            def forward(self, cond, x):
                return head._denoise(cond, x)

        dev, dtype = self.step_feats.device, self.step_feats.dtype
        glob = self.unet.down[0][0].cond_encoder[1].in_features - self.unet.step_encoder[-1].out_features
        gen = torch.Generator().manual_seed(0)
        example = [(torch.randn(batch, glob, generator=gen, dtype=dtype).to(dev),
                    torch.randn(batch, self.padded, self.x_dim, generator=gen, dtype=dtype).to(dev)) for _ in range(2)]
        with torch.no_grad():
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    traced = torch.jit.freeze(torch.jit.trace(_Loop().eval(), example[0]))
                ok = torch.allclose(traced(*example[1]), self._denoise(*example[1]), atol=1e-5, rtol=1e-4)
            except Exception:  # TorchScript is optional: planning works eagerly too
                return False
        if ok:
            self._traced = (batch, traced)
        return ok

"""The base of every policy network: observation -> condition, actions <-> normalized network space,
the diffusion loss and DDIM prediction. Subclasses (bidp/, baselines/) define the three mappings and
how the normalizer is fitted.

Actions enter and leave as per-arm features (..., S, G, 10) = [pos 3, rotation column 1 3,
column 2 3, grip 1] in the world frame (actions.actions_to_features); the policy's own normalizer
(fitted on the training set, stored as buffers, so it travels with the weights) maps them to x.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import nn

from ..dataset.layout import STATE_DIM
from .actions import ARM_FEATURE_DIM, ActionLayout
from .config import PolicyConfig
from .diffusion import DiffusionHead
from .errors import PolicyError


class DiffusionPolicy(nn.Module):
    def __init__(self, config: PolicyConfig, layout: ActionLayout):
        super().__init__()
        self.config = config
        self.layout = layout
        self.groups = layout.groups
        self.x_dim = self.groups * ARM_FEATURE_DIM
        self.register_buffer("normalizer_fitted", torch.zeros((), dtype=torch.bool))
        self.head: DiffusionHead  # set by the subclass once its condition size is known

    # ------------------------------------------------------------------ subclass interface
    # whether observe() needs each point's object label (the object-anchored BiDP)
    needs_labels: bool = False

    def observe(self, points: torch.Tensor, state: torch.Tensor,
                labels: torch.Tensor | None = None) -> tuple[torch.Tensor, Any]:
        """(B, N, 3) world cloud, (B, 26) state, (B, N) object label per point (-1 none) -> (B, C)
        condition and a context for to_x/from_x."""
        raise NotImplementedError

    def to_x(self, feats: torch.Tensor, ctx: Any) -> torch.Tensor:
        """(B, S, G, 10) world features -> (B, S, G*10) normalized network coordinates."""
        raise NotImplementedError

    def from_x(self, x: torch.Tensor, ctx: Any) -> torch.Tensor:
        raise NotImplementedError

    def _fit(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor,
             labels: torch.Tensor | None) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ shared
    def _check(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor | None = None,
               labels: torch.Tensor | None = None) -> None:
        if points.ndim != 3 or points.shape[-1] != 3:
            raise PolicyError(f"points must be (B, N, 3), got {tuple(points.shape)}")
        if labels is not None and labels.shape != points.shape[:2]:
            raise PolicyError(f"labels must be one per point {tuple(points.shape[:2])}, got {tuple(labels.shape)}")
        if labels is None and self.needs_labels:
            raise PolicyError(f"{self.config.method}: its actions are anchored on objects, so it needs each "
                              f"point's object label")
        if state.shape != (points.shape[0], STATE_DIM):
            raise PolicyError(f"state must be (B, {STATE_DIM}), got {tuple(state.shape)}")
        if feats is not None and feats.shape[1:] != (self.layout.steps, self.groups, ARM_FEATURE_DIM):
            raise PolicyError(f"{self.layout.describe()}: action features must be (B, {self.layout.steps}, "
                              f"{self.groups}, {ARM_FEATURE_DIM}), got {tuple(feats.shape)}")

    @torch.no_grad()
    def fit_normalizer(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor,
                       labels: torch.Tensor | None = None) -> None:
        """Fit on the whole training set (world-frame features), once, before training."""
        self._check(points, state, feats, labels)
        self._fit(points, state, feats, labels)
        self.normalizer_fitted.fill_(True)

    def compute_loss(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor,
                     generator: torch.Generator, labels: torch.Tensor | None = None) -> torch.Tensor:
        if not bool(self.normalizer_fitted):
            raise PolicyError("fit_normalizer() must run before training")
        self._check(points, state, feats, labels)
        cond, ctx = self.observe(points, state, labels)
        x0 = self.to_x(feats, ctx)
        draws = self.config.optim.noise_draws
        if draws > 1:
            cond = cond.repeat_interleave(draws, dim=0)
            x0 = x0.repeat_interleave(draws, dim=0)
        return self.head.loss(x0, cond, generator)

    @torch.no_grad()
    def predict(self, points: torch.Tensor, state: torch.Tensor, generator: torch.Generator,
                labels: torch.Tensor | None = None) -> torch.Tensor:
        """DDIM sample -> (B, S, G, 10) world-frame features."""
        self._check(points, state, labels=labels)
        cond, ctx = self.observe(points, state, labels)
        x = self.head.sample(cond, generator)
        return self.from_x(x, ctx)

    # ------------------------------------------------------------------ planning speed
    def _encoder_outputs(self, out):
        """The encoder's output as a tuple of tensors (what a trace can return)."""
        if isinstance(out, torch.Tensor):
            return out
        return tuple(getattr(out, f.name) for f in dataclasses.fields(out))

    def _encoder_from_outputs(self, out):
        return out

    def encode(self, points: torch.Tensor, reference: torch.Tensor | None = None):
        """self.encoder(points[, reference]), through the planning trace when there is one for this
        input. reference: the workcell frame's (B, 3) vector, for encoders that take one."""
        if not getattr(self.encoder, "needs_reference", False):
            reference = None
        traced = self.__dict__.get("_traced_encoder")
        if traced is not None and points.shape[:2] == traced[0] and not torch.is_grad_enabled():
            return self._encoder_from_outputs(traced[1](points) if reference is None else traced[1](points, reference))
        return self.encoder(points) if reference is None else self.encoder(points, reference=reference)

    def trace_for_planning(self, num_points: int) -> bool:
        """Trace the encoder (batch 1, num_points) and the U-Net step for planning: at batch 1 on a
        CPU the operator calls, not the arithmetic, dominate, and a frozen trace halves them. Falls
        back to eager execution where tracing fails or disagrees. Returns whether both traced."""
        import warnings

        model = self

        class _Enc(nn.Module):
            def __init__(self):
                super().__init__()
                self.encoder = model.encoder

            def forward(self, points, *reference):
                return model._encoder_outputs(self.encoder(points, reference=reference[0]) if reference
                                              else self.encoder(points))

        dev = next(self.parameters()).device
        uses_reference = bool(getattr(self.encoder, "needs_reference", False))

        def probe_inputs(seed: int) -> tuple:
            g = torch.Generator().manual_seed(seed)
            pts = torch.randn(1, num_points, 3, generator=g).to(dev)
            return (pts, torch.randn(1, 3, generator=g).to(dev)) if uses_reference else (pts,)

        ok = False
        with torch.no_grad():
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    traced = torch.jit.freeze(torch.jit.trace(_Enc().eval(), probe_inputs(0)))
                again = probe_inputs(1)
                want, got = _Enc()(*again), traced(*again)
                want = want if isinstance(want, tuple) else (want,)
                got = got if isinstance(got, tuple) else (got,)
                ok = all(torch.allclose(a, b, atol=1e-5, rtol=1e-4) for a, b in zip(want, got))
            except Exception:  # TorchScript is optional: planning works eagerly too
                ok = False
        if ok:
            object.__setattr__(self, "_traced_encoder", ((1, num_points), traced))
        return self.head.trace_for_planning(1) and ok

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def state_mlp(hidden: int) -> nn.Sequential:
    """DP3's proprioception encoder: two layers."""
    return nn.Sequential(nn.Linear(STATE_DIM, hidden), nn.Mish(), nn.Linear(hidden, hidden))

"""BiDP (paper Sec. IV-D and appendix): a SIM(3)-equivariant diffusion policy that predicts every
keypose of the task from the first observation (object-only cloud + proprioception).

Equivariance by canonicalization: the SIM(3) encoder gives the cloud's centroid c, RMS radius s and
an equivariant rotation R (by default the workcell frame: the horizontal direction from the right
arm's TCP to the left arm's, read off the proprioception, and the table normal; see SIM3Encoder for
why neither the cloud's own principal axis nor a frame from a randomly initialized VN network is
stable enough). Every vector the network sees or returns is expressed in that
frame -- R^T (p - c) / s for positions, R^T v for the rotation columns of actions and
proprioception -- so the U-Net works on invariant numbers, and mapping its output back with R, s,
c makes the predicted keyposes transform exactly as the cloud does (positions lam Q p + t,
rotations Q R).

Object anchors (config action_anchor "object", BiDP's default): an action's position is measured
from a point of the object it moves with (the store's action_anchor; the cloud centroid where it
moves with none) instead of the cloud's centroid: (p - c_o) / s. c_o is the middle of the object's
points' box across the frame's horizontal axes and the box's top along its up axis
(object_anchor_point "top"; "bounds", the box's middle in height too; or the points' centroid,
which a partial stereo view of a plain object moves by centimetres with its placement). It is as
equivariant as c, so nothing above changes; what changes is what the network must learn. On
pull_drawer's cpu dataset, the pick of the item seen from the cloud centroid moves by 24 mm (std
over episodes) and from the item's centroid by 9 mm: the drawer and the item are placed
independently, so where the item lies relative to the whole cloud is something the network would
otherwise have to read, to the millimetre, off a pooled feature.

Normalization happens in the frame too: per predicted step and component, the frame-expressed
vectors are standardized, (v - mu) / (3 sigma). Constants in the frame are invariant, so this keeps
the equivariance, and it gives each keypose's variation across demonstrations the whole [-1, 1]
range (one scalar per step, the alternative that needs no frame, leaves the few centimetres a
keypose moves by at a tenth of the range: on the overfit test it ended 300 steps at 1-2 cm instead
of 2 mm). Because the frame is
fixed by default (SIM3Encoder), mu and sigma are fitted once on the whole training set; with a
learned frame they are running statistics (momentum STATS_MOMENTUM, BatchNorm-style) from that
fit on. Either way they are buffers, so they travel with the weights and the EMA.
"""
from __future__ import annotations

import torch
from torch import nn

from ..actions import ActionLayout
from ..blocks.pointnet import EquivariantCode, SIM3Encoder
from ..config import PolicyConfig
from ..diffusion import DiffusionHead
from ..modeling import DiffusionPolicy, state_mlp

ARM_STATE = 13
STATS_MOMENTUM = 0.1
# 3 sigma maps to 1: DDIM clips predicted samples to [-1, 1]
SPREAD = 3.0
# floor of sigma in canonical units (1 = the cloud's RMS radius): a keypose that never moves
# relative to the objects is not blown up into noise
MIN_SIGMA = 5e-3
FIT_CHUNK = 256
# an object anchor at "top" or "bounds" (PolicyConfig.object_anchor_point): the box between these
# quantiles of the object's points, as ObservedObject.bounds (a stray stereo point does not move it)
BOUNDS_QUANTILE = 0.02


class BiDPPolicy(DiffusionPolicy):
    def __init__(self, config: PolicyConfig, layout: ActionLayout):
        super().__init__(config, layout)
        enc = config.encoder
        self.encoder = SIM3Encoder(enc.hidden, enc.layers, enc.knn, enc.frame)
        self.track_stats = enc.frame == "learned"
        # invariant features of a centred cloud are small (weighted moments); LayerNorm brings them
        # to the scale FiLM expects, and is itself invariant
        self.feature_norm = nn.LayerNorm(self.encoder.invariant_dim)
        self.state_encoder = state_mlp(config.unet.state_dim)
        cond_dim = self.encoder.invariant_dim + config.unet.state_dim
        self.head = DiffusionHead(layout, self.x_dim, cond_dim, config.unet, config.diffusion)
        S, G = layout.steps, layout.groups
        self.register_buffer("act_mean", torch.zeros(S, G, 9))
        self.register_buffer("act_std", torch.ones(S, G, 9))
        self.register_buffer("state_mean", torch.zeros(2, 9))
        self.register_buffer("state_std", torch.ones(2, 9))
        self.register_buffer("opening_mean", torch.zeros(2))
        self.register_buffer("opening_std", torch.ones(2))
        # per predicted step and group, the object index its position is measured from (-1 the cloud
        # centroid); set from the store before the normalizer fit (set_anchors), saved with the weights
        self.register_buffer("step_anchor", torch.full((S, G), -1, dtype=torch.long))

    @property
    def needs_labels(self) -> bool:
        return self.config.action_anchor == "object"

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints from before object anchors measured every position from the cloud centroid
        key = prefix + "step_anchor"
        if key not in state_dict and self.config.action_anchor == "cloud":
            state_dict[key] = self.step_anchor.clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def set_anchors(self, step_anchor) -> None:
        """(S, G) object index per predicted step (ActionLayout.step_anchors of the store's anchors)."""
        a = torch.as_tensor(step_anchor, dtype=torch.long)
        if a.shape != self.step_anchor.shape:
            raise ValueError(f"step anchors must be {tuple(self.step_anchor.shape)}, got {tuple(a.shape)}")
        self.step_anchor.copy_(a)

    def _centres(self, points: torch.Tensor, labels: torch.Tensor | None, code: EquivariantCode) -> torch.Tensor:
        """(B, S, G, 3) the point each predicted position is measured from: its anchor object's
        anchor point (config object_anchor_point: the middle of the points' box along the frame's axes,
        with its top in height for "top", or their centroid), or the cloud centroid (anchor -1, no
        labels, or an object with no point)."""
        center = code.center
        B = points.shape[0]
        S, G = self.step_anchor.shape
        out = center[:, None, None, :].expand(B, S, G, 3)
        if not self.needs_labels or labels is None or int(self.step_anchor.max()) < 0:
            return out
        n_obj = int(self.step_anchor.max()) + 1
        member = labels[..., None] == torch.arange(n_obj, device=labels.device)                  # (B, N, O)
        count = member.sum(dim=1)                                                                  # (B, O)
        if self.config.object_anchor_point in ("bounds", "top"):
            obj_c = self._bounds_middles(points, member, count, code,
                                         top=self.config.object_anchor_point == "top")
        else:
            onehot = member.to(points.dtype)
            obj_c = torch.einsum("bno,bni->boi", onehot, points) / count.clamp_min(1).to(points.dtype)[..., None]
        obj_c = torch.where(count[..., None] > 0, obj_c, center[:, None, :])
        obj_c = torch.cat([center[:, None, :], obj_c], dim=1)                                     # index 0 = cloud
        idx = (self.step_anchor + 1).reshape(-1)
        return obj_c[:, idx].reshape(B, S, G, 3)

    def _bounds_middles(self, points: torch.Tensor, member: torch.Tensor, count: torch.Tensor,
                        code: EquivariantCode, top: bool = False) -> torch.Tensor:
        """(B, O, 3) per object the middle of its points' box in the frame: halfway between the
        BOUNDS_QUANTILE and 1 - BOUNDS_QUANTILE quantiles (linear, as numpy's percentile) of each
        frame coordinate; with `top`, the frame's third coordinate (up, in the frames that have one)
        at the upper quantile instead. Measured in the equivariant frame, so it moves with the
        cloud as the centroid does."""
        local = self._into(code.frame, points - code.center[:, None, :])                         # (B, N, 3)
        N = points.shape[1]
        rows = []
        for o in range(member.shape[-1]):
            m = member[..., o]
            n = count[:, o].clamp_min(1)
            # members first, in ascending order; the others sort behind them
            vals = torch.where(m[..., None], local, torch.full_like(local, float("inf")))
            srt = vals.sort(dim=1).values                                                          # (B, N, 3)
            ends = []
            for q in (BOUNDS_QUANTILE, 1.0 - BOUNDS_QUANTILE):
                pos = q * (n - 1).to(points.dtype)                                                 # (B,)
                i0 = pos.floor().long().clamp(0, N - 1)
                i1 = torch.minimum(i0 + 1, (n - 1).long())
                frac = (pos - i0.to(points.dtype))[:, None]
                v0 = srt.gather(1, i0[:, None, None].expand(-1, 1, 3))[:, 0]
                v1 = srt.gather(1, i1[:, None, None].expand(-1, 1, 3))[:, 0]
                ends.append(v0 + frac * (v1 - v0))
            middle = (ends[0] + ends[1]) / 2
            if top:
                middle = torch.cat([middle[:, :2], ends[1][:, 2:]], dim=1)
            rows.append(middle)
        mid = torch.stack(rows, dim=1)                                                             # (B, O, 3)
        mid = torch.where(count[..., None] > 0, mid, torch.zeros_like(mid))
        return self._out(code.frame, mid) + code.center[:, None, :]

    # ------------------------------------------------------------------ frames
    @staticmethod
    def _reference(state: torch.Tensor) -> torch.Tensor:
        """(B, 26) proprioception -> (B, 3) the left TCP minus the right one (the workcell frame's d)."""
        return state[:, 0:3] - state[:, ARM_STATE:ARM_STATE + 3]

    @staticmethod
    def _into(frame: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """R^T v for vectors v (B, ..., 3)."""
        flat = v.reshape(v.shape[0], -1, 3)
        return torch.einsum("bij,bni->bnj", frame, flat).reshape(v.shape)

    @staticmethod
    def _out(frame: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """R v for frame-expressed vectors v (B, ..., 3)."""
        flat = v.reshape(v.shape[0], -1, 3)
        return torch.einsum("bij,bnj->bni", frame, flat).reshape(v.shape)

    def _frame_actions(self, feats: torch.Tensor, code: EquivariantCode, centres: torch.Tensor) -> torch.Tensor:
        """(B, S, G, 10) world features -> (B, S, G, 9) [pos, col1, col2] in the frame ((pos - anchor) / s)."""
        B, S, G, _ = feats.shape
        pos = (feats[..., 0:3] - centres) / code.scale[:, None, None, None]
        vecs = torch.stack([pos, feats[..., 3:6], feats[..., 6:9]], dim=-2)     # (B, S, G, 3, 3)
        return self._into(code.frame, vecs).reshape(B, S, G, 9)

    def _frame_state(self, state: torch.Tensor, code: EquivariantCode) -> torch.Tensor:
        """(B, 26) -> (B, 2, 9) [pos, col1, col2] of each arm's TCP in the frame."""
        B = state.shape[0]
        st = state.reshape(B, 2, ARM_STATE)
        pos = (st[..., 0:3] - code.center[:, None]) / code.scale[:, None, None]
        vecs = torch.stack([pos, st[..., 3:6], st[..., 6:9]], dim=-2)            # (B, 2, 3, 3)
        return self._into(code.frame, vecs).reshape(B, 2, 9)

    @torch.no_grad()
    def _track(self, mean: torch.Tensor, std: torch.Tensor, values: torch.Tensor) -> None:
        """Running statistics over the batch axis (training only)."""
        if values.shape[0] < 2:
            return
        mean.mul_(1 - STATS_MOMENTUM).add_(values.mean(dim=0), alpha=STATS_MOMENTUM)
        std.mul_(1 - STATS_MOMENTUM).add_(values.std(dim=0).clamp_min(MIN_SIGMA), alpha=STATS_MOMENTUM)

    def _state_invariant(self, state: torch.Tensor, code: EquivariantCode) -> torch.Tensor:
        B = state.shape[0]
        vecs = self._frame_state(state, code)
        if self.training and self.track_stats:
            self._track(self.state_mean, self.state_std, vecs.detach())
        vecs = (vecs - self.state_mean) / (SPREAD * self.state_std)
        st = state.reshape(B, 2, ARM_STATE)
        # gravity in the TCP frame and the opening are already invariant
        opening = (st[..., 12:13] - self.opening_mean[None, :, None]) / self.opening_std[None, :, None]
        return torch.cat([vecs, st[..., 9:12], opening], dim=-1).reshape(B, 2 * ARM_STATE)

    def _encoder_from_outputs(self, out) -> EquivariantCode:
        return EquivariantCode(*out)

    # ------------------------------------------------------------------ DiffusionPolicy
    def observe(self, points: torch.Tensor, state: torch.Tensor,
                labels: torch.Tensor | None = None) -> tuple[torch.Tensor, tuple[EquivariantCode, torch.Tensor]]:
        code = self.encode(points, self._reference(state))
        cond = torch.cat([self.feature_norm(code.invariant),
                          self.state_encoder(self._state_invariant(state, code))], dim=-1)
        return cond, (code, self._centres(points, labels, code))

    def to_x(self, feats: torch.Tensor, ctx: tuple[EquivariantCode, torch.Tensor]) -> torch.Tensor:
        code, centres = ctx
        B, S, G, _ = feats.shape
        v = self._frame_actions(feats, code, centres)
        if self.training and self.track_stats:
            self._track(self.act_mean, self.act_std, v.detach())
        v = (v - self.act_mean) / (SPREAD * self.act_std)
        grip = 2.0 * feats[..., 9:10] - 1.0
        return torch.cat([v, grip], dim=-1).reshape(B, S, G * 10)

    def from_x(self, x: torch.Tensor, ctx: tuple[EquivariantCode, torch.Tensor]) -> torch.Tensor:
        code, centres = ctx
        B, S = x.shape[:2]
        G = self.groups
        x = x.reshape(B, S, G, 10)
        v = x[..., :9] * (SPREAD * self.act_std) + self.act_mean
        vecs = self._out(code.frame, v.reshape(B, S, G, 3, 3))
        pos = vecs[..., 0, :] * code.scale[:, None, None, None] + centres
        grip = (x[..., 9:10] + 1.0) / 2.0
        return torch.cat([pos, vecs[..., 1, :], vecs[..., 2, :], grip], dim=-1)

    def _fit(self, points: torch.Tensor, state: torch.Tensor, feats: torch.Tensor,
             labels: torch.Tensor | None) -> None:
        acts, sts = [], []
        for i in range(0, points.shape[0], FIT_CHUNK):
            pts = points[i:i + FIT_CHUNK]
            center, scale, frame = self.encoder.pose(pts, reference=self._reference(state[i:i + FIT_CHUNK]))
            code = EquivariantCode(center, scale, frame, None, None)  # type: ignore[arg-type]
            centres = self._centres(pts, None if labels is None else labels[i:i + FIT_CHUNK], code)
            acts.append(self._frame_actions(feats[i:i + FIT_CHUNK], code, centres))
            sts.append(self._frame_state(state[i:i + FIT_CHUNK], code))
        a, s = torch.cat(acts), torch.cat(sts)
        one = a.shape[0] < 2
        self.act_mean.copy_(a.mean(dim=0))
        self.act_std.copy_(torch.ones_like(self.act_std) if one else a.std(dim=0).clamp_min(MIN_SIGMA))
        self.state_mean.copy_(s.mean(dim=0))
        self.state_std.copy_(torch.ones_like(self.state_std) if one else s.std(dim=0).clamp_min(MIN_SIGMA))
        op = state.reshape(state.shape[0], 2, ARM_STATE)[..., 12]
        self.opening_mean.copy_(op.mean(dim=0))
        std = op.std(dim=0) if op.shape[0] > 1 else torch.zeros(2, device=op.device)
        # a constant opening (every episode starts open) carries no information: unit scale
        self.opening_std.copy_(torch.where(std > 1e-4, std, torch.ones_like(std)))

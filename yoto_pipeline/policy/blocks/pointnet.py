"""Point encoders: the SIM(3)-equivariant vector-neuron PointNet (BiDP, EquiBot) and the DP3 MLP
PointNet (plain, world frame).

SIM3Encoder canonicalizes the cloud by its centroid c and RMS radius s, so what it computes from
(x - c) / s is invariant to translation and scale; the vector-neuron backbone is rotation
equivariant; an equivariant frame R turns the vector features into invariant ones (R^T z). Under
x -> lam Q x + t (with the up vector -> Q up): c -> lam Q c + t, s -> lam s, R -> Q R, z -> Q z,
invariant features unchanged. The policy expresses actions in the same frame ((p - c) / s, then
R^T), which makes the whole policy SIM(3)-equivariant; with the up vector fixed to the table
normal (the world's z), that is every rotation about gravity, the symmetry of a tabletop and of
the geometric augmentation.

The frame must also be *stable*: similar clouds must get similar frames, or the same keypose lands
at unrelated frame coordinates in neighbouring demonstrations. A frame read off a randomly
initialized VN network ("frozen") is equivariant but not stable: on pull_drawer's quick dataset
(objects moved by <= 2 cm and 8 deg) it jumped by 40-180 deg between episodes, and BiDP then
planned 0.3 m off on training episodes. The default "gravity" frame is [u, up x u, up], u the
principal horizontal axis of the cloud, its sign set by the third moment along it (along the
minor axis when that one is clearly larger): on the same dataset it follows the objects' yaw.

The gravity frame is not stable enough where it matters most, though. On pull_drawer's cpu dataset
(24 rollouts x 25) its third moment flipped the frame by 180 deg in 34 of 600 episodes (6 of 24
rollouts), and on uncover_lid's near-square lid the principal axis itself wandered +-70 deg, so the
keyposes seen in the frame varied by 105 and 174 mm per step (std over episodes) where the world
frame leaves 25 and 42 mm: the network had to undo the frame's noise before it could learn the task.
The "workcell" frame therefore takes its rotation from the robots, which are part of the observation:
[d x up, d, up] with d the horizontal direction from the right arm's TCP to the left arm's in the
proprioception. The policy stays SIM(3)-equivariant under any similarity transform of the whole
observation (cloud, TCPs and up together), the symmetry of a workcell moved as one; what it gives
up is invariance to turning the objects alone, which the fixed arms break anyway (turned by 180 deg,
a box's left flap belongs to the right arm), and which the geometric augmentation teaches over the
yaw range that exists. BiDP and EquiBot use it by default (their configurations' encoder.frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..rotations import gram_schmidt
from .vn import VNLinear, VNLinearLeakyReLU, VNMaxPool, VNRadialLift, vn_mean_pool


@dataclass
class EquivariantCode:
    """What the SIM(3) encoder says about a batch of clouds."""
    center: torch.Tensor     # (B, 3) centroid, world
    scale: torch.Tensor      # (B,) RMS distance to the centroid
    frame: torch.Tensor      # (B, 3, 3) equivariant rotation, columns are world vectors
    vectors: torch.Tensor    # (B, 3, C) equivariant features (rotate with the cloud)
    invariant: torch.Tensor  # (B, 3 C) frame-expressed features (unchanged by similarity transforms)


def canonicalize(points: torch.Tensor, eps: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(B, N, 3) -> centred and scaled cloud, centroid (B, 3), RMS radius (B,)."""
    center = points.mean(dim=1)
    rel = points - center[:, None, :]
    scale = rel.pow(2).sum(-1).mean(dim=1).sqrt().clamp_min(eps)
    return rel / scale[:, None, None], center, scale


def knn_indices(x: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, 3) -> (B, N, k) nearest neighbours (itself excluded); distances are rotation, translation
    and scale invariant, so the graph is too."""
    with torch.no_grad():
        d = torch.cdist(x, x)
        return d.topk(k + 1, dim=-1, largest=False).indices[..., 1:]


class VNPointNet(nn.Module):
    """layers vector-neuron layers over points. Layer 1 lifts each point by radial gains (knn = 0) or
    sees its edges [x_j - x_i, x_i] averaged over k neighbours (knn > 0); every later layer sees the
    point's features beside their mean over the cloud, which is how global shape reaches each point
    and makes the features depend on more than first moments. Output: (B, 3, C)."""

    def __init__(self, hidden: int, layers: int = 4, knn: int = 0, slope: float = 0.2):
        super().__init__()
        if layers < 2:
            raise ValueError("VNPointNet needs at least 2 layers")
        self.knn = knn
        self.first = VNLinearLeakyReLU(2, hidden, slope) if knn else VNRadialLift(hidden)
        self.rest = nn.ModuleList(VNLinearLeakyReLU(3 * hidden, hidden, slope) for _ in range(layers - 2))
        self.pools = nn.ModuleList(VNMaxPool(hidden) for _ in range(layers))
        self.last = VNLinear(3 * hidden, hidden)
        self.out = VNLinear(2 * hidden, hidden)

    def _context(self, f: torch.Tensor, i: int) -> torch.Tensor:
        """Each point's features beside the cloud's mean and max-pooled features."""
        g = torch.cat([vn_mean_pool(f, dim=1), self.pools[i](f)], dim=-1)[:, None]
        return torch.cat([f, g.expand(-1, f.shape[1], -1, -1)], dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, _ = x.shape
        if self.knn:
            idx = knn_indices(x, self.knn)                                   # (B, N, k)
            nbr = x[torch.arange(B)[:, None, None], idx]                     # (B, N, k, 3)
            centre = x[:, :, None, :].expand_as(nbr)
            edges = torch.stack([nbr - centre, centre], dim=-1)              # (B, N, k, 3, 2)
            f = vn_mean_pool(self.first(edges), dim=2)                       # (B, N, 3, C)
        else:
            f = self.first(x)                                                # (B, N, 3, C)
        for i, layer in enumerate(self.rest):
            f = layer(self._context(f, i))
        f = self.last(self._context(f, len(self.rest)))
        pooled = torch.cat([vn_mean_pool(f, dim=1), self.pools[-1](f)], dim=-1)
        return self.out(pooled)                                              # (B, 3, C)


# the minor axis decides the frame's sign only when its third moment is this much larger than the
# major axis' (a cloud mirror-symmetric about its minor axis, e.g. a cylinder's visible half)
MINOR_SIGN_RATIO = 4.0


def gravity_frame(x: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """(B, N, 3) centred cloud, (B, 3) up vectors -> (B, 3, 3) frames with columns [u, up x u, up]:
    u the principal axis of the cloud's components orthogonal to up, signed by the third moment.
    Equivariant: rotating cloud and up by Q rotates the frame by Q (exactly, away from clouds whose
    horizontal spread is isotropic or whose third moments vanish, where no frame is stable)."""
    up = up / up.norm(dim=-1, keepdim=True)
    h = x - (x * up[:, None]).sum(-1, keepdim=True) * up[:, None]           # horizontal parts
    cov = h.transpose(1, 2) @ h / x.shape[1]                                 # (B, 3, 3), up in its kernel
    u = torch.linalg.eigh(cov).eigenvectors[..., 2]                          # largest eigenvalue
    v = torch.cross(up, u, dim=-1)
    a = ((h * u[:, None]).sum(-1) ** 3).mean(dim=1)
    b = ((h * v[:, None]).sum(-1) ** 3).mean(dim=1)
    sign = torch.where(a.abs() * MINOR_SIGN_RATIO >= b.abs(), torch.sign(a), torch.sign(b))
    sign = torch.where(sign == 0, torch.ones_like(sign), sign)[:, None]
    return torch.stack([u * sign, v * sign, up], dim=-1)


def workcell_frame(reference: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """(B, 3) reference vectors (the right-to-left TCP direction), (B, 3) up -> (B, 3, 3) frames with
    columns [d x up, d, up], d the reference's unit horizontal part. Equivariant: rotating reference
    and up by Q rotates the frame by Q."""
    up = up / up.norm(dim=-1, keepdim=True)
    d = reference - (reference * up).sum(-1, keepdim=True) * up
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return torch.stack([torch.cross(d, up, dim=-1), d, up], dim=-1)


# object_frame: how much anisotropy (0 round, 1 a line) the cloud's horizontal spread needs before
# its axis turns the frame half-way from the workcell's (a near-square lid, a bottle seen from all
# round stay with the workcell; a drawer cabinet, a bottle's visible half turn it)
OBJECT_FRAME_BLEND = 0.1


def object_frame(x: torch.Tensor, up: torch.Tensor, reference: torch.Tensor,
                 blend: float = OBJECT_FRAME_BLEND) -> torch.Tensor:
    """(B, N, 3) centred cloud, (B, 3) up, (B, 3) reference (the right-to-left TCP direction) ->
    (B, 3, 3): the workcell frame turned about up by the cloud's deviation from it.

    The deviation is the angle from the nearest workcell axis (e1 = d x up or e2 = d) to the
    principal axis of the cloud's horizontal spread, in (-45, 45] deg: read mod 90 deg, so neither
    the principal axis' sign (the gravity frame's 180 deg flips) nor which workcell axis it lies
    along matters. It is weighted by the spread's anisotropy against `blend` (the quadrupled-angle
    average of the two), so a cloud without a clear axis keeps the workcell's. A yaw of the objects
    alone (the augmentation's, a placement's) then turns the frame with them, which the workcell
    frame cannot: a yaw the cloud does not show (a round bottle) would leave its keyposes unexplained
    there. Equivariant: rotating cloud, reference and up by Q rotates the frame by Q."""
    W = workcell_frame(reference, up)                                        # columns e1, e2, up
    h = x @ W                                                                # (B, N, 3) workcell coordinates
    hx, hy = h[..., 0], h[..., 1]
    cxx, cyy, cxy = (hx * hx).mean(1), (hy * hy).mean(1), (hx * hy).mean(1)
    tr = (cxx + cyy).clamp_min(1e-12)
    c2, s2 = (cxx - cyy) / tr, 2.0 * cxy / tr                                # anisotropy * (cos 2t, sin 2t)
    a = torch.sqrt(c2 * c2 + s2 * s2).clamp_min(1e-12)
    c4, s4 = (c2 * c2 - s2 * s2) / a, 2.0 * c2 * s2 / a                      # anisotropy * (cos 4t, sin 4t)
    delta = torch.atan2(s4, c4 + blend) / 4.0
    cd, sd = torch.cos(delta)[:, None], torch.sin(delta)[:, None]
    e1, e2 = W[..., 0], W[..., 1]
    return torch.stack([cd * e1 + sd * e2, cd * e2 - sd * e1, W[..., 2]], dim=-1)


FRAMES = ("workcell", "object", "gravity", "frozen", "learned")


class SIM3Encoder(nn.Module):
    """Centroid/scale canonicalization + VN PointNet + equivariant frame.

    frame "workcell" (default): workcell_frame of the reference that forward(points, up, reference)
    is given (the policy passes the arms' TCP baseline from the proprioception).
    frame "object": object_frame, the workcell frame turned with the cloud's principal axis.
    frame "gravity": gravity_frame of the canonical cloud about the up vector (a buffer, the world's
    z; forward(points, up) takes another, e.g. to check full SO(3) equivariance).
    frame "frozen": the frame comes from a small VN PointNet of its own that keeps its seeded initial
    weights -- equivariant and fixed, but not stable (module docstring). frame "learned": the frame
    head reads the trained features (targets then drift with it; the policy tracks running
    statistics). Actions and proprioception are expressed in the frame, so it must not move while
    the policy learns: gravity and frozen frames do not."""

    def __init__(self, hidden: int, layers: int = 4, knn: int = 0, frame: str = "workcell", frame_hidden: int = 16):
        super().__init__()
        if frame not in FRAMES:
            raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
        self.hidden = hidden
        self.frame_mode = frame
        self.backbone = VNPointNet(hidden, layers, knn)
        self.register_buffer("up", torch.tensor([0.0, 0.0, 1.0]))
        self.frame_net = None
        if frame == "frozen":
            self.frame_net = VNPointNet(frame_hidden, 3, 0)
            self.frame_head = VNLinear(frame_hidden, 2)
            for p in list(self.frame_net.parameters()) + list(self.frame_head.parameters()):
                p.requires_grad_(False)
        elif frame == "learned":
            self.frame_head = VNLinear(hidden, 2)

    @property
    def invariant_dim(self) -> int:
        return 3 * self.hidden

    @property
    def needs_reference(self) -> bool:
        return self.frame_mode in ("workcell", "object")

    def _frame(self, x: torch.Tensor, z: torch.Tensor | None, up: torch.Tensor | None = None,
               reference: torch.Tensor | None = None) -> torch.Tensor:
        if self.frame_mode in ("gravity", "workcell", "object"):
            with torch.no_grad():
                up = self.up.to(x.dtype) if up is None else up.to(x.dtype)
                up = up.expand(x.shape[0], 3) if up.dim() == 1 else up
                if self.frame_mode == "gravity":
                    return gravity_frame(x, up)
                if reference is None:
                    raise ValueError(f"the {self.frame_mode} frame needs a reference vector (the arms' TCP baseline)")
                if self.frame_mode == "object":
                    return object_frame(x, up, reference.to(x.dtype))
                return workcell_frame(reference.to(x.dtype), up)
        if self.frame_net is not None:
            with torch.no_grad():
                f = self.frame_head(self.frame_net(x))                       # (B, 3, 2)
        else:
            f = self.frame_head(self.backbone(x) if z is None else z)
        return gram_schmidt(f[..., 0], f[..., 1])                            # (B, 3, 3)

    def pose(self, points: torch.Tensor, up: torch.Tensor | None = None,
             reference: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(center, scale, frame) alone; with any frame but a learned one this skips the backbone
        (normalizer fit)."""
        x, center, scale = canonicalize(points)
        if self.frame_mode == "learned":
            return center, scale, self._frame(x, self.backbone(x))
        return center, scale, self._frame(x, None, up, reference)

    def forward(self, points: torch.Tensor, up: torch.Tensor | None = None,
                reference: torch.Tensor | None = None) -> EquivariantCode:
        x, center, scale = canonicalize(points)
        z = self.backbone(x)                                                 # (B, 3, C)
        frame = self._frame(x, z, up, reference)
        inv = torch.einsum("bij,bic->bjc", frame, z).reshape(z.shape[0], -1)
        return EquivariantCode(center, scale, frame, z, inv)


class MLPPointNet(nn.Module):
    """DP3's encoder: a per-point MLP with LayerNorm, max-pooled, projected to out_dim; world frame."""

    def __init__(self, widths: tuple[int, ...] = (64, 128, 256), out_dim: int = 64):
        super().__init__()
        layers: list[nn.Module] = []
        cin = 3
        for w in widths:
            layers += [nn.Linear(cin, w), nn.LayerNorm(w), nn.ReLU()]
            cin = w
        self.mlp = nn.Sequential(*layers)
        self.proj = nn.Sequential(nn.Linear(cin, out_dim), nn.LayerNorm(out_dim))
        self.out_dim = out_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.proj(self.mlp(points).max(dim=1).values)

"""Training-time visibility cuts of the observed clouds (PolicyConfig.cloud_cut).

A training episode's cloud is what stereo saw of one rollout's initial scene, and the augmented
store multiplies it by rigid transforms only: the farthest-point sample of a transformed cloud is the
same point set transformed, so a policy sees each rollout's one view of its objects, 24 views on the
cpu profile. What stereo sees of a plain wall swings from placement to placement (open_box's shoe
box: 260-410 of a cloud's ~800 points on its near wall over the evaluation's five placements, which
moves the box's centroid, the policy's anchor, by up to 12 mm toward the camera), and a policy that
saw one view per rollout has not learnt to read the box through that swing. So each training step
cuts every cloud afresh: the points beyond a random plane (a uniformly random direction, a random
fraction up to cloud_cut of the stored points) are taken out, and the policy's num_points are taken
from the rest in the order a farthest-point sample of the whole stored cloud visits them. The keyposes stay where they are, so the anchor measured from a cut cloud moves
and the network learns to place the keyposes from the shape that is left. Inference is unchanged: it
samples the whole observed cloud as before.
"""
from __future__ import annotations

import numpy as np
import torch

from .sampling import farthest_point_indices


def in_sampling_order(points: np.ndarray, labels: np.ndarray, chunk: int = 512) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, P, 3) stored clouds and (N, P) labels, each cloud's points reordered as a farthest-point
    sample of all P takes them (from point 0, sampling.py): the first num_points are then the policy's
    usual sample, and the first num_points that survive a cut are the sample of what is left, at the
    spacing of a slightly larger sample of the whole cloud."""
    pts = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))
    lab = torch.from_numpy(np.ascontiguousarray(labels, dtype=np.int64))
    out, out_lab = torch.empty_like(pts), torch.empty_like(lab)
    for s in range(0, pts.shape[0], chunk):
        block = pts[s:s + chunk]
        # a sample of all P points is returned unordered (sampling.py), so sample P - 1 and append
        # the one point left
        head = farthest_point_indices(block, block.shape[1] - 1)
        seen = torch.zeros(block.shape[:2], dtype=torch.bool).scatter_(1, head, True)
        idx = torch.cat([head, (~seen).to(torch.int8).argmax(dim=1, keepdim=True)], dim=1)
        out[s:s + chunk] = torch.gather(block, 1, idx[..., None].expand(-1, -1, 3))
        out_lab[s:s + chunk] = torch.gather(lab[s:s + chunk], 1, idx)
    return out, out_lab


def cut_and_sample(points: torch.Tensor, labels: torch.Tensor, num_points: int, max_fraction: float,
                   generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, P, 3) clouds in sampling order (in_sampling_order) and (B, P) labels -> (B, num_points, 3),
    (B, num_points): per cloud, a random fraction in [0, max_fraction) of its points beyond a plane of
    random direction removed, and the first num_points of the rest in sampling order kept. Where fewer
    than num_points are left (a store that holds only as many points as the policy samples), the
    missing ones are copies of random kept points, so that the centroid and spread the encoder
    normalizes by are those of what is left."""
    B, P, _ = points.shape
    if num_points > P:
        raise ValueError(f"cannot sample {num_points} points from clouds of {P}")
    direction = torch.randn(B, 3, generator=generator, dtype=torch.float64)
    direction = direction / direction.norm(dim=1, keepdim=True).clamp_min(1e-12)
    fraction = torch.rand(B, generator=generator, dtype=torch.float64) * max_fraction
    n_cut = (fraction * P).floor().long().clamp(max=P - 1)
    along = (points.to(torch.float64) * direction[:, None, :]).sum(-1)                # (B, P)
    rank = along.argsort(dim=1, descending=True).argsort(dim=1)                         # 0 = farthest out
    cut = rank < n_cut[:, None]
    # kept points first, each group in sampling order (a stable sort on the cut flag)
    order = torch.argsort(cut.to(torch.int8), dim=1, stable=True)
    n_keep = (P - n_cut)[:, None]
    slot = torch.arange(num_points).expand(B, num_points)
    refill = (torch.rand(B, num_points, generator=generator, dtype=torch.float64) * n_keep).long()
    idx = torch.gather(order, 1, torch.where(slot < n_keep, slot, refill))
    return torch.gather(points, 1, idx[..., None].expand(-1, -1, 3)), torch.gather(labels, 1, idx)

"""Point-cloud subsampling shared by the dataset reader (training) and the loaded policy (inference)."""
from __future__ import annotations

import numpy as np
import torch


def farthest_point_indices(points: torch.Tensor, count: int) -> torch.Tensor:
    """(B, P, 3) -> (B, count) indices of a farthest-point sample that starts at point 0.

    Deterministic (no random start) and invariant to rotating, translating or uniformly scaling the
    cloud, up to exact distance ties, so the equivariant policy sees the same points after a
    similarity transform of its input."""
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, P, 3), got {tuple(points.shape)}")
    B, P, _ = points.shape
    if count > P:
        raise ValueError(f"cannot sample {count} points from a cloud of {P}")
    if count == P:
        return torch.arange(P).expand(B, P).clone()
    pts = points.to(torch.float64)
    chosen = torch.zeros(B, count, dtype=torch.long)
    dist = torch.full((B, P), float("inf"), dtype=torch.float64)
    last = torch.zeros(B, dtype=torch.long)
    rows = torch.arange(B)
    for i in range(1, count):
        d = ((pts - pts[rows, last][:, None, :]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        last = dist.argmax(dim=1)
        chosen[:, i] = last
    return chosen


def farthest_point_indices_np(points: np.ndarray, count: int) -> np.ndarray:
    """The same sample as farthest_point_indices for one (P, 3) cloud, in numpy: at batch 1 the
    per-iteration overhead of torch ops dominates (2048 -> 256 points: ~27 ms in torch, a few ms here),
    and planning subsamples one cloud at a time."""
    pts = np.asarray(points, dtype=np.float64)
    P = pts.shape[0]
    if count > P:
        raise ValueError(f"cannot sample {count} points from a cloud of {P}")
    chosen = np.zeros(count, dtype=np.int64)
    dist = np.full(P, np.inf)
    last = 0
    for i in range(1, count):
        diff = pts - pts[last]
        np.minimum(dist, np.einsum("ij,ij->i", diff, diff), out=dist)
        last = int(dist.argmax())
        chosen[i] = last
    return chosen


def subsample(points: np.ndarray, count: int, chunk: int = 512, labels: np.ndarray | None = None):
    """(E, P, 3) or (P, 3) numpy clouds -> the same with `count` farthest-point-sampled points; with
    labels ((E, P) or (P,), one per point) returns (points, labels) sampled alike."""
    arr = np.asarray(points, dtype=np.float32)
    lab = None if labels is None else np.asarray(labels)
    if lab is not None and lab.shape != arr.shape[:-1]:
        raise ValueError(f"labels must be one per point {arr.shape[:-1]}, got {lab.shape}")
    single = arr.ndim == 2
    if single:
        idx = farthest_point_indices_np(arr, count) if arr.shape[0] != count else np.arange(count)
        return arr[idx] if lab is None else (arr[idx], lab[idx])
    if arr.shape[1] == count:
        out = arr.copy()
        return out if lab is None else (out, lab.copy())
    out = np.empty((arr.shape[0], count, 3), dtype=np.float32)
    out_lab = None if lab is None else np.empty((arr.shape[0], count), dtype=lab.dtype)
    for s in range(0, arr.shape[0], chunk):
        block = torch.from_numpy(arr[s:s + chunk])
        idx = farthest_point_indices(block, count)
        out[s:s + chunk] = torch.gather(block, 1, idx[..., None].expand(-1, -1, 3)).numpy()
        if out_lab is not None:
            out_lab[s:s + chunk] = np.take_along_axis(lab[s:s + chunk], idx.numpy(), axis=1)
    return out if lab is None else (out, out_lab)

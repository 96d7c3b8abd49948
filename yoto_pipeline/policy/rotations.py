"""Rotation conversions shared by the action layout (numpy) and the networks (torch).

Rotations reach the networks as the first two columns of the matrix (the 6-d form of the
proprioception), not as rotation vectors: the 6-d form is continuous and each column is a plain
3-vector, so a world rotation Q acts on it as Q @ column, which is what the equivariant layers need.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation


def rotvec_to_columns(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 6): first column then second column of the matrix."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    mats = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix()
    six = np.concatenate([mats[:, :, 0], mats[:, :, 1]], axis=-1)
    return six.reshape(rotvec.shape[:-1] + (6,))


def columns_to_matrix(six: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """(..., 6) two (not necessarily orthonormal) columns -> (..., 3, 3) by Gram-Schmidt."""
    six = np.asarray(six, dtype=np.float64)
    a, b = six[..., :3], six[..., 3:6]
    x = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), eps)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), eps)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def columns_to_rotvec(six: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3) rotation vectors (angle in [0, pi])."""
    six = np.asarray(six, dtype=np.float64)
    mats = columns_to_matrix(six).reshape(-1, 3, 3)
    return Rotation.from_matrix(mats).as_rotvec().reshape(six.shape[:-1] + (3,))


def gram_schmidt(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Two batches of 3-vectors (..., 3) -> rotation matrices (..., 3, 3) with columns x, y, x cross y.
    Equivariant: gram_schmidt(Q a, Q b) = Q gram_schmidt(a, b) for Q in SO(3)."""
    x = a / a.norm(dim=-1, keepdim=True).clamp_min(eps)
    b = b - (x * b).sum(dim=-1, keepdim=True) * x
    y = b / b.norm(dim=-1, keepdim=True).clamp_min(eps)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix from a numpy Generator (tests and benchmarks)."""
    q = rng.normal(size=4)
    return Rotation.from_quat(q / np.linalg.norm(q)).as_matrix()

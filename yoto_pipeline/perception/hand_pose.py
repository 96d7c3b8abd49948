"""3D hand orientation: Algorithm 1 of the paper ("3D Hand Pose Calculation"), then the glove's
hand-to-gripper convention (demo.glove.HAND_TO_TCP).

Algorithm 1, as the paper writes it, from the wrist p_wri, index fingertip p_ind and ring fingertip
p_ring:
    l_iw = p_ind - p_wri,  l_rw = p_ring - p_wri               (two 3D lines)
    v_z = cross(l_iw, l_rw);  v_z <- v_z / (|v_z| + 1e-8)        (Z axis, palm normal)
    v_y = (l_iw + l_rw) / 2;  v_y <- v_y / (|v_y| + 1e-8)        (middle line, Y axis)
    v_x = cross(v_y, v_z)                                        (X axis)
    return concatenate([v_x, v_y, v_z])                          (3x3: the axes as columns)
v_z is orthogonal to both lines and so to their mean v_y: the result is a rotation whenever the
three points are not collinear. The gripper (TCP) frame is then R_world_tcp = R_alg1 @ HAND_TO_TCP.
"""
from __future__ import annotations

import numpy as np

from ..demo import glove

EPS = 1e-8
HAND_TO_TCP = np.asarray(glove.HAND_TO_TCP, float)


def algorithm1(p_wri: np.ndarray, p_ind: np.ndarray, p_ring: np.ndarray) -> np.ndarray:
    """The paper's Algorithm 1 on (..., 3) points (any leading shape): (..., 3, 3) matrices whose
    columns are v_x, v_y, v_z. NaN inputs give NaN outputs."""
    p_wri, p_ind, p_ring = (np.asarray(p, float) for p in (p_wri, p_ind, p_ring))
    l_iw = p_ind - p_wri
    l_rw = p_ring - p_wri
    v_z = np.cross(l_iw, l_rw)
    v_z = v_z / (np.linalg.norm(v_z, axis=-1, keepdims=True) + EPS)
    v_y = (l_iw + l_rw) / 2.0
    v_y = v_y / (np.linalg.norm(v_y, axis=-1, keepdims=True) + EPS)
    v_x = np.cross(v_y, v_z)
    return np.stack([v_x, v_y, v_z], axis=-1)


def tcp_rotation(p_wri: np.ndarray, p_ind: np.ndarray, p_ring: np.ndarray) -> np.ndarray:
    """Gripper-equivalent orientation (..., 3, 3) in the frame of the points: Alg. 1 @ HAND_TO_TCP."""
    return algorithm1(p_wri, p_ind, p_ring) @ HAND_TO_TCP


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(...,) bool: orthonormal with determinant +1 within tol."""
    R = np.asarray(R, float)
    eye = np.broadcast_to(np.eye(3), R.shape)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2)) < tol
    return ortho & (np.abs(np.linalg.det(R) - 1.0) < tol)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) between rotations, elementwise over leading dimensions (from the
    chordal distance |Ra - Rb|_F = 2 sqrt(2) sin(angle / 2): well conditioned at small angles)."""
    Ra, Rb = np.asarray(Ra, float), np.asarray(Rb, float)
    chord = np.linalg.norm(Ra - Rb, axis=(-2, -1)) / (2.0 * np.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(chord, 0.0, 1.0)))


def slerp_rotations(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotations along the geodesic from R0 to R1 at fractions s (K,) -> (K, 3, 3)."""
    R0, R1 = np.asarray(R0, float), np.asarray(R1, float)
    s = np.atleast_1d(np.asarray(s, float))
    rel = R0.T @ R1
    angle = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-9:
        return np.repeat(R0[None], len(s), axis=0)
    if np.pi - angle < 1e-6:  # half-turn: axis from the symmetric part
        w, v = np.linalg.eigh((rel + rel.T) / 2.0)
        axis = v[:, np.argmax(w)]
    else:
        axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / (2 * np.sin(angle))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    th = s * angle
    exp = (np.eye(3)[None] + np.sin(th)[:, None, None] * K[None]
           + (1 - np.cos(th))[:, None, None] * (K @ K)[None])
    return R0[None] @ exp

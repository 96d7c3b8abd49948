"""A predicted action as the executor takes it: [pos 3, rotvec 3, grip] -> TCP pose and gripper state,
shared by keypose plans (trial.predicted_keyframes) and dense plans (dense.dense_waypoints)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from . import EvaluationError

GRIP_THRESHOLD = 0.5   # predicted grip >= this: closed (1 closed, 0 open)


def action_pose(a7: np.ndarray) -> np.ndarray:
    """[pos 3, rotvec 3, grip] -> 4x4 TCP pose."""
    a7 = np.asarray(a7, float)
    if not np.all(np.isfinite(a7[:6])):
        raise EvaluationError(f"the policy predicted a non-finite keypose {a7.round(4).tolist()}", reason="plan")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(a7[3:6]).as_matrix()
    T[:3, 3] = a7[:3]
    return T


__all__ = ["GRIP_THRESHOLD", "action_pose"]

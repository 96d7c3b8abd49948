"""The fixed binocular camera: MJCF cameras, OpenCV-convention calibration and rendering."""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..spec.workcell import CameraSpec


def _normalize(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def left_camera_axes(cam: CameraSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, down, forward) unit vectors of the left camera in the world: the OpenCV axes."""
    forward = _normalize(np.subtract(cam.look_at, cam.position))
    right = _normalize(np.cross(forward, cam.up))
    down = np.cross(forward, right)
    return right, down, forward


def camera_positions(cam: CameraSpec) -> dict[str, np.ndarray]:
    right, _, _ = left_camera_axes(cam)
    left = np.asarray(cam.position, float)
    return {"left": left, "right": left + cam.baseline_m * right}


def camera_mjcf(cam: CameraSpec) -> str:
    right, down, _ = left_camera_axes(cam)
    up = -down
    axes = " ".join(f"{v:.9g}" for v in (*right, *up))
    out = []
    for name, pos in camera_positions(cam).items():
        p = " ".join(f"{v:.9g}" for v in pos)
        out.append(f'<camera name="cam_{name}" pos="{p}" xyaxes="{axes}" fovy="{cam.fovy_deg}"/>')
    return "\n".join(out)


@dataclass(frozen=True)
class StereoCalibration:
    """OpenCV pinhole calibration of the rig; T_world_camera is the left camera's hand-eye pose."""
    width: int
    height: int
    K_left: np.ndarray
    K_right: np.ndarray
    dist_left: np.ndarray
    dist_right: np.ndarray
    R_right_left: np.ndarray   # rotation taking left-camera coordinates to right-camera coordinates
    t_right_left: np.ndarray   # translation of the same transform (m)
    T_world_camera: np.ndarray  # 4x4, left camera (OpenCV axes) in the world

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.t_right_left))

    def to_json(self) -> str:
        return json.dumps({
            "image_size": [self.width, self.height],
            "K_left": self.K_left.tolist(), "K_right": self.K_right.tolist(),
            "dist_left": self.dist_left.tolist(), "dist_right": self.dist_right.tolist(),
            "R_right_left": self.R_right_left.tolist(), "t_right_left": self.t_right_left.tolist(),
            "T_world_camera": self.T_world_camera.tolist(),
        }, indent=2)


def intrinsics(cam: CameraSpec) -> np.ndarray:
    f = 0.5 * cam.height / np.tan(np.radians(cam.fovy_deg) / 2)
    return np.array([[f, 0, (cam.width - 1) / 2], [0, f, (cam.height - 1) / 2], [0, 0, 1.0]])


def calibration(cam: CameraSpec) -> StereoCalibration:
    right, down, forward = left_camera_axes(cam)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([right, down, forward])
    T[:3, 3] = cam.position
    K = intrinsics(cam)
    return StereoCalibration(cam.width, cam.height, K, K.copy(), np.zeros(5), np.zeros(5),
                             np.eye(3), np.array([-cam.baseline_m, 0.0, 0.0]), T)

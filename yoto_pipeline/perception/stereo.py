"""Stereo geometry of the binocular rig for perception: triangulation of matched keypoints, epipolar
search windows in the right image, and StereoSGBM depth computed only in small windows (the paper
awakens the right view only where 3D is needed).

Conventions (world.camera): OpenCV pinhole cameras, pixel (x = column, y = row); a point p_left in
left-camera coordinates is p_right = R_right_left @ p_left + t_right_left in the right camera;
T_world_camera is the left camera's pose in the world. Any K, R, t and distortion are handled: the
rig is rectified (cv2.stereoRectify) for SGBM unless it already is (identical K, R = I, t along
-x, no distortion: the synthetic workcell), in which case no image is resampled.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..world.camera import StereoCalibration
from .errors import PerceptionError

_RECT_PAD = 160  # rectification maps cover this many pixels beyond each image border


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]], float)


@dataclass
class SGBMParams:
    """StereoSGBM settings for local windows (disparity range comes from the depth range asked)."""
    block_size: int = 5
    uniqueness_ratio: int = 8
    speckle_window: int = 40
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 31


@dataclass
class DepthWindow:
    """StereoSGBM result on one window of the rectified left image.

    x0, y0: the window's top-left pixel in rectified-left coordinates; rgb: (h, w, 3) rectified left
    pixels; disparity: (h, w) float32 pixels, NaN where SGBM gave none. points_world(mask) lifts the
    chosen pixels only.
    """
    x0: int
    y0: int
    rgb: np.ndarray
    disparity: np.ndarray
    rig: "StereoRig"

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.disparity)

    def points_world(self, mask: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) world points of the window pixels in mask (default: every valid pixel), row-major."""
        m = self.valid if mask is None else (np.asarray(mask, bool) & self.valid)
        ys, xs = np.nonzero(m)
        return self.rig.rectified_to_world(xs + self.x0, ys + self.y0, self.disparity[ys, xs])


class StereoRig:
    """Geometry of one calibrated binocular camera, precomputed once per video."""

    def __init__(self, calib: StereoCalibration, rectify: bool = True):
        """rectify=False: matching, projection and triangulation only (no dense-stereo rectification;
        for a rig whose second camera is not to the right of the first, such as the swapped rig)."""
        self.calib = calib
        self.width, self.height = int(calib.width), int(calib.height)
        self.K_left = np.asarray(calib.K_left, float).reshape(3, 3)
        self.K_right = np.asarray(calib.K_right, float).reshape(3, 3)
        self.dist_left = np.asarray(calib.dist_left, float).ravel()
        self.dist_right = np.asarray(calib.dist_right, float).ravel()
        self.R = np.asarray(calib.R_right_left, float).reshape(3, 3)
        self.t = np.asarray(calib.t_right_left, float).ravel()
        T = np.asarray(calib.T_world_camera, float).reshape(4, 4)
        self.R_world_cam, self.t_world_cam = T[:3, :3].copy(), T[:3, 3].copy()
        if not np.all(np.isfinite(self.K_left)) or not np.all(np.isfinite(self.K_right)):
            raise PerceptionError("calibration intrinsics are not finite", source="calibration")
        self.baseline_m = float(np.linalg.norm(self.t))
        if self.baseline_m <= 0:
            raise PerceptionError("calibration baseline is zero: no stereo", source="calibration")
        self.P_left = self.K_left @ np.hstack([np.eye(3), np.zeros((3, 1))])
        self.P_right = self.K_right @ np.hstack([self.R, self.t[:, None]])
        self.F = np.linalg.inv(self.K_right).T @ _skew(self.t) @ self.R @ np.linalg.inv(self.K_left)
        self.focal_px = float(0.5 * (self.K_left[0, 0] + self.K_left[1, 1]))
        self._distorted = {"left": bool(np.any(self.dist_left != 0)), "right": bool(np.any(self.dist_right != 0))}
        self.is_rectified = (np.allclose(self.K_left, self.K_right, atol=1e-9)
                             and abs(self.K_left[0, 0] - self.K_left[1, 1]) < 1e-9 and self.K_left[0, 1] == 0
                             and np.allclose(self.R, np.eye(3), atol=1e-12)
                             and abs(self.t[1]) < 1e-12 and abs(self.t[2]) < 1e-12 and self.t[0] < 0
                             and not any(self._distorted.values()))
        if self.is_rectified:
            self.R_rect = np.eye(3)
            self.f_rect = float(self.K_left[0, 0])
            self.c_rect = (float(self.K_left[0, 2]), float(self.K_left[1, 2]))
            self.b_rect = self.baseline_m
            self._maps = None
        elif rectify:
            self._init_rectification()
        else:
            self.R_rect = None
            self._maps = None

    # ----------------------------------------------------------------------- frames
    def camera_to_world(self, p_cam: np.ndarray) -> np.ndarray:
        return np.asarray(p_cam, float) @ self.R_world_cam.T + self.t_world_cam

    def world_to_camera(self, p_world: np.ndarray) -> np.ndarray:
        return (np.asarray(p_world, float) - self.t_world_cam) @ self.R_world_cam

    def project(self, points_world: np.ndarray, which: str = "left") -> np.ndarray:
        """(N, 2) pixels (with distortion) of world points in the left or right image."""
        p = self.world_to_camera(np.asarray(points_world, float).reshape(-1, 3))
        if which == "right":
            p = p @ self.R.T + self.t
            K, d = self.K_right, self.dist_right
        else:
            K, d = self.K_left, self.dist_left
        if not len(p):
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, d)
        return uv.reshape(-1, 2)

    def undistort(self, uv: np.ndarray, which: str = "left") -> np.ndarray:
        """Ideal (distortion-free) pixel coordinates of image pixels; NaN rows stay NaN."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if not self._distorted[which] or not len(uv):
            return uv.copy()
        K, d = (self.K_left, self.dist_left) if which == "left" else (self.K_right, self.dist_right)
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if ok.any():
            out[ok] = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), K, d, P=K).reshape(-1, 2)
        return out

    def backproject_left(self, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
        """World points of left pixels at optical-axis depth z (m)."""
        uv = self.undistort(uv, "left")
        z = np.broadcast_to(np.asarray(z, float), (len(uv),))
        ray = np.column_stack([uv, np.ones(len(uv))]) @ np.linalg.inv(self.K_left).T
        return self.camera_to_world(ray * z[:, None])

    # ----------------------------------------------------------------------- matched keypoints
    def triangulate(self, uv_left: np.ndarray, uv_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) of matched pixels (cv2.triangulatePoints on the P matrices) and the
        larger of the two reprojection errors (N,) in pixels; NaN where either pixel is NaN or the
        point falls behind a camera."""
        ul = self.undistort(uv_left, "left")
        ur = self.undistort(uv_right, "right")
        n = len(ul)
        pts = np.full((n, 3), np.nan)
        err = np.full(n, np.nan)
        ok = np.isfinite(ul).all(axis=1) & np.isfinite(ur).all(axis=1)
        if not ok.any():
            return pts, err
        X = cv2.triangulatePoints(self.P_left, self.P_right, ul[ok].T.copy(), ur[ok].T.copy())
        with np.errstate(divide="ignore", invalid="ignore"):
            p_cam = (X[:3] / X[3]).T
        pl = p_cam @ self.K_left.T
        pr = (p_cam @ self.R.T + self.t) @ self.K_right.T
        front = (pl[:, 2] > 0) & (pr[:, 2] > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.maximum(np.linalg.norm(pl[:, :2] / pl[:, 2:] - ul[ok], axis=1),
                           np.linalg.norm(pr[:, :2] / pr[:, 2:] - ur[ok], axis=1))
        idx = np.flatnonzero(ok)
        pts[idx[front]] = self.camera_to_world(p_cam[front])
        err[idx[front]] = e[front]
        return pts, err

    def epipolar_distance(self, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
        """Distance (px, ideal coordinates) of right pixels from the epipolar lines of left pixels."""
        ul = self.undistort(uv_left, "left")
        ur = self.undistort(uv_right, "right")
        lines = np.column_stack([ul, np.ones(len(ul))]) @ self.F.T
        num = np.abs(np.sum(lines[:, :2] * ur, axis=1) + lines[:, 2])
        return num / np.linalg.norm(lines[:, :2], axis=1)

    def epipolar_windows(self, uv_left: np.ndarray, z_min: float, z_max: float,
                         pad: np.ndarray | float) -> np.ndarray:
        """(N, 4) int boxes (x0, y0, x1, y1; x1, y1 exclusive) in the right image that contain the
        match of each left pixel for any depth in [z_min, z_max], padded by pad pixels and clipped
        to the image; rows of -1 where the box is empty or the pixel is NaN."""
        uv = self.undistort(uv_left, "left")
        n = len(uv)
        out = -np.ones((n, 4), int)
        ok = np.isfinite(uv).all(axis=1)
        if not ok.any():
            return out
        zs = np.geomspace(z_min, z_max, 7)
        rays = np.column_stack([uv[ok], np.ones(ok.sum())]) @ np.linalg.inv(self.K_left).T
        p = rays[:, None, :] * zs[None, :, None]
        pr = p.reshape(-1, 3) @ self.R.T + self.t
        front = pr[:, 2] > 1e-6
        pr = np.where(front[:, None], pr, np.array([0.0, 0.0, 1.0]))
        q, _ = cv2.projectPoints(pr.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K_right, self.dist_right)
        q = q.reshape(-1, len(zs), 2)
        front = front.reshape(-1, len(zs))
        pad = np.broadcast_to(np.asarray(pad, float), (n,))[ok]
        for j, i in enumerate(np.flatnonzero(ok)):
            if not front[j].any():
                continue
            qq = q[j][front[j]]
            x0 = int(np.floor(qq[:, 0].min() - pad[j]))
            x1 = int(np.ceil(qq[:, 0].max() + pad[j])) + 1
            y0 = int(np.floor(qq[:, 1].min() - pad[j]))
            y1 = int(np.ceil(qq[:, 1].max() + pad[j])) + 1
            x0, y0 = max(x0, 0), max(y0, 0)
            x1, y1 = min(x1, self.width), min(y1, self.height)
            if x1 > x0 and y1 > y0:
                out[i] = (x0, y0, x1, y1)
        return out

    def rectified_to_world(self, x: np.ndarray, y: np.ndarray, disparity: np.ndarray) -> np.ndarray:
        """World points (N, 3) of rectified-left pixels (x, y) with disparities (px)."""
        x, y, d = (np.asarray(v, float).ravel() for v in (x, y, disparity))
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self.f_rect * self.b_rect / d
        p_rect = np.column_stack([(x - self.c_rect[0]) * z / self.f_rect, (y - self.c_rect[1]) * z / self.f_rect, z])
        return self.camera_to_world(p_rect @ self.R_rect)  # rectified-left -> left camera: R_rect^T p

    def disparity_range(self, z_min: float, z_max: float) -> tuple[float, float]:
        """Rectified disparity interval (px) of depths [z_min, z_max] (m)."""
        return self.f_rect * self.b_rect / z_max, self.f_rect * self.b_rect / z_min

    # ----------------------------------------------------------------------- local dense depth
    def _init_rectification(self) -> None:
        size = (self.width, self.height)
        R1, R2, P1, P2, _Q, _r1, _r2 = cv2.stereoRectify(
            self.K_left, self.dist_left.reshape(1, -1), self.K_right, self.dist_right.reshape(1, -1), size,
            self.R, self.t.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
        self.R_rect = R1
        self.f_rect = float(P1[0, 0])
        self.c_rect = (float(P1[0, 2]), float(P1[1, 2]))
        self.b_rect = float(-P2[0, 3] / P2[0, 0])
        if self.b_rect <= 0:
            raise PerceptionError("the right camera is not to the right of the left one after rectification "
                                  f"(rectified baseline {self.b_rect:.4f} m)", source="calibration")
        pad = _RECT_PAD
        padded = (self.width + 2 * pad, self.height + 2 * pad)
        shift = np.array([[1, 0, pad], [0, 1, pad], [0, 0, 1]], float)
        self._maps = {
            "left": cv2.initUndistortRectifyMap(self.K_left, self.dist_left, R1, shift @ P1, padded, cv2.CV_32FC1),
            "right": cv2.initUndistortRectifyMap(self.K_right, self.dist_right, R2, shift @ P2, padded, cv2.CV_32FC1),
        }

    def to_rectified_left(self, uv: np.ndarray) -> np.ndarray:
        """Rectified-left pixel coordinates of left-image pixels (identity for a rectified rig)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if self.is_rectified or not len(uv):
            return uv.copy()
        out = np.full_like(uv, np.nan)
        ok = np.isfinite(uv).all(axis=1)
        if ok.any():
            P = np.array([[self.f_rect, 0, self.c_rect[0]], [0, self.f_rect, self.c_rect[1]], [0, 0, 1]])
            out[ok] = cv2.undistortPoints(uv[ok].reshape(-1, 1, 2), self.K_left, self.dist_left,
                                          R=self.R_rect, P=P).reshape(-1, 2)
        return out

    def _sample(self, image: np.ndarray, which: str, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Rectified pixels [y0:y1, x0:x1] of one image; zeros outside it."""
        h, w = y1 - y0, x1 - x0
        if self._maps is None:
            out = np.zeros((h, w) + image.shape[2:], image.dtype)
            sx0, sy0 = max(x0, 0), max(y0, 0)
            sx1, sy1 = min(x1, image.shape[1]), min(y1, image.shape[0])
            if sx1 > sx0 and sy1 > sy0:
                out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = image[sy0:sy1, sx0:sx1]
            return out
        mx, my = self._maps[which]
        p = _RECT_PAD
        H, W = mx.shape
        ax0, ay0 = x0 + p, y0 + p
        bx0, by0, bx1, by1 = max(ax0, 0), max(ay0, 0), min(ax0 + w, W), min(ay0 + h, H)
        out = np.zeros((h, w) + image.shape[2:], image.dtype)
        if bx1 > bx0 and by1 > by0:
            out[by0 - ay0:by1 - ay0, bx0 - ax0:bx1 - ax0] = cv2.remap(
                image, mx[by0:by1, bx0:bx1], my[by0:by1, bx0:bx1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return out

    def depth_window(self, left: np.ndarray, right: np.ndarray, box: tuple[int, int, int, int],
                     z_min: float, z_max: float, params: SGBMParams | None = None) -> DepthWindow:
        """StereoSGBM disparity and world points on the rectified-left window box = (x0, y0, x1, y1)
        (x1, y1 exclusive), searching only disparities of depths in [z_min, z_max]."""
        params = params or SGBMParams()
        x0, y0, x1, y1 = (int(v) for v in box)
        if x1 <= x0 or y1 <= y0:
            raise PerceptionError(f"empty depth window {box}")
        if not 0 < z_min < z_max:
            raise PerceptionError(f"depth range [{z_min}, {z_max}] m is not a positive interval")
        d_lo, d_hi = self.disparity_range(z_min, z_max)
        shift = max(int(np.floor(d_lo)) - 2, 0)
        n_disp = int(16 * np.ceil((d_hi - shift + 3) / 16))
        margin = n_disp + params.block_size // 2 + 1
        c0 = x0 - margin
        lw = self._sample(left, "left", c0, y0, x1, y1)
        rw = self._sample(right, "right", c0 - shift, y0, x1 - shift, y1)
        bs = params.block_size
        sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=n_disp, blockSize=bs,
                                     P1=8 * 3 * bs * bs, P2=32 * 3 * bs * bs,
                                     disp12MaxDiff=params.disp12_max_diff, preFilterCap=params.pre_filter_cap,
                                     uniquenessRatio=params.uniqueness_ratio,
                                     speckleWindowSize=params.speckle_window, speckleRange=params.speckle_range,
                                     mode=cv2.STEREO_SGBM_MODE_SGBM)
        raw = sgbm.compute(cv2.cvtColor(lw, cv2.COLOR_RGB2GRAY), cv2.cvtColor(rw, cv2.COLOR_RGB2GRAY))
        raw = raw[:, margin:].astype(np.float32) / 16.0
        disp = np.where(raw > 0, raw + shift, np.nan).astype(np.float32)
        # the search reaches >= 2 px beyond [d_lo, d_hi]; a surface outside it piles up at the search
        # limits, which lie outside the interval kept
        disp[(disp < d_lo) | (disp > d_hi)] = np.nan
        return DepthWindow(x0, y0, np.ascontiguousarray(lw[:, margin:]), disp, self)

    def keypoint_points(self, left: np.ndarray, right: np.ndarray, uv_left: np.ndarray, z_min: float,
                        z_max: float, radius_px: float = 3.0, params: SGBMParams | None = None) -> np.ndarray:
        """World points (N, 3) of left keypoints from the median SGBM disparity within radius_px of
        each (one SGBM window over their bounding box); NaN where none is valid."""
        uv = np.asarray(uv_left, float).reshape(-1, 2)
        out = np.full((len(uv), 3), np.nan)
        rect = self.to_rectified_left(uv)
        ok = np.isfinite(rect).all(axis=1)
        if not ok.any():
            return out
        r = int(np.ceil(radius_px)) + 1
        x0, y0 = np.floor(rect[ok].min(axis=0)).astype(int) - r
        x1, y1 = np.ceil(rect[ok].max(axis=0)).astype(int) + r + 1
        win = self.depth_window(left, right, (x0, y0, x1, y1), z_min, z_max, params)
        ys, xs = np.mgrid[win.y0:win.y0 + win.disparity.shape[0], win.x0:win.x0 + win.disparity.shape[1]]
        for i in np.flatnonzero(ok):
            near = ((xs - rect[i, 0]) ** 2 + (ys - rect[i, 1]) ** 2 <= radius_px ** 2) & win.valid
            if near.any():
                d = float(np.median(win.disparity[near]))
                out[i] = self.rectified_to_world(rect[i, :1], rect[i, 1:], np.array([d]))[0]
        return out

"""Open/closed state of each hand from hand-object contact (the paper: "if there is contact, the hand
is considered closed"), not from the hand's shape.

Per frame and hand, where it is needed (the hand is near one of the observed objects, or already
closed and maybe carrying one):
1. StereoSGBM depth in a window around the hand only (stereo.StereoRig.depth_window), limited to
   depths around the hand;
2. object points = the window's pixels that are not the glove (its fabric colour, glove.
   GLOVE_BASE_RGB: near-white, low saturation, judged by chromaticity so that shading does not
   matter; dilated to drop the matcher's edge fattening), not a marker of either hand (the detected
   ones' discs, and any pure-colour pixel: a half-hidden marker the detector skipped), textured
   enough for a trustworthy disparity, and above the table plane;
3. per fingertip, a robust distance to those points (the k-th nearest, so a few stray matches do not
   count);
4. a hysteresis on the number of touching fingertips (closer than touch_on_m to close, farther than
   touch_off_m to open again), then runs shorter than min_duration_frames are merged into their
   neighbours, so the state does not flicker.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ..demo import glove
from .stereo import SGBMParams, StereoRig


@dataclass(frozen=True)
class ContactConfig:
    touch_on_m: float = 0.032        # fingertip (marker centre) to object points: touching below this
    touch_off_m: float = 0.042       # ... and no longer touching above this
    min_fingertips: int = 1          # touching fingertips needed for "closed"
    kth_point: int = 4               # robust nearest distance: the k-th nearest object point
    min_duration_frames: int = 3     # shorter runs of one state are merged into their neighbours
    window_margin_m: float = 0.06    # window = the hand's markers' box plus this much around
    depth_margin_m: float = 0.15     # depths searched: the hand's markers' depths +- this
    table_z_m: float = 0.0           # table plane (world z); points below table_z + table_eps are table
    table_eps_m: float = 0.012
    glove_chroma_tol: float = 0.012  # |(B-R)/(R+G+B)|, |(G-R)/(R+G+B)| off the glove fabric's
    glove_v_min: int = 20            # darker pixels are not judged glove (their chroma is noise)
    glove_s_max: int = 45            # glove fabric saturation (0-255) at most
    glove_dilate_px: int = 4
    marker_dilate: float = 1.7       # marker disc excluded: this many radii (+2 px)
    marker_s_min: int = 236          # pure-colour pixels (markers, also undetected ones) are excluded...
    marker_s_dilate_px: int = 3      # ... with this margin
    texture_min: float = 2.5         # mean |d/dx| gray level in the matching block
    gate_m: float = 0.15             # check only when the hand is this near an observed object
    max_points: int = 6000


def _chroma(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rgb = rgb.astype(np.float32)
    s = rgb.sum(axis=-1) + 1e-3
    return (rgb[..., 2] - rgb[..., 0]) / s, (rgb[..., 1] - rgb[..., 0]) / s


_GLOVE_BR, _GLOVE_GR = (float(v) for v in _chroma(np.array(glove.GLOVE_BASE_RGB, np.float32) * 255))


def glove_mask(rgb: np.ndarray, config: ContactConfig = ContactConfig()) -> np.ndarray:
    """(H, W) bool: pixels of the glove fabric: its chromaticity (shading scales all channels alike)
    and low saturation; the chromaticity tolerance grows in the shadows, where 8-bit levels and
    compression make it noisier; pixels darker than glove_v_min are not judged."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV)
    br, gr = _chroma(rgb)
    v = hsv[..., 2].astype(np.float32)
    tol = config.glove_chroma_tol * np.maximum(1.0, 120.0 / np.maximum(v, 1.0))
    return ((hsv[..., 1] <= config.glove_s_max) & (v >= config.glove_v_min)
            & (np.abs(br - _GLOVE_BR) <= tol) & (np.abs(gr - _GLOVE_GR) <= tol))


def object_clouds(objects: Any, max_points: int = 1500) -> dict[str, np.ndarray]:
    """Observed objects' world points by name, from an ObjectObservation (anything with .objects:
    name -> item with .points, or a mapping name -> points or -> item with .points); subsampled
    evenly to at most max_points per object."""
    if objects is None:
        return {}
    items = getattr(objects, "objects", objects)
    if not isinstance(items, Mapping):
        raise TypeError(f"objects must map names to point clouds, got {type(items).__name__}")
    out = {}
    for name, item in items.items():
        pts = np.asarray(getattr(item, "points", item), float).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(pts) > max_points:
            pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
        if len(pts):
            out[str(name)] = pts
    return out


def near_objects(point: np.ndarray, clouds: dict[str, np.ndarray], gate_m: float) -> bool:
    """Whether a world point is within gate_m of any observed object's points."""
    if not np.isfinite(point).all():
        return False
    return any(float(np.min(np.linalg.norm(c - point, axis=1))) <= gate_m for c in clouds.values())


def object_points_near_hand(rig: StereoRig, left: np.ndarray, right: np.ndarray, hand_uv: np.ndarray,
                            hand_xyz: np.ndarray, marker_uv: np.ndarray, marker_r: np.ndarray,
                            config: ContactConfig = ContactConfig(),
                            params: SGBMParams | None = None) -> np.ndarray:
    """World points (N, 3) of what is around one hand in this frame and is neither glove, marker
    nor table: local StereoSGBM in a window around hand_uv (its keypoints, left pixels) searching
    depths around hand_xyz (its keypoints' world points). marker_uv/marker_r: all markers seen in
    the frame (both hands; left pixels and radii) to exclude."""
    uv = np.asarray(hand_uv, float).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    xyz = np.asarray(hand_xyz, float).reshape(-1, 3)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if not len(uv) or not len(xyz):
        return np.zeros((0, 3))
    z = rig.world_to_camera(xyz)[:, 2]
    if np.any(z <= 0):
        return np.zeros((0, 3))
    z_min = max(float(z.min()) - config.depth_margin_m, 0.05)
    z_max = float(z.max()) + config.depth_margin_m
    margin = config.window_margin_m * rig.f_rect / float(np.median(z))
    rect = rig.to_rectified_left(uv)
    x0, y0 = np.floor(rect.min(axis=0) - margin).astype(int)
    x1, y1 = np.ceil(rect.max(axis=0) + margin).astype(int) + 1
    x0, y0 = max(x0, -_pad(rig)), max(y0, -_pad(rig))
    x1, y1 = min(x1, rig.width + _pad(rig)), min(y1, rig.height + _pad(rig))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return np.zeros((0, 3))
    win = rig.depth_window(left, right, (x0, y0, x1, y1), z_min, z_max, params)
    keep = win.valid & ~cv2.dilate(glove_mask(win.rgb, config).astype(np.uint8),
                                    np.ones((2 * config.glove_dilate_px + 1,) * 2, np.uint8)).astype(bool)
    # the markers are pure colours, more saturated than any object: drop them even where no
    # detector found them (a half-hidden marker's rim would otherwise touch its own fingertip)
    pure = (cv2.cvtColor(win.rgb, cv2.COLOR_RGB2HSV)[..., 1] >= config.marker_s_min).astype(np.uint8)
    keep &= cv2.dilate(pure, np.ones((2 * config.marker_s_dilate_px + 1,) * 2, np.uint8)) == 0
    if config.texture_min > 0:
        gray = cv2.cvtColor(win.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
        gx = np.abs(cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)) / 4.0
        bs = (params or SGBMParams()).block_size
        keep &= cv2.boxFilter(gx, -1, (bs, bs)) >= config.texture_min
    muv = np.asarray(marker_uv, float).reshape(-1, 2)
    mr = np.asarray(marker_r, float).reshape(-1)
    ok = np.isfinite(muv).all(axis=1)
    if ok.any():
        mrect = rig.to_rectified_left(muv[ok])
        rad = np.where(np.isfinite(mr[ok]), mr[ok], 5.0) * config.marker_dilate + 2.0
        discs = np.zeros(keep.shape, np.uint8)
        for (cx, cy), r in zip(mrect - (win.x0, win.y0), rad):
            cv2.circle(discs, (int(round(cx)), int(round(cy))), int(np.ceil(r)), 1, -1)
        keep &= discs == 0
    pts = win.points_world(keep)
    pts = pts[pts[:, 2] > config.table_z_m + config.table_eps_m]
    if len(pts) > config.max_points:
        pts = pts[np.linspace(0, len(pts) - 1, config.max_points).astype(int)]
    return pts


def _pad(rig: StereoRig) -> int:
    return 0 if rig.is_rectified else 64


def fingertip_distances(tips: np.ndarray, points: np.ndarray, k: int = 4) -> np.ndarray:
    """(F,) robust distance of each fingertip (F, 3) to a point cloud (N, 3): the k-th nearest
    point's distance (inf with fewer than k points, NaN for a NaN fingertip)."""
    tips = np.asarray(tips, float).reshape(-1, 3)
    out = np.full(len(tips), np.inf)
    out[~np.isfinite(tips).all(axis=1)] = np.nan
    pts = np.asarray(points, float).reshape(-1, 3)
    ok = np.isfinite(tips).all(axis=1)
    if len(pts) >= k and ok.any():
        d = np.linalg.norm(pts[None, :, :] - tips[ok][:, None, :], axis=2)
        out[ok] = np.partition(d, k - 1, axis=1)[:, k - 1]
    return out


class GripHysteresis:
    """Causal open/closed state from per-frame fingertip distances (None: not measured this frame,
    the state is held)."""

    def __init__(self, config: ContactConfig = ContactConfig()):
        self.config = config
        self.closed = False

    def update(self, distances: np.ndarray | None) -> bool:
        if distances is None:
            return self.closed
        d = np.asarray(distances, float)
        c = self.config
        if self.closed:
            self.closed = int(np.sum(d <= c.touch_off_m)) >= c.min_fingertips
        else:
            self.closed = int(np.sum(d <= c.touch_on_m)) >= c.min_fingertips
        return self.closed


def remove_short_runs(state: np.ndarray, min_frames: int) -> np.ndarray:
    """Merge runs of a binary state shorter than min_frames into the run before them (the run after,
    for a first run), shortest first, until every run is at least min_frames long or only one run
    is left."""
    s = np.asarray(state).astype(np.int8).copy()
    if min_frames <= 1 or len(s) == 0:
        return s
    while True:
        change = np.flatnonzero(np.diff(s)) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(s)]])
        if len(starts) <= 1:
            return s
        lengths = ends - starts
        i = int(np.argmin(lengths))
        if lengths[i] >= min_frames:
            return s
        fill = s[starts[i] - 1] if i > 0 else s[ends[i]]
        s[starts[i]:ends[i]] = fill

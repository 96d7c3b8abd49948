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
4. the same distance to the observed objects' clouds (the first frame's segmentation), an object
   a hand closed on being carried along with that hand (ContactTracker);
5. a hysteresis on the number of touching fingertips (closer than touch_on to close, farther than
   touch_off to open again; a carrying hand also opens when its fingers spread: it let go), then
   runs shorter than min_duration_frames are merged into their neighbours, so the state does not
   flicker.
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
    touch_on_model_m: float = 0.024  # the same against the observed object clouds (cleaner than
    touch_off_model_m: float = 0.034  # one frame's stereo, so tighter)
    kth_model: int = 3
    grip_close_m: float = 0.006      # fingers closing this much on a touched object: it is carried
    release_spread_m: float = 0.012  # a carrying hand whose fingertips spread this much has let go
    stereo_gate_m: float = 0.06      # with observed objects, stereo evidence counts this near one only
    min_fingertips: int = 1          # touching fingertips needed for "closed"
    kth_point: int = 10              # robust nearest distance: the k-th nearest object point
    min_duration_frames: int = 3     # shorter runs of one state are merged into their neighbours
    window_margin_m: float = 0.05    # window = the fingertips' box plus this much around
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
    max_points: int = 4000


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
    """World points (N, 3) of what is around one hand's fingertips in this frame and is neither
    glove, marker nor table: local StereoSGBM in a window around hand_uv (the fingertips' left
    pixels) searching depths around hand_xyz (their world points), kept within window_margin_m of
    them. marker_uv/marker_r: all markers seen in the frame (both hands; left pixels and radii) to
    exclude."""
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
    lo, hi = xyz.min(axis=0) - config.window_margin_m, xyz.max(axis=0) + config.window_margin_m
    pts = pts[(pts[:, 2] > config.table_z_m + config.table_eps_m) & (pts >= lo).all(axis=1) & (pts <= hi).all(axis=1)]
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


def _rigid(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """R, t with dst ~ src @ R.T + t from >= 3 non-collinear pairs (Kabsch), a translation from
    1-2 pairs, None from none."""
    if len(src) >= 3:
        cs, cd = src.mean(axis=0), dst.mean(axis=0)
        U, S, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
        if S[1] > 1e-6 * max(S[0], 1e-12):
            d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
            R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
            return R, cd - cs @ R.T
    if len(src) >= 1:
        return np.eye(3), (dst - src).mean(axis=0)
    return None


class ContactTracker:
    """Causal open/closed state of both hands from hand-object contact.

    Two kinds of evidence, per fingertip: the local stereo points of the frame (object_points_near_
    hand; None where not measured) and the observed objects' clouds (ObjectObservation, first
    frame). A hand closes when min_fingertips fingertips touch (stereo distance <= touch_on_m or
    object-cloud distance <= touch_on_model_m). If its fingers then close on the object touched
    (their mutual distances shrink by grip_close_m), the object is carried along with the hand's
    rigid motion (Kabsch on the markers seen in consecutive frames), so its cloud stays where the
    object is; a touch without closing (a push) carries nothing. A closed hand opens when no
    fingertip is within the off distances, or, carrying, when it lets go: its fingers open (the
    measured fingertips' mutual distances grow by release_spread_m beyond their least since the
    grasp) and the object stays where it was put.
    """

    def __init__(self, clouds: dict[str, np.ndarray] | None = None, config: ContactConfig = ContactConfig()):
        self.config = config
        self.clouds = {k: np.asarray(v, float).copy() for k, v in (clouds or {}).items()}
        self.closed: dict[str, bool] = {}
        self.attached: dict[str, str] = {}               # hand -> object carried
        self._last: dict[str, np.ndarray] = {}           # hand -> last frame's measured markers
        self._least: dict[str, np.ndarray] = {}          # hand -> least pairwise tip distances since grasp
        self._onset: dict[str, tuple] = {}               # hand -> (pairwise tip, tip-object distances) at contact
        self._pending: dict[str, str] = {}               # hand -> object touched, carried once closed on
        self._since: dict[str, int] = {}                 # hand -> update count when it took hold
        self._clock = 0

    def is_closed(self, hand: str) -> bool:
        return self.closed.get(hand, False)

    def grasping(self, hand: str) -> bool:
        """The hand touches an object and has closed its fingers on it (it carries it along)."""
        return self.is_closed(hand) and hand in self.attached

    def model_distances(self, tips: np.ndarray) -> tuple[np.ndarray, str | None]:
        """Per fingertip, the distance to the nearest observed object's cloud, and that object."""
        best, name = np.full(len(tips), np.inf), None
        for obj, cloud in self.clouds.items():
            d = fingertip_distances(tips, cloud, min(self.config.kth_model, len(cloud)))
            if np.nanmin(np.where(np.isnan(d), np.inf, d), initial=np.inf) < np.nanmin(
                    np.where(np.isnan(best), np.inf, best), initial=np.inf):
                name = obj
            best = np.fmin(best, d)
        return best, name

    def _carry(self, hand: str, measured: np.ndarray) -> None:
        obj = self.attached.get(hand)
        last = self._last.get(hand)
        if any(h != hand and o == obj and self._since[h] < self._since[hand] for h, o in self.attached.items()):
            return  # another hand took hold of it first and carries it
        if obj is None or last is None or obj not in self.clouds:
            return
        common = np.isfinite(last).all(axis=1) & np.isfinite(measured).all(axis=1)
        fit = _rigid(last[common], measured[common])
        if fit is not None:
            self.clouds[obj] = self.clouds[obj] @ fit[0].T + fit[1]

    @staticmethod
    def _pairs(measured: np.ndarray) -> np.ndarray:
        tips = measured[1:]
        d = np.linalg.norm(tips[:, None] - tips[None], axis=2)
        return d[np.triu_indices(len(tips), 1)]

    def _closed_on(self, hand: str, measured: np.ndarray, md: np.ndarray) -> bool:
        """Whether the fingers have closed since the contact began: their mutual distances shrank
        by grip_close_m on average. A hand that only presses on, or pushes into, an object keeps its
        fingers as they were (the tracker's glove-model fit gives every fingertip, hidden or not)."""
        onset = self._onset.get(hand)
        if onset is None:
            return False
        pairs, _ = onset
        shrunk = pairs - self._pairs(measured)
        ok = np.isfinite(shrunk)
        return bool(ok.any() and np.mean(shrunk[ok]) >= self.config.grip_close_m)

    def _opened(self, hand: str, measured: np.ndarray) -> bool:
        pair = self._pairs(measured)
        least = self._least.get(hand)
        if least is None:
            self._least[hand] = pair
            return False
        grown = pair - least
        ok = np.isfinite(grown)
        self._least[hand] = np.fmin(least, pair)
        return bool(ok.sum() >= 1 and np.mean(grown[ok]) >= self.config.release_spread_m)

    def update(self, hand: str, measured: np.ndarray | None, tips: np.ndarray | None,
               stereo: np.ndarray | None, grasping: bool | None = None) -> tuple[bool, np.ndarray]:
        """One frame of one hand. measured: (6, 3) markers lifted this frame (NaN where not), None
        when the hand is not seen (the state is held); tips: (5, 3) fingertips to test (measured or
        filled); stereo: (5,) stereo distances, None where not measured. Returns (closed, the
        fingertips' distances: the smaller of the stereo and the object-cloud one)."""
        c = self.config
        self._clock += 1
        if measured is None or tips is None or not np.isfinite(tips).any():
            return self.is_closed(hand), np.full(5, np.nan)
        self._carry(hand, measured)
        self._last[hand] = measured.copy()
        st = np.full(len(tips), np.inf) if stereo is None else np.where(np.isnan(stereo), np.inf, stereo)
        md, nearest = self.model_distances(tips)
        md = np.where(np.isnan(md), np.inf, md)
        if self.clouds:  # one frame's stereo counts only near an observed object (edge fattening
            st = np.where(md <= c.stereo_gate_m, st, np.inf)  # on a plain table fakes points)
        closed = self.is_closed(hand)
        if closed and hand in self.attached:
            if self._opened(hand, measured):  # fingers opened: the object stays where it is
                closed = False
        elif closed:
            closed = int(np.sum((st <= c.touch_off_m) | (md <= c.touch_off_model_m))) >= c.min_fingertips
            pending = self._pending.get(hand)
            # the tracker's reading of the fitted hand (fingers drawn in), else the fingers' closing
            grasped = self._closed_on(hand, measured, md) if grasping is None else grasping
            if closed and pending is not None and grasped:
                self.attached[hand] = pending  # the fingers closed on it: carried from now on
                self._since[hand] = self._clock
                self._least[hand] = self._pairs(measured)
        else:
            closed = int(np.sum((st <= c.touch_on_m) | (md <= c.touch_on_model_m))) >= c.min_fingertips
            if closed:
                self._onset[hand] = (self._pairs(measured), md.copy())
                # both hands may hold one object (a basket between them, a bottle and its cap): the
                # second grasps it too, the first one alone carries its cloud (_carry)
                if nearest is not None and np.min(md) <= c.touch_off_model_m:
                    self._pending[hand] = nearest
        if not closed:
            for store in (self.attached, self._least, self._onset, self._pending):
                store.pop(hand, None)
        self.closed[hand] = closed
        return closed, np.fmin(st, md)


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

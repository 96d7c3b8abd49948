"""hand_tracks: per frame and hand, 2D keypoints, the stereo-lifted 3D centre, the orientation
(paper Alg. 1), the open/closed state from contact, and a monocular-only centre for comparison.

track_hands(raw, backend, objects) runs one pass over the video:
- the backend detects keypoints in the LEFT image (chirality and confidence come from it);
- the right image is used only in small windows: the backend's own right-view match (the glove:
  the same colours on the epipolar band) triangulated with cv2.triangulatePoints, or local
  StereoSGBM at the keypoints for a backend that cannot match;
- where the left view lifts too few of a hand's markers to fit it (the hand is behind the other hand
  or an object from the left camera), the right image is searched for that hand too (a second
  detector), its markers matched back into the left image (the matcher on the rig with the cameras'
  roles exchanged) and lifted, and the ones still not lifted kept as right-view rays for the fit:
  the right view "only when needed", as the paper uses it;
- lifted markers are checked: reprojection error, and for markers of known size the apparent radius
  against the depth (a blob far larger than a marker at that depth is not one, a much smaller one
  is cut by an occluder and lifts badly);
- markers not lifted in a frame are filled from the nearest frames where they were, carried by the
  rigid motion (Kabsch) of the markers seen in both; the centre is the mean of the five fingertips,
  the orientation Alg. 1 on wrist, index and ring tip, then glove.HAND_TO_TCP;
- a stretch between two full views of a hand whose fingers were hidden, seen more closed after it
  than before, is refitted backward from the later view (_refit_hidden: fingers close unseen);
- contact (contact.py) decides open/closed where needed;
- short gaps are interpolated (linear, rotations along the geodesic) and marked; longer ones stay
  NaN and are reported as dropouts with their frame range.
The monocular centre uses the left image alone: depth from the markers' apparent radius
(f * MARKER_RADIUS_M / r_px) or, for bare hands, from the apparent wrist-to-middle-tip span.

The pass has two halves: what each frame pair shows (_FrameObserver: detection, lifting, the right
view's help, the monocular markers), which depends on the frames alone, and what follows from it
(_track: the glove fits, contact and grip, the refits over runs).
"""
from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..artifacts import publish_dir, temp_sibling
from ..world.camera import StereoCalibration
from .backends import (FINGERTIP_IDX, HANDS, INDEX_TIP, KEYPOINTS, N_KEYPOINTS, RING_TIP, WRIST, HandBackend,
                       HandDetection, check_detection, make_backend)
from .contact import (ContactConfig, ContactTracker, fingertip_distances, near_objects, object_clouds,
                      object_points_near_hand, remove_short_runs)
from .errors import PerceptionError
from .hand_fit import HandFit, HandFitConfig, Rays, fit_hand, quality_weights
from .hand_pose import slerp_rotations, tcp_rotation
from .stereo import StereoRig
from .streams import prefetched

THUMB_TIP, PINKY_TIP = KEYPOINTS.index("thumb_tip"), KEYPOINTS.index("pinky_tip")

if TYPE_CHECKING:  # pragma: no cover
    from ..demo.ingest import RawVideo

SCHEMA = "yoto.hand_tracks/1"
MONO_FIT = HandFitConfig(max_rms_m=0.08, outlier_m=1.0)


@dataclass(frozen=True)
class TrackingConfig:
    z_range_m: tuple[float, float] = (0.2, 3.0)      # depths a hand can be at (m, left optical axis)
    min_conf_3d: float = 0.05                         # keypoints less certain (either view) are not lifted
    max_reproj_px: float = 1.5                        # triangulation reprojection error allowed
    radius_depth_ratio: tuple[float, float] = (0.72, 1.4)  # apparent radius / (f R / z) to lift a marker
    max_view_mismatch: float = 0.22                   # left/right radius and area (sqrt) may differ by this
    not_marker_ratio: float = 1.9                     # above: the blob is not a marker at all (2D dropped)
    min_keypoints: int = 2                            # fewer 2D keypoints left: hand not detected
    fill_window_s: float = 30.0                       # rigid fill from frames at most this far away
    max_gap_s: float = 0.5                            # gaps up to this long are interpolated
    hand_length_m: float = 0.18                       # wrist to middle fingertip, for the bare-hand mono depth
    sgbm_radius_px: float = 3.0                       # keypoint depth for backends without a right match
    fit_memory_s: float = 0.5                         # a hand fit older than this is no prior for the next
    closed_reach_m: float = 0.079                     # fitted reach at most this: fingers drawn in (a grasp
                                                      # reaches <= 0.075), not spread open (0.085)
    right_view: bool = False                           # where the left view lifts too few of a hand's markers
                                                      # to fit it, the right image is searched too (below)
    full_view_markers: int = 4                        # a fit on this many lifted markers shows the articulation
                                                      # (on min_markers, 9 parameters rest on 9 coordinates)
    refit_hidden: bool = False                        # (opt-in with right_view; see BENCHMARKS.md Perception)
    refit_reach_m: float = 0.02                       # hidden stretches are refitted backward where the hand
                                                      # is seen this much more closed after them (_refit_hidden)
    clenched_reach_m: float = 0.04                    # ... at most this: an empty fist (nothing between the
                                                      # fingers), a closed gripper touching nothing
    # A closed hand keeps its fingers' shape until it opens (a grasp, closed fingers pressing flaps):
    # each frame's fit reads the articulation afresh, and where the thumb and pinky are hidden the
    # reach is seen only through the middle tip's few-mm offset from the index and ring tips, so it
    # wanders (open_box's dip: 36 mm fitted, 20 true; the hidden thumb then lands 30 mm off and the
    # centre 14). Over each closed run at least grasp_shape_min_s long, the articulation is held at
    # its median over the run (after grasp_shape_settle_s of fingers still closing and before the
    # last grasp_shape_settle_s, where they may be opening already), and the frames of the run that
    # show neither the thumb nor the pinky tip whole are refitted with it (where either is lifted
    # whole, the frame's own fit sees the reach). Before that, the run's frames whose markers cut by
    # the grasped object outweigh the whole ones are refitted on the cut markers' rays
    # (_cut_markers_as_rays).
    hold_grasp_shape: bool = True
    grasp_shape_settle_s: float = 0.25
    grasp_shape_min_s: float = 0.5
    grasp_shape_weight_m: float = 0.2                 # the held articulation's prior stiffness (hand_fit)
    hand_fit: HandFitConfig = field(default_factory=HandFitConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)


@dataclass
class HandTrack:
    """One hand's arrays over the T frames of a video (world frame, metres).

    keypoints_2d (T, 6, 2) left pixels in glove.MARKERS order, NaN where not seen; confidence
    (T, 6); chirality (T,) the backend's chirality score (0 where not detected); detected (T,);
    keypoints_3d (T, 6, 3) stereo-lifted markers, NaN where not lifted; keypoints_filled (T, 6) the
    markers of keypoints_3d filled by rigid motion from other frames; center_3d (T, 3) stereo centre
    (mean of the fingertips); center_mono_3d (T, 3) monocular-only centre; rotation (T, 3, 3) TCP-
    equivalent orientation; grip (T,) 1 closed (grasping: touched an object and closed the fingers on
    it; or the fingers clenched to an empty fist) / 0 open; touching (T,) in contact with an object, grasping or not (a press, a push); articulation (T, 3) the
    fitted glove model's reach (m), spread (m) and finger angle (rad), NaN where not fitted; contact_distance (T, 5) fingertip to object
    distance (NaN where not measured); interpolated (T,) centre or rotation filled over a short gap.
    """
    keypoints_2d: np.ndarray
    confidence: np.ndarray
    chirality: np.ndarray
    detected: np.ndarray
    keypoints_3d: np.ndarray
    keypoints_filled: np.ndarray
    center_3d: np.ndarray
    center_mono_3d: np.ndarray
    rotation: np.ndarray
    grip: np.ndarray
    contact_distance: np.ndarray
    interpolated: np.ndarray
    touching: np.ndarray
    articulation: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "HandTrack":
        nan = np.nan
        return cls(keypoints_2d=np.full((n, N_KEYPOINTS, 2), nan), confidence=np.zeros((n, N_KEYPOINTS)),
                   chirality=np.zeros(n), detected=np.zeros(n, bool),
                   keypoints_3d=np.full((n, N_KEYPOINTS, 3), nan), keypoints_filled=np.zeros((n, N_KEYPOINTS), bool),
                   center_3d=np.full((n, 3), nan), center_mono_3d=np.full((n, 3), nan),
                   rotation=np.full((n, 3, 3), nan), grip=np.zeros(n, np.int8),
                   contact_distance=np.full((n, len(FINGERTIP_IDX)), nan), interpolated=np.zeros(n, bool),
                   touching=np.zeros(n, bool), articulation=np.full((n, 3), nan))

    @property
    def n_frames(self) -> int:
        return len(self.detected)

    @property
    def tracked(self) -> np.ndarray:
        """(T,) frames with a centre and an orientation (measured or interpolated)."""
        return np.isfinite(self.center_3d).all(axis=1) & np.isfinite(self.rotation).all(axis=(1, 2))


_ARRAY_FIELDS = tuple(f.name for f in fields(HandTrack))


@dataclass
class HandTracks:
    """Both hands' tracks over one video; dropouts: (hand, first_frame, last_frame) of every gap
    too long to interpolate (inclusive frame range)."""
    fps: float
    n_frames: int
    hands: dict[str, HandTrack]
    dropouts: list[tuple[str, int, int]]
    backend: str = "glove"
    markers: tuple[str, ...] = KEYPOINTS

    def __getitem__(self, hand: str) -> HandTrack:
        if hand not in self.hands:
            raise PerceptionError(f"no track for hand {hand!r}; hands are {sorted(self.hands)}", hand=str(hand))
        return self.hands[hand]

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    def summary(self) -> str:
        lines = []
        for hand, tr in self.hands.items():
            lines.append(f"hand {hand}: detected {int(tr.detected.sum())}/{self.n_frames} frames, tracked "
                         f"{int(tr.tracked.sum())}, interpolated {int(tr.interpolated.sum())}, closed "
                         f"{int(tr.grip.sum())}")
        for hand, a, b in self.dropouts:
            lines.append(f"dropout: hand {hand}, frames {a}-{b} ({(b - a + 1) / self.fps:.2f} s) not tracked")
        return "\n".join(lines)

    # ----------------------------------------------------------------------- zarr (format 2)
    def save(self, path: str | os.PathLike) -> Path:
        """Write as a zarr group (format 2) through a temporary sibling renamed into place."""
        import zarr

        target = Path(path)
        tmp = None
        try:
            tmp = temp_sibling(target)
            root = zarr.open_group(str(tmp), mode="w", zarr_format=2)
            root.attrs.update({"schema": SCHEMA, "fps": float(self.fps), "n_frames": int(self.n_frames),
                               "backend": self.backend, "markers": list(self.markers), "hands": list(self.hands),
                               "dropouts": [[h, int(a), int(b)] for h, a, b in self.dropouts]})
            for hand, tr in self.hands.items():
                g = root.create_group(hand)
                for name in _ARRAY_FIELDS:
                    arr = np.ascontiguousarray(getattr(tr, name))
                    if arr.dtype == bool:
                        arr = arr.astype(np.uint8)
                    g.create_array(name, data=arr, chunks=arr.shape or "auto")
            publish_dir(tmp, target)
        except OSError as exc:
            raise PerceptionError(f"cannot write hand tracks: {exc}", source=str(target)) from exc
        finally:
            if tmp is not None and tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        return target

    @classmethod
    def load(cls, path: str | os.PathLike) -> "HandTracks":
        import zarr

        src = Path(path)
        if not src.exists():
            raise PerceptionError("no hand tracks here", source=str(src))
        try:
            root = zarr.open_group(str(src), mode="r", zarr_format=2)
        except Exception as exc:  # zarr raises several types for a foreign folder
            raise PerceptionError(f"not a zarr format-2 group: {exc}", source=str(src)) from exc
        attrs = dict(root.attrs)
        if attrs.get("schema") != SCHEMA:
            raise PerceptionError(f"attribute schema is {attrs.get('schema')!r}; expected {SCHEMA!r}", source=str(src))
        for key in ("fps", "n_frames", "hands", "dropouts"):
            if key not in attrs:
                raise PerceptionError(f"attribute {key!r} missing", source=str(src))
        n = int(attrs["n_frames"])
        hands = {}
        for hand in attrs["hands"]:
            if hand not in root:
                raise PerceptionError(f"group {hand!r} missing", source=str(src), hand=hand)
            g = root[hand]
            ref = HandTrack.empty(n)
            values = {}
            for name in _ARRAY_FIELDS:
                if name not in g:
                    raise PerceptionError(f"array {hand}/{name} missing", source=str(src), hand=hand)
                arr = np.asarray(g[name][...])
                want = getattr(ref, name)
                if arr.shape != want.shape:
                    raise PerceptionError(f"array {hand}/{name} has shape {arr.shape}; expected {want.shape}",
                                          source=str(src), hand=hand)
                values[name] = arr.astype(want.dtype)
            hands[hand] = HandTrack(**values)
        dropouts = [(str(h), int(a), int(b)) for h, a, b in attrs["dropouts"]]
        return cls(float(attrs["fps"]), n, hands, dropouts, str(attrs.get("backend", "")),
                   tuple(attrs.get("markers", KEYPOINTS)))


# --------------------------------------------------------------------------- rigid fill

def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Rotation R and translation t with dst ~ src @ R.T + t (None for a degenerate set)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, S, Vt = np.linalg.svd(H)
    if S[1] < 1e-6 * max(S[0], 1e-12) or S[0] < 1e-10:
        return None
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cd - cs @ R.T


def _carry(ref: np.ndarray, cur: np.ndarray, m: int) -> np.ndarray | None:
    """Marker m of frame ref carried into frame cur by the motion of the markers both frames have."""
    common = np.isfinite(ref).all(axis=1) & np.isfinite(cur).all(axis=1)
    common[m] = False
    idx = np.flatnonzero(common)
    if len(idx) >= 3:
        fit = _kabsch(ref[idx], cur[idx])
        if fit is not None:
            return ref[m] @ fit[0].T + fit[1]
    if len(idx) >= 1:
        return ref[m] + (cur[idx] - ref[idx]).mean(axis=0)
    return None


def fill_markers(points: np.ndarray, window: int, causal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Fill missing markers (T, 6, 3) from the nearest frames (within window frames; only earlier
    ones when causal) where they were measured, carried by the rigid motion of the markers both
    frames share. Where an earlier and a later reference exist, the two estimates are blended by
    time. Returns (filled points, (T, 6) mask of filled entries)."""
    pts = np.asarray(points, float)
    out = pts.copy()
    filled = np.zeros(pts.shape[:2], bool)
    valid = np.isfinite(pts).all(axis=2)
    T = len(pts)
    frames = np.arange(T)
    for m in range(pts.shape[1]):
        have = np.flatnonzero(valid[:, m])
        if not len(have):
            continue
        for t in np.flatnonzero(~valid[:, m] & valid.any(axis=1)):
            k = np.searchsorted(have, t)
            refs = []
            if k > 0 and t - have[k - 1] <= window:
                refs.append(have[k - 1])
            if not causal and k < len(have) and have[k] - t <= window:
                refs.append(have[k])
            est, wts = [], []
            for r in refs:
                p = _carry(pts[r], pts[t], m)
                if p is not None:
                    est.append(p)
                    wts.append(1.0 / max(abs(int(frames[r]) - int(t)), 1))
            if est:
                out[t, m] = np.average(np.array(est), axis=0, weights=wts)
                filled[t, m] = True
    return out, filled


def _fill_last(history: list[np.ndarray], window: int, last_seen: np.ndarray) -> np.ndarray:
    """The last frame's (6, 3) markers with the missing ones carried from the latest earlier frame
    (within window frames) that measured them (last_seen: per marker, that frame's index in
    history, -1 if none): the causal fill used for contact during the pass."""
    cur = history[-1].copy()
    now = len(history) - 1
    missing = np.flatnonzero(~np.isfinite(cur).all(axis=1))
    if not len(missing) or not np.isfinite(cur).any():
        return cur
    for m in missing:
        r = int(last_seen[m])
        if 0 <= r < now and now - r <= window:
            p = _carry(history[r], history[-1], m)
            if p is not None:
                cur[m] = p
    return cur


# --------------------------------------------------------------------------- gaps

def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) of every run of True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def interpolate_gaps(values: np.ndarray, max_gap: int, rotations: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Fill runs of NaN frames no longer than max_gap: linearly between the frames around them
    (rotations: along the geodesic), by holding the nearest value at the start or end of the
    video. Returns (values, (T,) mask of filled frames); longer runs stay NaN."""
    v = np.asarray(values, float).copy()
    T = len(v)
    bad = ~np.isfinite(v.reshape(T, -1)).all(axis=1)
    filled = np.zeros(T, bool)
    if bad.all():
        return v, filled
    for a, b in _runs(bad):
        if b - a + 1 > max_gap:
            continue
        if a == 0:
            v[a:b + 1] = v[b + 1]
        elif b == T - 1:
            v[a:b + 1] = v[a - 1]
        else:
            s = (np.arange(a, b + 1) - (a - 1)) / (b + 1 - (a - 1))
            if rotations:
                v[a:b + 1] = slerp_rotations(v[a - 1], v[b + 1], s)
            else:
                v[a:b + 1] = v[a - 1] + s.reshape((-1,) + (1,) * (v.ndim - 1)) * (v[b + 1] - v[a - 1])
        filled[a:b + 1] = True
    return v, filled


def dropouts(tracked: np.ndarray, hand: str) -> list[tuple[str, int, int]]:
    return [(hand, int(a), int(b)) for a, b in _runs(~np.asarray(tracked, bool))]


# --------------------------------------------------------------------------- lifting one detection

def _lift(rig: StereoRig, backend: HandBackend, det: HandDetection, left: np.ndarray, right: np.ndarray,
          frame: int, cfg: TrackingConfig) -> tuple[np.ndarray, np.ndarray]:
    """(6, 3) world markers lifted by stereo (NaN where not) and (6,) mask of 2D keypoints that are
    not markers at all (to drop)."""
    kp = det.keypoints
    good = det.seen & (det.confidence >= cfg.min_conf_3d)
    pts = np.full((N_KEYPOINTS, 3), np.nan)
    not_marker = np.zeros(N_KEYPOINTS, bool)
    if not det.seen.any():
        return pts, not_marker
    match = backend.match_right(right, det, rig, frame)
    if match is not None:
        match = check_detection(match, frame, rig.width, rig.height)
        p, err = rig.triangulate(kp, match.keypoints)
        ok = good & (match.confidence >= cfg.min_conf_3d) & (err <= cfg.max_reproj_px)
    else:
        p = np.full((N_KEYPOINTS, 3), np.nan)
        if good.any():
            p[good] = rig.keypoint_points(left, right, kp[good], cfg.z_range_m[0], cfg.z_range_m[1],
                                          cfg.sgbm_radius_px)
        ok = good.copy()
    ok, not_marker = _lift_checks(rig, backend, det, match, p, ok, cfg)
    pts[ok] = p[ok]
    return pts, not_marker


def _lift_checks(rig: StereoRig, backend: HandBackend, det: HandDetection, match: HandDetection | None,
                 p: np.ndarray, ok: np.ndarray, cfg: TrackingConfig) -> tuple[np.ndarray, np.ndarray]:
    """(ok, not_marker): triangulated markers p (left detection det, right match) kept where their
    depth is plausible and both views show a marker of the size that depth gives."""
    ok = ok.copy()
    not_marker = np.zeros(N_KEYPOINTS, bool)
    z = rig.world_to_camera(p)[:, 2]
    ok &= np.isfinite(z) & (z >= cfg.z_range_m[0]) & (z <= cfg.z_range_m[1])
    radius_m = getattr(backend, "marker_radius_m", None)
    if det.radius_px is not None and radius_m:
        with np.errstate(divide="ignore", invalid="ignore"):
            r_exp = rig.focal_px * radius_m / z
            ratio_l = det.radius_px / r_exp
        lo, hi = cfg.radius_depth_ratio
        not_marker = np.isfinite(ratio_l) & (ratio_l > cfg.not_marker_ratio)
        ok &= (ratio_l >= lo) & (ratio_l <= hi)
        if match is not None and match.radius_px is not None:
            # an occluder that cuts a marker differently in the two views shifts its two centroids
            # differently: lift only markers both views show alike
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio_r = np.asarray(match.radius_px, float) / r_exp
                ok &= (ratio_r >= lo) & (ratio_r <= hi)
                tol = cfg.max_view_mismatch
                ok &= np.abs(np.log(np.asarray(match.radius_px, float) / det.radius_px)) <= tol
                if det.area_px is not None and match.area_px is not None:
                    ok &= np.abs(0.5 * np.log(np.asarray(match.area_px, float) / det.area_px)) <= tol
    return ok, not_marker


def swapped_calibration(calib: StereoCalibration) -> StereoCalibration:
    """The same rig with the roles of the cameras exchanged (the right camera as the reference):
    a backend's left-to-right matcher run on it finds a right-view marker in the left image."""
    R = np.asarray(calib.R_right_left, float).reshape(3, 3)
    t = np.asarray(calib.t_right_left, float).ravel()
    T_left_right = np.eye(4)
    T_left_right[:3, :3], T_left_right[:3, 3] = R.T, -R.T @ t
    return StereoCalibration(calib.width, calib.height, np.asarray(calib.K_right, float),
                             np.asarray(calib.K_left, float), np.asarray(calib.dist_right, float),
                             np.asarray(calib.dist_left, float), R.T, -R.T @ t,
                             np.asarray(calib.T_world_camera, float) @ T_left_right)


def _assist_from_right(rig: StereoRig, swapped: StereoRig, backend: HandBackend, left_det: HandDetection | None,
                       right_det: HandDetection, left: np.ndarray, frame: int, cfg: TrackingConfig,
                       lifted_before: np.ndarray | None = None) -> tuple[HandDetection, np.ndarray, np.ndarray]:
    """The right view where the left one shows too little of a hand: markers the right image shows
    and the left detection lacks are matched back into the left image (the backend's matcher on the
    swapped rig) and lifted with the usual checks; the ones still not lifted are returned as
    right-view pixels, for the fit's right-view rays. Returns (the left
    detection completed with the lifted markers' left pixels, their (6, 3) world points (NaN
    elsewhere), (6, 2) right pixels of the right-only markers (NaN elsewhere))."""
    seen_l = left_det.seen if left_det is not None else np.zeros(N_KEYPOINTS, bool)
    want = right_det.seen & ~seen_l
    pts = np.full((N_KEYPOINTS, 3), np.nan)
    right_only = np.full((N_KEYPOINTS, 2), np.nan)
    if left_det is None:
        nan = np.full(N_KEYPOINTS, np.nan)
        left_det = HandDetection(right_det.hand, np.full((N_KEYPOINTS, 2), np.nan), np.zeros(N_KEYPOINTS),
                                 right_det.chirality_score,
                                 nan.copy() if right_det.radius_px is not None else None,
                                 nan.copy() if right_det.area_px is not None else None)
    if not want.any():
        lifted_l = lifted_before if lifted_before is not None else np.zeros(N_KEYPOINTS, bool)
        rest = right_det.seen & ~lifted_l
        right_only[rest] = right_det.keypoints[rest]
        return left_det, pts, right_only
    query = HandDetection(right_det.hand, np.where(want[:, None], right_det.keypoints, np.nan),
                          np.where(want, right_det.confidence, 0.0), right_det.chirality_score,
                          right_det.radius_px, right_det.area_px)
    back = backend.match_right(left, query, swapped, frame)
    ok = np.zeros(N_KEYPOINTS, bool)
    if back is not None:
        back = check_detection(back, frame, rig.width, rig.height)
        p, err = rig.triangulate(back.keypoints, right_det.keypoints)
        ok = (want & back.seen & (back.confidence >= cfg.min_conf_3d) & (right_det.confidence >= cfg.min_conf_3d)
              & (err <= cfg.max_reproj_px))
        ok, _ = _lift_checks(rig, backend, back, right_det, p, ok, cfg)
        if ok.any():
            kp, conf = left_det.keypoints.copy(), left_det.confidence.copy()
            kp[ok], conf[ok] = back.keypoints[ok], back.confidence[ok]
            radius = area = None
            if left_det.radius_px is not None and back.radius_px is not None:
                radius = np.asarray(left_det.radius_px, float).copy()
                radius[ok] = np.asarray(back.radius_px, float)[ok]
            if left_det.area_px is not None and back.area_px is not None:
                area = np.asarray(left_det.area_px, float).copy()
                area[ok] = np.asarray(back.area_px, float)[ok]
            left_det = HandDetection(left_det.hand, kp, conf, left_det.chirality_score, radius, area)
            pts[ok] = p[ok]
    # every marker the right view shows and stereo did not lift constrains the fit as a right-view ray
    # (one the left view shows too then has a ray in each view: a depth the fit weighs as loosely as
    # the two rays' convergence allows)
    lifted_l = lifted_before if lifted_before is not None else np.zeros(N_KEYPOINTS, bool)
    rest = right_det.seen & ~ok & ~lifted_l
    right_only[rest] = right_det.keypoints[rest]
    return left_det, pts, right_only


def _mono_points(rig: StereoRig, backend: HandBackend, det: HandDetection, cfg: TrackingConfig) -> np.ndarray:
    """(6, 3) world markers from the left image alone: every seen keypoint back-projected at the
    hand's depth estimated from its apparent size."""
    out = np.full((N_KEYPOINTS, 3), np.nan)
    seen = det.seen
    radius_m = getattr(backend, "marker_radius_m", None)
    z = np.nan
    if det.radius_px is not None and radius_m:
        r = np.asarray(det.radius_px, float)
        ok = seen & np.isfinite(r) & (r > 0)
        if ok.any():
            z = float(np.median(rig.focal_px * radius_m / r[ok]))
    else:
        mid = KEYPOINTS.index("middle_tip")
        if seen[WRIST] and seen[mid]:
            a, b = rig.undistort(det.keypoints[[WRIST, mid]], "left")
            span = float(np.linalg.norm(a - b))
            if span > 1.0:
                z = rig.focal_px * cfg.hand_length_m / span
    if np.isfinite(z) and seen.any():
        out[seen] = rig.backproject_left(det.keypoints[seen], z)
    return out


def _center_rotation(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) fingertip means (NaN unless all five are known) and (T, 3, 3) Alg.1 @ HAND_TO_TCP."""
    tips = points[:, list(FINGERTIP_IDX)]
    center = np.where(np.isfinite(tips).all(axis=(1, 2))[:, None], tips.mean(axis=1), np.nan)
    with np.errstate(invalid="ignore"):
        R = tcp_rotation(points[:, WRIST], points[:, INDEX_TIP], points[:, RING_TIP])
    bad = ~np.isfinite(points[:, [WRIST, INDEX_TIP, RING_TIP]]).all(axis=(1, 2))
    R[bad] = np.nan
    return center, R


def _complete_with_model(measured: np.ndarray, filled: np.ndarray, fits: dict[int, HandFit | None], hand: str,
                         config: HandFitConfig) -> np.ndarray:
    """(T, 6, 3) markers: the glove model fitted per frame (the pass's fit where it tried one, else
    a fit to the measured markers), and where that failed a fit to the markers carried in from
    nearby frames; the carried markers stay where no fit explains them."""
    out = filled.copy()
    prior: HandFit | None = None
    for t in range(len(measured)):
        if t in fits:
            fit = fits[t]
        else:
            fit = (fit_hand(measured[t], hand, prior, config)
                   if np.isfinite(measured[t]).all(axis=1).sum() >= config.min_markers else None)
        if fit is None and np.isfinite(filled[t]).all(axis=1).sum() >= config.min_markers:
            fit = fit_hand(filled[t], hand, prior, config)
        if fit is not None:
            out[t] = fit.markers
            prior = fit
    return out


def _cut_markers_as_rays(pts: np.ndarray, rays: Any, quality: np.ndarray, fit_cfg: HandFitConfig,
                         cam_R: np.ndarray, cam_t: np.ndarray) -> tuple[np.ndarray, Any] | None:
    """The frame's fit inputs with its cut markers' depth dropped, where cut markers outweigh the whole
    ones: each lifted marker below hand_fit.full_quality becomes the left-view ray through it (its
    stereo point lies on that ray within the lift's reprojection tolerance). None where nothing
    changes (no cut marker lifted, no whole one, or the whole ones outweigh the cut ones).

    A cut blob's centroid differs between the two views, so its stereo depth is off by centimetres
    while its place across the view stays within a few pixels; the fit already weighs it down by its
    quality, which suffices while whole markers carry the fit. Where the cut ones outweigh them
    (pour_water's hand round the mug's handle: the whole wrist and three tips cut by the handle,
    lifted 14-31 mm too deep) the fit follows their depths: the hand turned 7 deg, the centre 11 mm
    low through the lift."""
    lifted = np.isfinite(pts).all(axis=1)
    q = np.nan_to_num(np.asarray(quality, float), nan=fit_cfg.full_quality)
    cut = lifted & (q < fit_cfg.full_quality)
    whole = lifted & ~cut
    if not cut.any() or not whole.any():
        return None
    weight = quality_weights(q, fit_cfg)
    if weight[cut].sum() <= weight[whole].sum():
        return None
    Xc = pts[cut] @ cam_R.T + cam_t
    uv = np.full((N_KEYPOINTS, 2), np.nan)
    uv[cut] = Xc[:, :2] / Xc[:, 2:3]
    out = pts.copy()
    out[cut] = np.nan
    prev = [] if rays is None else ([rays] if isinstance(rays, Rays) else list(rays))
    return out, prev + [Rays(uv, cam_R, cam_t)]


def _hold_grasp_shapes(fits: dict[int, HandFit | None], inputs: dict[int, tuple], grip: np.ndarray, hand: str,
                       cfg: TrackingConfig, fps: float, cam_R: np.ndarray, cam_t: np.ndarray) -> None:
    """Refit every closed run of a hand (TrackingConfig.hold_grasp_shape); fits are replaced in place
    where a refit succeeds.

    1. Frames whose cut markers outweigh the whole ones are refitted without the cut markers' depth
       (_cut_markers_as_rays), each from the previous frame's fit.
    2. The articulation is held at the median of the run's fits after grasp_shape_settle_s of fingers
       still closing and before the last grasp_shape_settle_s, where the fingers may already be
       opening for the release; the frames in between that show neither the thumb nor the pinky tip
       whole (a cut tip does not show the reach) are refitted with it."""
    settle = int(round(cfg.grasp_shape_settle_s * fps))
    min_len = max(2, int(round(cfg.grasp_shape_min_s * fps)))
    loose = replace(cfg.hand_fit, min_lifted_with_rays=1)     # one whole marker and the cut ones' rays
    held = replace(cfg.hand_fit, prior_weight_m=cfg.grasp_shape_weight_m)
    held_loose = replace(loose, prior_weight_m=cfg.grasp_shape_weight_m)
    centre = -cam_R.T @ cam_t
    change = np.flatnonzero(np.diff(grip.astype(np.int8))) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [len(grip)]])
    for a, b in zip(starts, ends):
        if not grip[a] or b - a < min_len:
            continue
        frames = [t for t in range(a, b) if fits.get(t) is not None and t in inputs]
        adjusted: dict[int, tuple] = {}
        prior = None
        for t in frames:
            pts, rays, quality = inputs[t]
            cut = _cut_markers_as_rays(pts, rays, quality, cfg.hand_fit, cam_R, cam_t)
            if cut is None:
                prior = fits[t]
                continue
            adjusted[t] = (*cut, quality)
            refit = fit_hand(cut[0], hand, prior if prior is not None else fits[t], loose, cut[1], centre, quality)
            if refit is not None:
                fits[t] = refit
            prior = fits[t]
        middle = [t for t in frames if a + settle <= t < b - settle]
        if len(middle) < min_len // 2:
            continue
        shape = np.median([fits[t].shape for t in middle], axis=0)
        prior = None
        for t in middle:
            pts, rays, quality = adjusted.get(t, inputs[t])
            whole = np.isfinite(pts).all(axis=1) & (np.nan_to_num(quality) >= cfg.hand_fit.full_quality)
            if whole[[THUMB_TIP, PINKY_TIP]].any():
                prior = None
                continue
            start = replace(prior if prior is not None else fits[t], shape=shape)
            refit = fit_hand(pts, hand, start, held_loose if t in adjusted else held, rays, centre, quality)
            if refit is not None:
                fits[t] = prior = refit


def _refit_hidden(fits: dict[int, HandFit | None], inputs: dict[int, tuple], hand: str, cfg: TrackingConfig,
                  memory: int, centre: np.ndarray | None = None) -> dict[int, np.ndarray]:
    """Refit the stretches between two full views of a hand (fits on at least full_view_markers
    lifted markers) where the fingers were hidden, backward from the later view.

    In such a stretch the pass's fits rest on a few lifted markers and rays, and the
    articulation is the earlier view's, held by the prior: a marker set that sparse fits an open hand
    and a closed one about equally well (the fingertips' distance from the wrist is what tells them
    apart, and it is what is hidden). Fingers do not open unseen (the grip rule), but they do close
    unseen, the moment a hand reaching in to grasp goes behind something: where the later view shows
    the hand more closed than the earlier one (reach smaller by refit_reach_m), the stretch is
    refitted from the later view backward, each frame's fit the prior of the one before it. Fits are
    replaced in place (a frame whose backward fit fails loses its forward one, which rests on the
    wrong articulation). Returns, per frame of a refitted stretch, the articulation its grip follows."""
    hf = cfg.hand_fit
    strong = sorted(t for t, fit in fits.items() if fit is not None and int(fit.used.sum()) >= cfg.full_view_markers)
    changed: dict[int, np.ndarray] = {}
    for b, a in zip([None] + strong, strong):
        lo = -1 if b is None else b
        if a - lo <= 1:
            continue
        after = fits[a]
        before = fits[b] if b is not None else None
        if before is not None and after.shape[0] >= before.shape[0] - cfg.refit_reach_m:
            continue
        prior, prior_t = after, a
        for t in range(a - 1, lo, -1):
            if prior is not None and prior_t - t > memory:
                prior = None
            fit = None
            if t in inputs and prior is not None:
                pts, rays, quality = inputs[t]
                fit = fit_hand(pts, hand, prior, hf, rays, centre, quality)
            if t in fits:
                fits[t] = fit
            if fit is not None:
                prior, prior_t = fit, t
            changed[t] = fit.shape if fit is not None else (prior.shape if prior is not None else after.shape)
    return changed


# --------------------------------------------------------------------------- the stage

@dataclass
class _Observation:
    """What one frame pair shows of the hands before any fit (the tracker's first half): the final
    detections, their stereo-lifted markers and the markers only the right view shows."""
    dets: dict[str, HandDetection]
    lifted: dict[str, np.ndarray]
    right_only: dict[str, np.ndarray]


class _FrameObserver:
    """The tracker's first half: per frame pair, detection, stereo lifting and the right view's help.
    It depends on the frames alone (and its detectors' own tracking state), not on the fits."""

    def __init__(self, calibration: StereoCalibration, backend: str | HandBackend, backend_options: dict | None,
                 cfg: TrackingConfig):
        self.cfg = cfg
        self.rig = StereoRig(calibration)
        self.backend = make_backend(backend, **(backend_options or {}))
        self.backend.reset()
        self.glove_markers = getattr(self.backend, "marker_model", None) == "glove"
        # the right view where the left one shows too little: a second detector (its own tracking
        # state) on the right image, and the rig with the cameras' roles exchanged to match its finds back
        self.right_backend = self.swapped = None
        if self.glove_markers and cfg.right_view:
            if isinstance(backend, str):
                self.right_backend = make_backend(backend, **(backend_options or {}))
            else:
                import copy
                self.right_backend = copy.deepcopy(self.backend)
            self.right_backend.reset()
            self.swapped = StereoRig(swapped_calibration(calibration), rectify=False)
        self.mono: dict[str, list[np.ndarray]] = {h: [] for h in HANDS}

    def observe(self, f: int, left: np.ndarray, right: np.ndarray, fps: float, source: str = "") -> _Observation:
        cfg, rig, det_backend = self.cfg, self.rig, self.backend
        W, H = rig.width, rig.height
        for side, img in (("left", left), ("right", right)):
            if not isinstance(img, np.ndarray) or img.shape != (H, W, 3) or img.dtype != np.uint8:
                got = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
                raise PerceptionError(f"{side} image is {got}; expected uint8 ({H}, {W}, 3) as the calibration says",
                                      frame=f, source=source or None)
        raw = det_backend.detect(left, f, f / fps)
        if not isinstance(raw, dict):
            raise PerceptionError(f"backend {det_backend.name!r} returned {type(raw).__name__}, not a dict", frame=f)
        dets = {}
        for key, d in raw.items():
            d = check_detection(d, f, W, H)
            if d.hand != key:
                raise PerceptionError(f"backend filed a detection of hand {d.hand} under {key!r}", frame=f, hand=d.hand)
            dets[key] = d
        lifted: dict[str, np.ndarray] = {}
        right_only: dict[str, np.ndarray] = {}
        weak: dict[str, HandDetection] = {}
        for hand, d in list(dets.items()):
            pts, not_marker = _lift(rig, det_backend, d, left, right, f, cfg)
            if not_marker.any():
                d.keypoints[not_marker] = np.nan
                d.confidence[not_marker] = 0.0
                pts[not_marker] = np.nan
            if d.seen.sum() < cfg.min_keypoints:
                del dets[hand]
                weak[hand] = d
                continue
            lifted[hand] = pts
        # too few markers lifted from the left view to fit a hand (it is behind the other hand or an
        # object from the left camera): the right image is searched for it too, its finds matched
        # back into the left image and lifted, the rest kept as right-view rays for the fit
        short = [h for h in HANDS if self.right_backend is not None
                 and (h not in lifted or np.isfinite(lifted[h]).all(axis=1).sum() < cfg.hand_fit.min_markers)]
        if short:
            r_raw = self.right_backend.detect(right, f, f / fps)
            for hand in short:
                rd = r_raw.get(hand) if isinstance(r_raw, dict) else None
                if rd is None:
                    continue
                rd = check_detection(rd, f, W, H)
                base = dets.get(hand, weak.get(hand))
                pts = lifted.get(hand, np.full((N_KEYPOINTS, 3), np.nan)).copy()
                d2, p2, r_uv = _assist_from_right(rig, self.swapped, det_backend, base, rd, left, f, cfg,
                                                  np.isfinite(pts).all(axis=1))
                add = np.isfinite(p2).all(axis=1)
                pts[add] = p2[add]
                if (d2.seen | np.isfinite(r_uv).all(axis=1)).sum() < cfg.min_keypoints or not d2.seen.any():
                    continue
                dets[hand], lifted[hand] = d2, pts
                if np.isfinite(r_uv).any():
                    right_only[hand] = r_uv
        for hand in HANDS:
            self.mono[hand].append(_mono_points(rig, det_backend, dets[hand], cfg) if hand in dets
                                   else np.full((N_KEYPOINTS, 3), np.nan))
        return _Observation(dets, lifted, right_only)

    def monocular_markers(self, hand: str) -> np.ndarray:
        """(T, 6, 3) the monocular-only estimate's markers of every frame observed (NaN unseen)."""
        return np.array(self.mono[hand], float) if self.mono[hand] else np.zeros((0, N_KEYPOINTS, 3))


def _monocular_centres(markers: np.ndarray, hand: str, glove_markers: bool, window: int) -> np.ndarray:
    """(T, 3) centres of the monocular-only estimate: its markers filled over short gaps and, for
    glove markers, completed by the glove model like the stereo ones. They all sit at one estimated
    depth, so the model fits them with a tolerance for that flatness (MONO_FIT)."""
    mono, _ = fill_markers(markers, window)
    if glove_markers:
        mono = _complete_with_model(markers, mono, {}, hand, MONO_FIT)
    return _center_rotation(mono)[0]


def track_frames(frames: Iterable[tuple[np.ndarray, np.ndarray]], calibration: StereoCalibration, fps: float,
                 n_frames: int | None = None, backend: str | HandBackend = "glove", objects: Any = None,
                 config: TrackingConfig | None = None, backend_options: dict | None = None,
                 progress: bool | Callable[[int, int | None], None] = False, source: str = "") -> HandTracks:
    """Track both hands over (left, right) RGB uint8 frame pairs (see track_hands)."""
    cfg = config or TrackingConfig()
    _check_fps(fps, source)
    observer = _FrameObserver(calibration, backend, backend_options, cfg)
    return _track(observer, frames, fps, n_frames, objects, cfg, progress, source)


def _check_fps(fps: float, source: str) -> None:
    if not fps or fps <= 0:
        raise PerceptionError(f"frame rate {fps!r} is not positive", source=source or None)


def _track(observer: _FrameObserver, frames: Iterable[tuple[np.ndarray, np.ndarray]], fps: float,
           n_frames: int | None, objects: Any, cfg: TrackingConfig,
           progress: bool | Callable[[int, int | None], None], source: str) -> HandTracks:
    """Per frame pair the observer's first half, then the second: the glove fits, contact and grip;
    after the last frame the refits over runs, the fill and the interpolation."""
    rig = observer.rig
    clouds = object_clouds(objects)
    window = max(1, int(round(cfg.fill_window_s * fps)))

    cols: dict[str, dict[str, list]] = {h: {k: [] for k in ("kp", "conf", "chir", "det", "p3", "dist")}
                                        for h in HANDS}
    grips: dict[str, list[bool]] = {h: [] for h in HANDS}
    touches: dict[str, list[bool]] = {h: [] for h in HANDS}
    contact = ContactTracker(clouds, cfg.contact)
    last_seen = {h: np.full(N_KEYPOINTS, -1) for h in HANDS}  # frame each marker was last lifted
    fits_wanted = observer.glove_markers  # its keypoints follow glove.marker_layout
    fits: dict[str, dict[int, HandFit | None]] = {h: {} for h in HANDS}
    fit_inputs: dict[str, dict[int, tuple]] = {h: {} for h in HANDS}   # per frame: (lifted markers, rays, quality)
    last_fit: dict[str, HandFit | None] = {h: None for h in HANDS}
    last_fit_frame = {h: -10 ** 9 for h in HANDS}
    fit_memory = max(1, int(round(cfg.fit_memory_s * fps)))
    cam_R = rig.R_world_cam.T                          # world -> left camera, for the fit's rays
    cam_t = -rig.R_world_cam.T @ rig.t_world_cam
    cam_R_right = rig.R @ cam_R                         # world -> right camera
    cam_t_right = rig.R @ cam_t + rig.t
    K_right_inv = np.linalg.inv(rig.K_right)
    bar = None
    if progress is True:
        from tqdm import tqdm
        bar = tqdm(total=n_frames, desc="hand tracks", unit="frame")
    f = -1
    for f, pair in enumerate(frames):
        try:
            left, right = pair
        except (TypeError, ValueError) as exc:
            raise PerceptionError("expected a (left, right) image pair", frame=f, source=source or None) from exc
        obs = observer.observe(f, left, right, fps, source)
        dets, lifted, right_only = obs.dets, obs.lifted, obs.right_only
        all_uv = np.concatenate([d.keypoints for d in dets.values()]) if dets else np.zeros((0, 2))
        all_r = (np.concatenate([d.radius_px if d.radius_px is not None else np.full(N_KEYPOINTS, np.nan)
                                 for d in dets.values()]) if dets else np.zeros(0))
        for hand in HANDS:
            c = cols[hand]
            d = dets.get(hand)
            if d is None:
                c["kp"].append(np.full((N_KEYPOINTS, 2), np.nan))
                c["conf"].append(np.zeros(N_KEYPOINTS))
                c["chir"].append(0.0)
                c["det"].append(False)
                c["p3"].append(np.full((N_KEYPOINTS, 3), np.nan))
                c["dist"].append(np.full(len(FINGERTIP_IDX), np.nan))
                held = contact.update(hand, None, None, None)[0]
                fist = last_fit[hand] is not None and last_fit[hand].shape[0] <= cfg.clenched_reach_m
                grips[hand].append((held and contact.grasping(hand)) or fist)
                touches[hand].append(held)
                continue
            c["kp"].append(d.keypoints.copy())
            c["conf"].append(d.confidence.copy())
            c["chir"].append(float(d.chirality_score))
            c["det"].append(True)
            c["p3"].append(lifted[hand])
            seen3 = np.isfinite(lifted[hand]).all(axis=1)
            # the glove model fitted to this frame's markers completes the hidden ones; without a
            # fit, contact uses the markers carried from the recent past
            prior = last_fit[hand] if f - last_fit_frame[hand] <= fit_memory else None
            fit = None
            if fits_wanted:
                # markers the left view shows but stereo could not lift still constrain the fit
                rays = None
                seen_only = d.seen & ~seen3
                if seen_only.any():
                    uv = np.full((N_KEYPOINTS, 2), np.nan)
                    uv[seen_only] = rig.world_to_camera(rig.backproject_left(d.keypoints[seen_only], 1.0))[:, :2]
                    rays = [Rays(uv, cam_R, cam_t)]
                if hand in right_only:
                    r_uv = right_only[hand]
                    ok_r = np.isfinite(r_uv).all(axis=1)
                    uv_r = np.full((N_KEYPOINTS, 2), np.nan)
                    ideal = rig.undistort(r_uv[ok_r], "right")
                    uv_r[ok_r] = (np.column_stack([ideal, np.ones(len(ideal))]) @ K_right_inv.T)[:, :2]
                    rays = (rays or []) + [Rays(uv_r, cam_R_right, cam_t_right)]
                fit = fit_hand(lifted[hand], hand, prior, cfg.hand_fit, rays, rig.t_world_cam, d.confidence)
            fits[hand][f] = fit
            if fits_wanted:
                fit_inputs[hand][f] = (lifted[hand], rays, d.confidence.copy())
            if fit is not None:
                last_fit[hand], last_fit_frame[hand] = fit, f
                now = np.where((seen3 & fit.used)[:, None], lifted[hand], fit.markers)
            else:
                now = _fill_last(c["p3"], window, last_seen[hand])
            last_seen[hand][seen3] = f
            tips = now[list(FINGERTIP_IDX)]
            stereo = None
            centre = np.nanmean(tips, axis=0) if np.isfinite(tips).any() else np.full(3, np.nan)
            needed = contact.is_closed(hand) or not clouds or near_objects(centre, contact.clouds, cfg.contact.gate_m)
            if needed and np.isfinite(tips).any():
                tip_known = np.isfinite(tips).all(axis=1)
                tip_seen = d.seen[list(FINGERTIP_IDX)]
                uv = np.concatenate([d.keypoints[list(FINGERTIP_IDX)][tip_seen & tip_known],
                                     rig.project(tips[tip_known & ~tip_seen], "left")])
                pts = object_points_near_hand(rig, left, right, uv, tips[tip_known], all_uv, all_r, cfg.contact)
                stereo = fingertip_distances(tips, pts, cfg.contact.kth_point)
            # Closed = touching an object with the fingers drawn in (around it, or clenched: squeezing
            # a basket between two fists); a touching hand spread open is pressing or pushing (a
            # cabinet held down, a drawer pushed shut) and stays open, as a gripper would. Contact and
            # the fitted articulation together, never the shape alone. A grasped object's cloud is
            # carried by the whole fitted hand, not by whichever markers happen to be in view.
            # A fist clenched with nothing in it (far tighter than spread fingers, and no object between
            # them) is a closed gripper too, touching or not: contact alone cannot see it (a hand
            # pressing flaps or a lid with closed fingers). Where no recent fit shows the fingers (they
            # are hidden), their last fitted articulation holds: fingers do not open unseen.
            recent = last_fit[hand] if f - last_fit_frame[hand] <= fit_memory else None
            shape = recent.shape if recent is not None else (last_fit[hand].shape if last_fit[hand] is not None
                                                             else None)
            drawn_in = shape is not None and shape[0] <= cfg.closed_reach_m
            clenched = shape is not None and shape[0] <= cfg.clenched_reach_m
            closed, dist = contact.update(hand, now if fit is not None else lifted[hand], tips, stereo,
                                          drawn_in if recent is not None else None)
            grips[hand].append((closed and drawn_in) or clenched)
            touches[hand].append(closed)
            c["dist"].append(dist)
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(f + 1, n_frames)
    if bar is not None:
        bar.close()
    T = f + 1
    if n_frames is not None and T != n_frames:
        raise PerceptionError(f"the video ended after {T} frame pairs; expected {n_frames}", frame=T,
                              source=source or None)
    if T == 0:
        raise PerceptionError("the video has no frames", source=source or None)

    if fits_wanted and cfg.refit_hidden:
        # stretches where the fingers were hidden: refitted backward from the next full view where
        # the hand is seen more closed after them than before (_refit_hidden); their grip follows
        for hand in HANDS:
            for t, shape in _refit_hidden(fits[hand], fit_inputs[hand], hand, cfg, fit_memory,
                                          rig.t_world_cam).items():
                grips[hand][t] = bool((touches[hand][t] and shape[0] <= cfg.closed_reach_m)
                                      or shape[0] <= cfg.clenched_reach_m)
    if fits_wanted and cfg.hold_grasp_shape:
        for hand in HANDS:
            grip = remove_short_runs(np.array(grips[hand], np.int8), cfg.contact.min_duration_frames).astype(bool)
            _hold_grasp_shapes(fits[hand], fit_inputs[hand], grip, hand, cfg, fps, cam_R, cam_t)
    max_gap = max(0, int(round(cfg.max_gap_s * fps)))
    hands: dict[str, HandTrack] = {}
    all_drop: list[tuple[str, int, int]] = []
    for hand in HANDS:
        c = cols[hand]
        tr = HandTrack.empty(T)
        tr.keypoints_2d = np.array(c["kp"], float)
        tr.confidence = np.array(c["conf"], float)
        tr.chirality = np.array(c["chir"], float)
        tr.detected = np.array(c["det"], bool)
        tr.keypoints_3d = np.array(c["p3"], float)
        tr.contact_distance = np.array(c["dist"], float)
        filled, tr.keypoints_filled = fill_markers(tr.keypoints_3d, window)
        if fits_wanted:
            filled = _complete_with_model(tr.keypoints_3d, filled, fits[hand], hand, cfg.hand_fit)
            tr.keypoints_filled = np.isfinite(filled).all(axis=2) & ~np.isfinite(tr.keypoints_3d).all(axis=2)
        center, R = _center_rotation(filled)
        tr.center_3d, f_c = interpolate_gaps(center, max_gap)
        tr.rotation, f_r = interpolate_gaps(R, max_gap, rotations=True)
        tr.center_mono_3d, _ = interpolate_gaps(_monocular_centres(observer.monocular_markers(hand), hand,
                                                                   fits_wanted, window), max_gap)
        tr.interpolated = f_c | f_r
        tr.grip = remove_short_runs(np.array(grips[hand], np.int8), cfg.contact.min_duration_frames)
        tr.articulation = np.array([fits[hand][t].shape if fits[hand].get(t) is not None else np.full(3, np.nan)
                                    for t in range(T)])
        tr.touching = remove_short_runs(np.array(touches[hand], np.int8), cfg.contact.min_duration_frames).astype(bool)
        hands[hand] = tr
        all_drop += dropouts(tr.tracked, hand)
    return HandTracks(float(fps), T, hands, sorted(all_drop, key=lambda d: (d[1], d[0])), observer.backend.name)


def track_hands(raw: "RawVideo", backend: str | HandBackend = "glove", objects: Any = None,
                config: TrackingConfig | None = None, backend_options: dict | None = None,
                progress: bool | Callable[[int, int | None], None] = False) -> HandTracks:
    """The hand_tracks stage: both hands of a RawVideo (left.mp4/right.mp4 + calibration), with
    the named backend ("glove", "mediapipe", or a HandBackend instance) and, for contact, the
    object observation of the first frame (None: contact is checked wherever the hand is seen).
    The video is decoded on a thread of its own, ahead of the tracker."""
    cfg = config or TrackingConfig()
    source = str(getattr(raw, "folder", "") or "")
    fps = float(raw.fps)
    _check_fps(fps, source)
    observer = _FrameObserver(raw.calibration, backend, backend_options, cfg)
    frames = _pairs(raw, source)
    try:
        return _track(observer, frames, fps, int(raw.n_frames), objects, cfg, progress, source)
    finally:
        frames.close()   # ends the decoding thread at once should the tracker fail


PREFETCH_PAIRS = 8   # decoded pairs waiting for the tracker: ~7 MB at 640x480


def _pairs(raw: Any, source: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(left, right) frames of a RawVideo, decoded ahead on a thread of their own (streams.prefetched)."""
    return prefetched(_decoded_pairs(raw, source), PREFETCH_PAIRS)


def _decoded_pairs(raw: Any, source: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(left, right) frames of a RawVideo; a stream that ends before the other is named."""
    lefts, rights = iter(raw.iter_frames("left")), iter(raw.iter_frames("right"))
    names = {"left": Path(str(getattr(raw, "left_path", "left.mp4"))).name,
             "right": Path(str(getattr(raw, "right_path", "right.mp4"))).name}
    f = 0
    while True:
        left = next(lefts, None)
        right = next(rights, None)
        if left is None and right is None:
            return
        if left is None or right is None:
            short = "left" if left is None else "right"
            raise PerceptionError(f"{names[short]} ended at frame {f} while the other stream goes on",
                                  frame=f, source=source or None)
        yield left, right
        f += 1

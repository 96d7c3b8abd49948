"""Automatic keyframe extraction from hand tracks (paper Sec. IV-B and the appendix).

Heuristics, all on the tracked hands (never on the task's teaching block):
1. Pauses (local minima of hand speed). Per hand, on the glitch-filtered (median) and smoothed
   track, the activity a(t) = max(|v| / floor_v, |omega| / floor_w) measures motion in units of
   the track's own noise floors (a low percentile of the speed and of the turn rate). A motion is
   a run where a(t) stays above `low` and peaks above `high`, reaches min_peak_m_s or
   min_peak_rad_s, and moves the hand by more than noise (the pose medians before and after
   differ by step_z standard errors and min_step_m, or turn by min_step_deg); a run with a deep
   speed minimum inside is split there. A motion departs and arrives where a(t) crosses
   arrival_ratio x its peak; then both are refined by a minimum-jerk fit to the whole move
   (refine_arrival: a threshold finds a slow move's arrival early and one the fingers' closing
   blurs late). The arrival frame is a keyframe of that hand.
2. Gripper-state changes (debounced) belong to the keyframe whose pause they fall in, shortly
   precede, or shortly follow while the next motion sets in (nearer to it than to the next arrival),
   if no other keyframe lies between; a change while the hand moves belongs to the
   arrival of that motion (a late or early reading of the grasp); any other change is a keyframe
   of its own.
3. Synchronous tasks: both hands move together, so motions are found on the two hands' activity
   (each weighted by whether it is measured there) and every keyframe moves both arms (C^L = C^R).
   Small coordinated moves the speed hides in noise (a squeeze of a few millimetres) are found as
   position steps both hands show between still windows (hidden_steps), located by fitting a
   minimum-jerk step. Keyframes far apart (the path of a hand between them longer than
   densify_path_m or turning more than densify_rotation_deg) are densified: keyframes are
   inserted at equal path fractions (the appendix: "increase sampling frames between keyframes
   with larger step spans").
Keyposes are the median position and chordal-mean rotation over the pause after the arrival; the
grip is the state at the end of that pause. The tied object is the observed object nearest to the
TCP, with objects followed through the task: a closing hand grasps the nearest object within
grasp_distance_m; a held object counts where it stood before the grasp for its own hand (a lift
ties to the object's place), and once carried farther than carried_away_m from there not at all
(the carry ties to the nearest other object, where it goes: the mug brought beside the bottle); a released object that was in the
air rests in or on the object under it and counts as part of it (a pen left in its cup: the cup);
one never lifted (a drawer pulled, a lid turned) stays where it stood.

The task's synchrony, its objects and the object observation are inputs; the teaching keyframes
and the expected count are not (check.py compares the result with those).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter
from scipy.spatial.transform import Rotation

from ..spec.kinds import KINDS
from ..spec.loader import LoadedTask
from .errors import KeyframeError
from .model import ArmKeypose, Keyframe, Keyframes, matrix_tuple, vec_tuple

HANDS = ("L", "R")


@dataclass(frozen=True)
class ExtractionConfig:
    median_window: int = 5             # frames; removes single-frame tracking glitches
    smooth_sigma_s: float = 0.1        # Gaussian smoothing of positions and rotations
    noise_percentile: float = 20.0     # a signal's noise floor: this percentile of it over the video
    min_floor_m_s: float = 0.003       # floors never below these (a track without jitter: a still
                                       # hand seen in identical frames, fingers closing shift it a little)
    min_floor_rad_s: float = 0.03
    min_jitter_m: float = 0.0005       # per-axis jitter assumed at least (a track of identical frames
    min_jitter_deg: float = 0.3        # has none, but its estimate still carries this much error)
    low: float = 3.0                   # a motion ends where the activity (in floor units) falls below
    high: float = 4.5                  # a motion's activity peaks above
    min_motion_s: float = 0.15
    min_peak_m_s: float = 0.015        # a motion reaches this speed or this turn rate (slower drifts
    min_peak_rad_s: float = 0.3        # are tracking drift; the hidden-step search covers small moves)
    min_pause_s: float = 0.1           # shorter dips below the low threshold do not end a motion
    step_z: float = 5.0                # a motion moves the hand by this many standard errors...
    min_step_m: float = 0.003          # ...and at least this far,
    min_step_deg: float = 3.0          # or turns it this much (with step_z standard errors)
    hidden_steps: bool = True          # synchronous tasks: small motions of both hands the speed misses
    hidden_min_step_m: float = 0.003
    hidden_z: float = 4.5
    hidden_gap_s: float = 0.2          # half the transition excluded around a candidate step
    valley_ratio: float = 0.25         # a speed minimum below this fraction of both peaks splits a motion
    arrival_ratio: float = 0.1         # a motion has arrived once its activity falls below this x its peak
    refine_arrivals: bool = True       # then departure and arrival from a minimum-jerk fit to the move,
    arrival_search_s: float = 0.4      # within this of the threshold crossings
    arrival_lead_s: float = 0.05       # the fit starts this long before the departure crossing
    arrival_min_fraction: float = 0.6  # and lasts at least this fraction of the crossings' span
    arrival_observed_fraction: float = 0.5  # on the movers observed on this fraction of the frames around
                                            # the arrival crossing (all of them where none is)
    arrival_agreement_s: float = 0.25  # and kept where the movers' own fits end within this of each other
    # a hand's rotation times the fit only where it turns at least this much over the fitted frames: the
    # glove fit's rotation swings by a few degrees as markers hide and reappear (flip_basket's left hand
    # turns 3.3 deg at the end of its set-down, which is a pure translation, and that swing put the
    # arrival 3 frames late); a smaller turn is no move of the hand, and its position times it.
    # Keyframe recall on the seven synthetic demonstrations: 85/85 for any value from 6 to 30 deg, 84/85 at 5
    # and below.
    arrival_min_turn_deg: float = 10.0
    # the fingers open (the fitted reach grows) at least this fast and this far: where that sets in as
    # a move comes to rest (a release), the frames from there on show the hand's shape changing, not
    # the hand moving (the fitted centre shifts by 5-20 mm as the fingers open), and the arrival fit
    # stops there. A grasp is not cut so: the fingers start closing while the hand still arrives.
    opening_m_s: float = 0.05
    opening_min_m: float = 0.01
    pose_window_s: float = 0.4         # keypose averaging and step windows (within the pauses)
    grip_min_run_s: float = 0.35       # shorter open/closed runs are flicker
    grip_settle_s: float = 0.3         # a motion starting this soon after a grip change...
    grip_settle_max_s: float = 0.6     # ...shorter than this,
    grip_settle_max_m: float = 0.03    # moving less than this
    grip_settle_max_deg: float = 25.0  # and turning less than this is the fingers settling, no arrival
    grip_absorb_before_s: float = 0.6  # a grip change this long before an arrival belongs to it,
    grip_absorb_after_s: float = 0.35  # and one this soon after it, nearer to it than to the next (the
                                       # fingers close at the pick pose while the lift sets in)
    densify: bool = True
    densify_path_m: float = 0.30       # synchronous tasks: at most this much hand path between keyframes
    densify_rotation_deg: float = 120.0
    densify_sample_s: float = 0.25
    grasp_distance_m: float = 0.06     # a closing hand grasps the nearest object within this distance
    lifted_m: float = 0.015            # an object whose lowest point is this high is carried in the air
    # a held object carried this far (horizontally) from where it was grasped is on its way somewhere:
    # the keypose is tied to the nearest other object, the destination (a mug brought to the bottle)
    carried_away_m: float = 0.08
    max_object_points: int = 1500
    min_observed_markers: int = 2      # synchronous tasks weigh each hand's activity where it is observed
    # synchronous tasks: while both hands hold one object (a lid, a basket) they are one rigid chain,
    # so their offset is the same at every keyframe of the hold; each keyframe's own reading of it
    # carries both hands' errors (uncover_lid: 4-11 mm back and forth along the lid, which shears the
    # lid and drags the box). The hold's offset is their median, applied about each keyframe's
    # midpoint, within stretches where the hands turn less than rigid_hold_turn_deg on average (the
    # offset turns with the object, and the tracked rotations are too coarse to carry it round) and the readings
    # agree within rigid_hold_tolerance_m (beyond that the hands did move apart or together: hands
    # squeezing with closed fingers count as holding before they squeeze, and after they let go).
    rigid_hold: bool = True
    rigid_hold_turn_deg: float = 10.0
    rigid_hold_tolerance_m: float = 0.02


# --------------------------------------------------------------------------- per-hand signals

@dataclass
class HandMotion:
    """One hand's filtered track and motion signals (all arrays over the T frames)."""
    hand: str
    valid: np.ndarray          # (T,) measured (or interpolated by the tracker)
    observed: np.ndarray       # (T,) valid and resting on at least min_observed_markers lifted markers
                               # (a hand seen by one marker has its pose carried, not measured)
    position: np.ndarray       # (T, 3) gaps filled, glitches removed, smoothed
    quat: np.ndarray           # (T, 4) xyzw, sign-continuous, smoothed
    raw_position: np.ndarray   # (T, 3) gaps filled only
    raw_quat: np.ndarray       # (T, 4)
    med_position: np.ndarray   # (T, 3) gaps filled, glitches removed (median filter), not smoothed
    med_quat: np.ndarray       # (T, 4)
    speed: np.ndarray          # (T,) m/s
    angular: np.ndarray        # (T,) rad/s
    floor_speed: float         # noise floors (m/s, rad/s)
    floor_angular: float
    noise_m: float             # per-axis jitter of the position (robust std, m)
    noise_rad: float           # per-axis jitter of the rotation (rad)
    activity: np.ndarray       # (T,) max(speed / floor_speed, angular / floor_angular)
    grip: np.ndarray           # (T,) 0/1 debounced
    oriented: np.ndarray | None = None  # (T,) observed on at least three lifted markers: two fix the
                                        # position but leave the roll about their line free
    opening: np.ndarray | None = None   # (T,) the fingers opening (ExtractionConfig.opening_m_s); None for
                                        # a track without an articulation

    def rotation(self, f: int) -> np.ndarray:
        return Rotation.from_quat(self.quat[f]).as_matrix()


def _fill(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear interpolation over invalid frames (constant beyond the ends)."""
    t = np.arange(len(values))
    out = np.empty_like(values, dtype=float)
    for j in range(values.shape[1]):
        out[:, j] = np.interp(t, t[valid], values[valid, j])
    return out


def _debounce(grip: np.ndarray, min_run: int) -> np.ndarray:
    """Remove open/closed runs shorter than min_run frames (they take the state before them; a short
    run at the start takes the state after it)."""
    g = np.asarray(grip, int).copy()
    if len(g) == 0 or min_run <= 1:
        return g
    changed = True
    while changed:
        changed = False
        edges = np.flatnonzero(np.diff(g)) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [len(g)]])
        for s, e in zip(starts, ends):
            if e - s < min_run and not (s == 0 and e == len(g)):
                g[s:e] = g[s - 1] if s > 0 else g[e]
                changed = True
                break
    return g


def hand_motion(track: Any, fps: float, hand: str, cfg: ExtractionConfig = ExtractionConfig()) -> HandMotion:
    """Filtered pose and motion activity of one perception.tracks.HandTrack."""
    centre = np.asarray(track.center_3d, float)
    rot = np.asarray(track.rotation, float)
    n = len(centre)
    valid = np.isfinite(centre).all(axis=1) & np.isfinite(rot).all(axis=(1, 2))
    if valid.sum() < 2:
        raise KeyframeError(f"the hand is tracked in {int(valid.sum())} of {n} frames; at least 2 are needed",
                            hand=hand)
    quat = np.full((n, 4), np.nan)
    idx = np.flatnonzero(valid)
    # project the tracker's rotations onto SO(3) first (they are close to it), then to quaternions
    u, _, vt = np.linalg.svd(rot[idx])
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    quat[idx] = Rotation.from_matrix(u @ vt).as_quat()
    for a, b in zip(idx[:-1], idx[1:]):  # sign continuity along the measured frames
        if quat[b] @ quat[a] < 0:
            quat[b] = -quat[b]
    raw_pos = _fill(centre, valid)
    raw_q = _fill(quat, valid)
    raw_q /= np.linalg.norm(raw_q, axis=1, keepdims=True)
    # glitches are removed on the measured samples alone (a glitch beside a gap would otherwise be
    # stretched over the gap by the filling), then the gaps are filled
    w = max(1, int(cfg.median_window)) | 1
    med = np.full((n, 3), np.nan)
    med[idx] = median_filter(centre[idx], size=(w, 1), mode="mirror")
    med_pos = _fill(med, valid)
    medq = np.full((n, 4), np.nan)
    medq[idx] = median_filter(quat[idx], size=(w, 1), mode="mirror")
    med_q = _fill(medq, valid)
    med_q /= np.linalg.norm(med_q, axis=1, keepdims=True)
    sigma = max(cfg.smooth_sigma_s * fps, 0.5)
    pos = gaussian_filter1d(med_pos, sigma, axis=0, mode="nearest")
    q = gaussian_filter1d(med_q, sigma, axis=0, mode="nearest")
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    speed = np.linalg.norm(np.gradient(pos, axis=0), axis=1) * fps
    if n >= 3:
        dots = np.abs(np.sum(q[2:] * q[:-2], axis=1)).clip(0, 1)
        ang = 2 * np.arccos(dots) * fps / 2.0
        angular = np.concatenate([[ang[0]], ang, [ang[-1]]])
    else:
        angular = np.zeros(n)
    floor_v = max(cfg.min_floor_m_s, float(np.percentile(speed, cfg.noise_percentile)))
    floor_w = max(cfg.min_floor_rad_s, float(np.percentile(angular, cfg.noise_percentile)))
    activity = np.maximum(speed / floor_v, angular / floor_w)
    res = (raw_pos - pos)[valid]
    noise_m = float(1.4826 * np.median(np.abs(res - np.median(res, axis=0)), axis=0).mean()) if len(res) else 0.0
    qres = (raw_q - q)[valid]
    noise_rad = float(2 * 1.4826 * np.median(np.abs(qres - np.median(qres, axis=0)), axis=0)[:3].mean()) if len(qres) else 0.0
    noise_m = max(noise_m, cfg.min_jitter_m)
    noise_rad = max(noise_rad, float(np.radians(cfg.min_jitter_deg)))
    grip = _debounce(np.nan_to_num(np.asarray(track.grip, float)).round().astype(int),
                     max(1, int(round(cfg.grip_min_run_s * fps))))
    kp = getattr(track, "keypoints_3d", None)
    lifted = (np.isfinite(np.asarray(kp, float)).all(axis=2).sum(axis=1)
              if kp is not None and np.ndim(kp) == 3 and len(kp) == n else None)
    if lifted is not None and lifted.any():
        observed = valid & (lifted >= cfg.min_observed_markers)
        oriented = valid & (lifted >= max(3, cfg.min_observed_markers))
    else:   # a track without its markers (a pose stream only): every valid frame counts
        observed = valid.copy()
        oriented = valid.copy()
    return HandMotion(hand, valid, observed, pos, q, raw_pos, raw_q, med_pos, med_q, speed, angular, floor_v, floor_w,
                      noise_m, noise_rad, activity, grip, oriented, _opening(track, n, fps, w, cfg))


def _opening(track: Any, n: int, fps: float, window: int, cfg: ExtractionConfig) -> np.ndarray | None:
    """(T,) frames of the runs where the fitted reach (articulation[:, 0], m) grows at least
    cfg.opening_m_s, by cfg.opening_min_m over the run: the fingers opening (a glitch of the fit
    grows it for a frame or two, by less). None without an articulation."""
    art = getattr(track, "articulation", None)
    if art is None or np.ndim(art) != 2 or len(art) != n:
        return None
    reach = np.asarray(art, float)[:, 0]
    seen = np.isfinite(reach)
    if seen.sum() < 2:
        return None
    reach = median_filter(_fill(reach[:, None], seen)[:, 0], size=window, mode="mirror")
    rising = np.gradient(reach) * fps >= cfg.opening_m_s
    out = np.zeros(n, bool)
    for a, b in _runs(rising):
        if reach[min(b, n - 1)] - reach[max(a - 1, 0)] >= cfg.opening_min_m:
            out[a:b] = True
    return out


# --------------------------------------------------------------------------- motion segments

@dataclass(frozen=True)
class Motion:
    """Frames [start, end) of one motion; end is the arrival frame (the first still frame)."""
    start: int
    end: int
    peak: float




def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _split_at_valleys(a: np.ndarray, s: int, e: int, ratio: float, min_len: int) -> list[tuple[int, int]]:
    """Split the run [s, e) at deep local minima of a (a minimum below ratio x both side peaks)."""
    seg = a[s:e]
    if len(seg) < 2 * min_len + 1:
        return [(s, e)]
    inner = np.flatnonzero((seg[1:-1] <= seg[:-2]) & (seg[1:-1] < seg[2:])) + 1
    best = None
    for i in inner:
        if i < min_len or len(seg) - i < min_len:
            continue
        left, right = seg[:i].max(), seg[i:].max()
        if seg[i] < ratio * min(left, right) and (best is None or seg[i] < seg[best]):
            best = i
    if best is None:
        return [(s, e)]
    return (_split_at_valleys(a, s, s + best, ratio, min_len)
            + _split_at_valleys(a, s + best, e, ratio, min_len))


def _valid_window(m: HandMotion, frame: int, w: int, forward: bool) -> np.ndarray:
    """Up to w measured frames next to `frame` (from it onward, or before it), looking at most 3 w
    frames away: a tracking gap pushes the window further instead of leaving it empty."""
    if forward:
        idx = np.arange(frame, min(len(m.valid), frame + 3 * w))
        return idx[m.valid[idx]][:w]
    idx = np.arange(max(0, frame - 3 * w), frame)
    return idx[m.valid[idx]][-w:]


def step_significant(m: HandMotion, start: int, end: int, w: int, cfg: ExtractionConfig) -> bool:
    """Whether the hand's pose before `start` and from `end` on differs by more than noise: the
    position (or rotation) step between the two w-frame windows of measured frames exceeds step_z
    standard errors of the window medians and min_step_m (min_step_deg)."""
    a, b = _valid_window(m, start, w, False), _valid_window(m, end, w, True)
    if len(a) < 2 or len(b) < 2:
        return False
    dp = float(np.linalg.norm(np.median(m.med_position[b], axis=0) - np.median(m.med_position[a], axis=0)))
    se_p = 1.25 * m.noise_m * np.sqrt(1 / len(a) + 1 / len(b)) * np.sqrt(3)
    if dp >= cfg.min_step_m and dp >= cfg.step_z * se_p:
        return True
    q0, q1 = np.median(m.med_quat[a], axis=0), np.median(m.med_quat[b], axis=0)
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    dth = 2 * np.arccos(min(1.0, abs(float(q0 @ q1))))
    se_th = 1.25 * m.noise_rad * np.sqrt(1 / len(a) + 1 / len(b)) * np.sqrt(3)
    return bool(dth >= np.radians(cfg.min_step_deg) and dth >= cfg.step_z * se_th)


def motion_segments(activity: np.ndarray, fps: float, cfg: ExtractionConfig = ExtractionConfig(),
                    movers: list[HandMotion] | None = None, together: bool = False) -> list[Motion]:
    """The motions in an activity signal (see the module docstring). movers: the hand(s) whose pose
    change must confirm each motion (the largest over them counts). together (synchronous tasks,
    where both hands move into every keyframe): every mover measured over most of the motion must
    also show activity above `high` itself; one hand's jump while the other, seen, stays still is
    that hand's tracking, not a motion."""
    low, high = cfg.low, cfg.high
    runs = _runs(activity > low)
    gap = max(1, int(round(cfg.min_pause_s * fps)))
    merged: list[list[int]] = []
    for s, e in runs:
        if merged and s - merged[-1][1] < gap:
            merged[-1][1] = e
        else:
            merged.append([s, e])
    min_len = max(2, int(round(cfg.min_motion_s * fps)))
    out = []
    for s, e in merged:
        for s2, e2 in _split_at_valleys(activity, s, e, cfg.valley_ratio, min_len):
            peak = float(activity[s2:e2].max())
            if e2 - s2 < min_len or peak <= high:
                continue
            if movers:
                if together and any(float(m.activity[s2:e2].max()) <= high for m in movers
                                    if m.observed[s2:e2].mean() >= 0.5):
                    continue
                if not any(m.speed[s2:e2].max() >= cfg.min_peak_m_s or m.angular[s2:e2].max() >= cfg.min_peak_rad_s
                           for m in movers):
                    continue
                w = max(2, int(round(cfg.pose_window_s * fps)))
                if not any(step_significant(m, s2, e2, w, cfg) for m in movers):
                    continue
            # departure and arrival: where the activity crosses a fraction of this motion's peak
            ip = s2 + int(np.argmax(activity[s2:e2]))
            level = max(low, cfg.arrival_ratio * peak)
            below = np.flatnonzero(activity[ip:e2] < level)
            end = ip + int(below[0]) if len(below) else e2
            above = np.flatnonzero(activity[s2:ip + 1] >= level)
            start = s2 + int(above[0]) if len(above) else s2
            out.append(Motion(int(start), int(min(end, len(activity) - 1)), peak))
    return out


def _minimum_jerk(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def _window_median(m: HandMotion, lo: int, hi: int) -> tuple[np.ndarray, int] | None:
    idx = np.arange(max(lo, 0), min(hi, len(m.valid)))
    idx = idx[m.valid[idx]]
    if len(idx) < 2:
        return None
    return np.median(m.raw_position[idx], axis=0), len(idx)


def _step_z(movers: list[HandMotion], t: int, a: int, b: int, w: int, g: int) -> tuple[float, float]:
    """z-score and size (m) of a position step at frame t that every mover shows (the smallest over
    the hands), from the medians of the still windows [t-g-w, t-g) and [t+g, t+g+w) clipped to [a, b)."""
    zs, size = [], np.inf
    for m in movers:
        A = _window_median(m, max(a, t - g - w), t - g)
        B = _window_median(m, t + g, min(b, t + g + w))
        if A is None or B is None or m.noise_m <= 0:
            return 0.0, 0.0
        dp = float(np.linalg.norm(B[0] - A[0]))
        se = 1.25 * m.noise_m * np.sqrt(1 / A[1] + 1 / B[1])
        zs.append(dp / se)
        size = min(size, dp)
    return float(min(zs)), float(size)


def _fit_step(movers: list[HandMotion], a: int, b: int, fps: float) -> tuple[int, int]:
    """(start, arrival) of the minimum-jerk step that best explains the hands' positions on [a, b)."""
    t = np.arange(a, b)
    best = (np.inf, a, b - 1)
    for dur_s in (0.25, 0.4, 0.6, 0.9, 1.3):
        T = max(2, int(round(dur_s * fps)))
        if T >= len(t) - 2:
            continue
        for end in range(a + T + 1, b - 1):
            s = _minimum_jerk((t - (end - T)) / T)
            X = np.column_stack([1 - s, s])
            sse = 0.0
            for m in movers:
                keep = m.valid[t]
                if keep.sum() >= 4:
                    sse += _sse(X, keep, m.raw_position[t])
            if sse < best[0]:
                best = (sse, end - T, end)
    return best[1], best[2]


def _rotvec_from(q0: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Rotation vectors of quats relative to q0 (radians): along a slerp from q0 they scale with
    the interpolation parameter, as the position does along a straight move."""
    return (Rotation.from_quat(q0).inv() * Rotation.from_quat(quats)).as_rotvec()


def refine_arrival(movers: list[HandMotion], motion: Motion, lo: int, hi: int, fps: float,
                   cfg: ExtractionConfig = ExtractionConfig(), earliest: int = 0) -> Motion:
    """The motion's departure and arrival from a minimum-jerk fit to the whole movement (position
    and rotation of every mover over [lo, hi)), in place of the frames where the activity crosses
    a fraction of its peak. Human point-to-point moves follow a minimum-jerk profile closely
    (Flash and Hogan 1985). A threshold on the speed finds a long, slow move's arrival early (its
    speed tail is below the threshold for several frames), and the tracker's jitter once the
    fingers close or open at arrival (the fitted centre shifts by 5-20 mm for a few frames) makes
    it late; a fit to the whole profile is set by the move itself. Each mover's residuals are in
    units of its own jitter; positions and rotations are the glitch-filtered (median) ones. The
    fitted departure may precede lo (the data start there, the move need not), not earliest."""
    reach = max(2, int(round(cfg.arrival_search_s * fps)))
    # a minimum-jerk move's speed exceeds a tenth of its peak over 83% of its duration, and the
    # smoothing widens that: a fit much shorter than the crossings is a fit to a tracking swing
    min_len = max(2, int(round(cfg.min_motion_s * fps)), int(cfg.arrival_min_fraction * (motion.end - motion.start)))
    t = np.arange(lo, hi)
    # a mover that is not observed where the move ends cannot time the arrival: the few frames it
    # shows of the move's start only pull the fit (flip_basket: the right hand goes behind the
    # basket mid-move, its last frames 20-40 mm off, and the arrival came 3 frames late)
    around = np.arange(max(lo, motion.end - reach), min(hi, motion.end + reach + 1))
    seen = [m for m in movers if len(around) and m.observed[around].mean() >= cfg.arrival_observed_fraction]
    tracks, mover_columns = [], []
    for m in seen or movers:
        own = _move_tracks([m], t, motion.start, np.radians(cfg.arrival_min_turn_deg))
        mover_columns.append(list(range(len(tracks), len(tracks) + len(own))))
        tracks += own
    if not tracks:
        return motion
    ends = range(max(lo + min_len, motion.end - reach), min(hi - 1, motion.end + reach) + 1)
    pairs = [(start, end) for end in ends
             for start in range(max(earliest, motion.start - reach), min(end - min_len, motion.start + reach) + 1)]
    if not pairs:
        return motion
    sse = np.zeros((len(pairs), len(tracks)))
    for i, (start, end) in enumerate(pairs):
        s = _minimum_jerk((t - start) / (end - start))
        X = np.column_stack([1 - s, s])
        for j, (keep, Y) in enumerate(tracks):
            sse[i, j] = _sse(X, keep, Y)
    # the movers are weighed by how well a minimum-jerk move explains each on its own here (its
    # residual variance at its own best timing): a hand tracked from two markers whose fit swings
    # by centimetres has less say than a clean one
    local_var = sse.min(axis=0) / np.array([max(1, int(keep.sum())) for keep, _ in tracks]) + 1e-9
    score = sse / local_var
    best = pairs[int(np.argmin(score.sum(axis=1)))]
    # one move of several hands: where the hands' own best fits disagree on when it ends, no common
    # minimum-jerk move explains them, and the joint fit is a compromise that may lie beyond both
    # (uncover_lid's 7 mm set-down: the left hand's own fit ends 7 frames early, the right's 3 late,
    # the joint one 5 late); the activity's crossing is then the better reading
    own_ends = [pairs[int(np.argmin(score[:, cols].sum(axis=1)))][1] for cols in mover_columns if cols]
    if len(own_ends) > 1 and max(own_ends) - min(own_ends) > int(round(cfg.arrival_agreement_s * fps)):
        return motion
    return Motion(int(best[0]), int(best[1]), motion.peak)


def refine_arrivals(motions: list[Motion], movers: list[HandMotion], n: int, fps: float,
                    cfg: ExtractionConfig = ExtractionConfig()) -> list[Motion]:
    """refine_arrival on each motion, over the frames from the previous motion's arrival to the
    next one's departure (at most pose_window_s + arrival_search_s beyond its own ends)."""
    pad = int(round((cfg.pose_window_s + cfg.arrival_search_s) * fps))
    ordered = sorted(motions, key=lambda m: m.start)
    activity = np.max([m.activity for m in movers], axis=0)
    out: list[Motion] = []
    for i, mo in enumerate(ordered):
        earliest = out[-1].end if out else 0
        lo = max(earliest, mo.start - int(round(cfg.arrival_lead_s * fps)))
        hi = min(ordered[i + 1].start if i + 1 < len(ordered) else n, mo.end + pad)
        onset = opening_onset(movers, activity, mo, hi)
        if onset is not None:
            hi = onset + 1
        out.append(refine_arrival(movers, mo, lo, hi, fps, cfg, earliest) if hi - lo > 6 else mo)
    return out


def opening_onset(movers: list[HandMotion], activity: np.ndarray, motion: Motion, hi: int) -> int | None:
    """The first frame before hi where a mover's fingers start to open once the move has slowed to
    half its peak activity (activity: the movers' largest, per frame; a release at the arrival), or
    None."""
    span = np.arange(motion.start, min(motion.end, hi))
    if not len(span):
        return None
    top = int(span[np.argmax(activity[span])])
    slowed = np.flatnonzero(activity[top:hi] < 0.5 * activity[top])
    if not len(slowed):
        return None
    first = top + int(slowed[0])
    onsets = [first + int(np.argmax(m.opening[first:hi])) for m in movers
              if m.opening is not None and m.opening[first:hi].any()]
    return min(onsets) if onsets else None


def _move_tracks(movers: list[HandMotion], t: np.ndarray, ref: int,
                 min_turn_rad: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per mover over frames t: (frames kept, values in units of its jitter) of its position (on
    the observed frames), then of its rotation relative to frame ref (on the frames observed by
    three or more markers), where six frames or more are kept; the rotation only where it turns by
    min_turn_rad or more between the first and the last three kept frames."""
    tracks = []
    for m in movers:
        keep = m.observed[t]
        if keep.sum() < 6:
            continue
        tracks.append((keep, m.med_position[t] / m.noise_m))
        turn = m.oriented[t] if m.oriented is not None else keep
        if turn.sum() >= 6:
            rotvec = _rotvec_from(m.med_quat[ref], m.med_quat[t])
            kept = rotvec[turn]
            if np.linalg.norm(kept[-3:].mean(axis=0) - kept[:3].mean(axis=0)) >= min_turn_rad:
                tracks.append((turn, rotvec / m.noise_rad))
    return tracks


def _sse(X: np.ndarray, keep: np.ndarray, Y: np.ndarray) -> float:
    """Residual sum of squares of the least-squares fit of Y by X over the kept rows."""
    coef, *_ = np.linalg.lstsq(X[keep], Y[keep], rcond=None)
    return float(((X[keep] @ coef - Y[keep]) ** 2).sum())


def hidden_steps(movers: list[HandMotion], motions: list[Motion], n: int, fps: float,
                 cfg: ExtractionConfig = ExtractionConfig()) -> list[Motion]:
    """Small motions inside the pauses between detected motions: a step of the hand position between
    two still windows larger than hidden_z standard errors and hidden_min_step_m in every mover;
    each is located by fitting a minimum-jerk step (its arrival is the keyframe). Used for
    synchronous tasks, where both hands must show the step: two independent tracks agreeing is what
    tells a small coordinated motion from one hand's tracking drift."""
    covered = np.zeros(n, bool)
    for mo in motions:
        covered[mo.start:mo.end] = True
    w = max(3, int(round(cfg.pose_window_s * fps)))
    g = max(1, int(round(cfg.hidden_gap_s * fps)))
    side = max(4, int(round(0.2 * fps)))
    found: list[Motion] = []

    def search(a: int, b: int, depth: int = 0) -> None:
        if b - a < 2 * (side + g) or depth > 8:
            return
        best_t, best_z, best_size = None, 0.0, 0.0
        for t in range(a + side + g, b - side - g + 1):
            z, size = _step_z(movers, t, a, b, w, g)
            if z > best_z:
                best_t, best_z, best_size = t, z, size
        if best_t is None or best_z < cfg.hidden_z or best_size < cfg.hidden_min_step_m:
            return
        lo, hi = max(a, best_t - w - int(1.3 * fps)), min(b, best_t + w + int(1.3 * fps))
        start, end = _fit_step(movers, lo, hi, fps)
        if not a < end < b:
            return
        found.append(Motion(int(start), int(end), 0.0))
        search(a, max(a, start), depth + 1)
        search(end, b, depth + 1)

    for a, b in _runs(~covered):
        search(int(a), int(b))
    return found


# --------------------------------------------------------------------------- assembly

@dataclass
class _Candidate:
    frame: int
    arms: str
    sources: list[str]
    pause_end: dict[str, int] = field(default_factory=dict)  # per moving hand: last frame of its pause
    grip_at: dict[str, int] = field(default_factory=dict)    # per hand: frame of a grip change it owns


def _next_start(motions: list[Motion], frame: int, n: int) -> int:
    later = [m.start for m in motions if m.start > frame]
    return min(later) if later else n


def drop_grip_settling(segments: list[Motion], movers: list[HandMotion], fps: float,
                       cfg: ExtractionConfig) -> list[Motion]:
    """Without the small motions a hand makes while its fingers close or open (the tracked centre
    shifts as the fingers move; the hand itself stays): a motion that starts within grip_settle_s
    of a grip change of one of its hands (or has one in it), lasts under grip_settle_max_s and moves under
    grip_settle_max_m and grip_settle_max_deg is no arrival of its own."""
    window = int(round(cfg.grip_settle_s * fps))
    changes = [f for m in movers for f, _ in _grip_changes(m)]
    out = []
    for seg in segments:
        near = any(seg.start - window <= f <= seg.end + window for f in changes)
        short = (seg.end - seg.start) / fps < cfg.grip_settle_max_s
        if near and short:
            moved = max(float(np.linalg.norm(m.med_position[seg.end] - m.med_position[seg.start])) for m in movers)
            turned = max(float(np.degrees((Rotation.from_quat(m.med_quat[seg.end]).inv()
                                           * Rotation.from_quat(m.med_quat[seg.start])).magnitude())) for m in movers)
            if moved < cfg.grip_settle_max_m and turned < cfg.grip_settle_max_deg:
                continue
        out.append(seg)
    return out


def _grip_changes(m: HandMotion) -> list[tuple[int, int]]:
    """(frame, new state) of every debounced grip change."""
    return [(int(f) + 1, int(m.grip[f + 1])) for f in np.flatnonzero(np.diff(m.grip))]


def _chordal_mean(quats: np.ndarray) -> np.ndarray:
    R = Rotation.from_quat(quats).as_matrix().mean(axis=0)
    u, _, vt = np.linalg.svd(R)
    if np.linalg.det(u @ vt) < 0:
        u[:, 2] *= -1
    return u @ vt


def rigid_holds(rows: list[dict[str, dict]], cfg: ExtractionConfig,
                rigid_objects: set[str] | None = None) -> list[dict]:
    """Give both hands one offset over each stretch of keyframes in which they hold the same object
    together (ExtractionConfig.rigid_hold); rows[k][hand] holds 'pos' (3,), 'R' (3, 3), 'grip' and
    'held' (the object carried into keyframe k). A stretch starts at the keyframe where both hands
    have closed on the object they then carry together and ends at the last keyframe they carry it
    into (of rigid_objects only, where given: an object with joints, a box's flaps, a drawer, may be
    held by both hands at parts that move apart); it is split where the hands have turned more
    than rigid_hold_turn_deg on average from the stretch's first keyframe or where its offset
    reading leaves the stretch's median by more than rigid_hold_tolerance_m. Positions are moved in
    place; returns one record per adjusted stretch."""
    def together(k: int) -> str | None:
        held = {rows[k][h]["held"] for h in HANDS}
        obj = held.pop() if len(held) == 1 else None
        return obj if obj is not None and (rigid_objects is None or obj in rigid_objects) else None

    def offset(k: int) -> np.ndarray:
        return rows[k]["R"]["pos"] - rows[k]["L"]["pos"]

    stretches: list[list[int]] = []
    k = 0
    while k < len(rows):
        obj = together(k)
        if obj is None:
            k += 1
            continue
        run = [k]
        while run[-1] + 1 < len(rows) and together(run[-1] + 1) == obj:
            run.append(run[-1] + 1)
        if k > 0 and all(rows[k - 1][h]["grip"] == "closed" for h in HANDS):
            run.insert(0, k - 1)                                   # the grasp: the chain closes there
        stretches.append(run)
        k = run[-1] + 1
    limit = np.radians(cfg.rigid_hold_turn_deg)
    records = []
    for run in stretches:
        pieces, cur = [], [run[0]]
        for k in run[1:]:
            # the object turned when both hands did: their mean turn (one hand's reading alone can be off
            # by 10 deg: uncover_lid's left hand at the grasp, 2026-12-23)
            turn = float(np.mean([Rotation.from_matrix(rows[cur[0]][h]["R"].T @ rows[k][h]["R"]).magnitude()
                                  for h in HANDS]))
            apart = np.linalg.norm(offset(k) - np.median([offset(j) for j in cur], axis=0))
            if turn > limit or apart > cfg.rigid_hold_tolerance_m:
                pieces.append(cur)
                cur = []
            cur.append(k)
        pieces.append(cur)
        for piece in pieces:
            if len(piece) < 2:
                continue
            offsets = np.array([offset(k) for k in piece])
            common = np.median(offsets, axis=0)
            for k in piece:
                mid = (rows[k]["L"]["pos"] + rows[k]["R"]["pos"]) / 2
                rows[k]["L"]["pos"], rows[k]["R"]["pos"] = mid - common / 2, mid + common / 2
            spread = np.linalg.norm(offsets - common, axis=1)
            records.append({"keyframes": [int(piece[0]), int(piece[-1])],
                            "offset_spread_mm": round(float(spread.max()) * 1000, 1)})
    return records


def _densify(cands: list[_Candidate], motions: dict[str, HandMotion], cfg: ExtractionConfig,
             fps: float) -> list[_Candidate]:
    # the path is measured between samples densify_sample_s apart: summed frame to frame, the
    # tracking jitter alone would add up to a long path and a large turn
    k = max(1, int(round(cfg.densify_sample_s * fps)))
    out: list[_Candidate] = []
    for a, b in zip(cands, cands[1:] + [None]):
        out.append(a)
        if b is None or b.frame - a.frame < 4:
            continue
        paths = []
        n_extra = 0
        for m in motions.values():
            idx = np.unique(np.concatenate([np.arange(a.frame, b.frame + 1, k), [b.frame]]))
            seg = m.position[idx]
            steps = np.repeat(np.linalg.norm(np.diff(seg, axis=0), axis=1) / np.diff(idx), np.diff(idx))
            q = m.quat[idx]
            # the net turn between the two keyframes: what an interpolated rotation has to cover
            # (a turn summed along the path would count the orientation estimate's jitter too)
            ang = 2 * np.arccos(np.abs(np.sum(q[-1] * q[0])).clip(0, 1)).reshape(1)
            paths.append(np.concatenate([[0.0], np.cumsum(steps)]))
            n_extra = max(n_extra, int(np.ceil(steps.sum() / cfg.densify_path_m)) - 1,
                          int(np.ceil(np.degrees(ang.sum()) / cfg.densify_rotation_deg)) - 1)
        if n_extra <= 0:
            continue
        cum = max(paths, key=lambda c: c[-1])
        for i in range(1, n_extra + 1):
            f = a.frame + int(np.searchsorted(cum, cum[-1] * i / (n_extra + 1)))
            if out[-1].frame < f < b.frame:
                out.append(_Candidate(f, a.arms, ["densified"]))
    return out


def _object_clouds(objects: Any, max_points: int) -> dict[str, np.ndarray]:
    if objects is None:
        return {}
    items = getattr(objects, "objects", objects)
    out = {}
    for name, item in items.items():
        pts = np.asarray(getattr(item, "points", item), float).reshape(-1, 3)
        if len(pts) > max_points:
            pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
        out[name] = pts
    return out


class _ObjectTracker:
    """Where the observed objects are at each keyframe: an object grasped by a hand follows it
    rigidly while the hand stays closed; released, it stays where it was left."""

    def __init__(self, clouds: dict[str, np.ndarray], cfg: ExtractionConfig):
        self.clouds = clouds
        self.pose = {n: np.eye(4) for n in clouds}
        self.held: dict[str, tuple[str, np.ndarray]] = {}  # hand -> (object, T_object_in_hand)
        self.support: dict[str, str] = {}  # released object -> the object it was put in or on
        self.before_grasp: dict[str, np.ndarray] = {}
        self.grasp_point: dict[str, np.ndarray] = {}  # object -> the TCP position that grasped it
        self.was_lifted: dict[str, bool] = {}
        self.cfg = cfg

    def points(self, name: str, pose: np.ndarray | None = None) -> np.ndarray:
        T = self.pose[name] if pose is None else pose
        return self.clouds[name] @ T[:3, :3].T + T[:3, 3]

    def carry(self, hand: str, T_hand: np.ndarray) -> None:
        if hand in self.held:
            name, T_rel = self.held[hand]
            self.pose[name] = T_hand @ T_rel
            self.was_lifted[name] = self.was_lifted.get(name, False) or self.lifted(name)

    def carried_away(self, name: str, point: np.ndarray) -> bool:
        """Whether a held object has been in the air and the hand (at point) is farther than
        carried_away_m (horizontally) from where it grasped it: a drawer pulled along the table is not
        carried, a bottle tilted to pour above its own place is not carried away."""
        grasped_at = self.grasp_point.get(name)
        if grasped_at is None or not (self.was_lifted.get(name, False) or self.lifted(name)):
            return False
        return float(np.linalg.norm(np.asarray(point)[:2] - grasped_at[:2])) > self.cfg.carried_away_m

    def distances(self, point: np.ndarray, hand: str | None = None) -> dict[str, float]:
        """Distance from a point to each object. The object `hand` holds counts where it was before
        the grasp (lifting it ties to its place), or not at all once carried away from it (carried_away_m:
        the keypose is about where it goes, so the nearest other object); an object put into or onto
        another counts as part of that one (a pen left in its cup: the cup)."""
        held = self.held.get(hand, (None, None))[0] if hand is not None else None
        skip = held is not None and len(self.clouds) > 1 and self.carried_away(held, point)
        d = {}
        for n in self.clouds:
            if skip and n == held:
                continue
            pts = self.points(n, self.before_grasp.get(n) if n == held else None)
            d[n] = float(np.sqrt(((pts - point) ** 2).sum(axis=1).min()))
        for child, parent in self.support.items():
            if child in d and parent in d:
                d[parent] = min(d[parent], d.pop(child))
        return d

    def _settle(self, name: str) -> None:
        """A released object rests in or on the object under it, if its centre is within the
        grasp distance of that object's cloud (horizontally) and not below its bottom."""
        self.support.pop(name, None)
        pts = self.points(name)
        c = pts.mean(axis=0)
        best, best_d = None, self.cfg.grasp_distance_m
        for other in self.clouds:
            if other == name or self.support.get(other) == name:
                continue
            q = self.points(other)
            dxy = float(np.sqrt(((q[:, :2] - c[:2]) ** 2).sum(axis=1).min()))
            if dxy <= best_d and pts[:, 2].min() >= q[:, 2].min() - 0.01:
                best, best_d = other, dxy
        if best is not None:
            self.support[name] = best

    def lifted(self, name: str) -> bool:
        return float(self.points(name)[:, 2].min()) > self.cfg.lifted_m

    def update_grip(self, hand: str, grip: str, T_hand: np.ndarray) -> None:
        if grip == "open":
            released = self.held.pop(hand, None)
            if released is not None:
                name = released[0]
                if not self.was_lifted.get(name, False) and name in self.before_grasp:
                    # never in the air while held: pulled, pushed or turned in place (a drawer, a
                    # lid on its box); it is taken to stay where it stands
                    self.pose[name] = self.before_grasp[name]
                else:
                    self._settle(name)
            return
        if hand in self.held or not self.clouds:
            return
        d = self.distances(T_hand[:3, 3])
        name = min(d, key=d.get)
        if d[name] <= self.cfg.grasp_distance_m:
            self.held[hand] = (name, np.linalg.inv(T_hand) @ self.pose[name])
            self.before_grasp[name] = self.pose[name].copy()
            self.grasp_point[name] = T_hand[:3, 3].copy()
            self.was_lifted[name] = False


def joint_activity(movers: list[HandMotion]) -> np.ndarray:
    """(T,) both hands' activity, each weighed where it is observed (a gap filled by interpolation,
    or a pose carried on a single marker, says little): the activity of a move of both hands."""
    w = [m.observed.astype(float) + 1e-3 for m in movers]
    return sum(wi * m.activity for wi, m in zip(w, movers)) / sum(w)


def extract_keyframes(tracks: Any, task: LoadedTask, objects: Any = None,
                      config: ExtractionConfig | None = None) -> Keyframes:
    """The keyframes asset from hand tracks (perception.tracks.HandTracks), the task (its synchrony
    and objects) and the object observation of the first frame (tied objects, camera pose)."""
    cfg = config or ExtractionConfig()
    fps = float(tracks.fps)
    n = int(tracks.n_frames)
    if n < 3:
        raise KeyframeError(f"the tracks hold {n} frames; too short for keyframes")
    sync = bool(task.spec.synchronous)
    motions = {h: hand_motion(tracks.hands[h], fps, h, cfg) for h in HANDS if h in tracks.hands}
    missing = [h for h in HANDS if h not in motions]
    if missing:
        raise KeyframeError(f"the tracks have no hand {missing[0]}; both hands are needed", hand=missing[0])

    # 1. pauses
    segs: dict[str, list[Motion]] = {}
    if sync:
        movers = [motions["L"], motions["R"]]
        joint = joint_activity(movers)
        segs["LR"] = drop_grip_settling(motion_segments(joint, fps, cfg, movers=movers, together=True), movers,
                                        fps, cfg)
        if cfg.refine_arrivals:
            segs["LR"] = refine_arrivals(segs["LR"], movers, n, fps, cfg)
        if cfg.hidden_steps:
            segs["LR"] = sorted(segs["LR"] + hidden_steps(movers, segs["LR"], n, fps, cfg), key=lambda m: m.end)
        cands = [_Candidate(s.end, "LR", ["pause"]) for s in segs["LR"]]
    else:
        cands = []
        for h in HANDS:
            segs[h] = drop_grip_settling(motion_segments(motions[h].activity, fps, cfg, movers=[motions[h]]),
                                         [motions[h]], fps, cfg)
            if cfg.refine_arrivals:
                segs[h] = refine_arrivals(segs[h], [motions[h]], n, fps, cfg)

            cands += [_Candidate(s.end, h, ["pause"]) for s in segs[h]]
        cands.sort(key=lambda c: (c.frame, c.arms))
    unique: list[_Candidate] = []
    for c in cands:  # two motions of the same arms ending on one frame are one arrival
        if unique and unique[-1].frame == c.frame and unique[-1].arms == c.arms:
            continue
        if unique and unique[-1].frame >= c.frame:
            c.frame = unique[-1].frame + 1
        unique.append(c)
    cands = [c for c in unique if c.frame < n]
    for c in cands:
        for h in c.arms:
            c.pause_end[h] = _next_start(segs["LR" if sync else h], c.frame, n) - 1

    # 2. grip changes
    before = int(round(cfg.grip_absorb_before_s * fps))
    absorb_after = int(round(cfg.grip_absorb_after_s * fps))
    grip_events = sorted((f, h, g) for h in HANDS for f, g in _grip_changes(motions[h]))
    for f, h, g in grip_events:
        owner = None
        for i, c in enumerate(cands):
            if h not in c.arms or "pause" not in c.sources:
                continue
            later = [o.frame for o in cands if h in o.arms and o.frame > c.frame]
            soon_after = (c.frame < f <= c.frame + absorb_after
                          and (not later or later[0] - f > f - c.frame))
            if c.frame - before <= f <= c.pause_end.get(h, c.frame) or soon_after:
                between = [o for o in cands if min(f, c.frame) < o.frame < max(f, c.frame) and o is not c]
                if not between:
                    owner = c
                    if f > c.frame:
                        owner.grip_at[h] = f
                    break
        if owner is None and motions[h].activity[f] >= cfg.low:
            # a change while the hand moves is a late or early reading of the grasp or release at
            # the arrival of this motion (people grasp and let go at rest): it belongs to it
            after = [c for c in cands if h in c.arms and c.frame >= f]
            prior = [c for c in cands if h in c.arms and c.frame < f]
            owner = after[0] if after else (prior[-1] if prior else None)
        if owner is not None:
            if "grip" not in owner.sources:
                owner.sources.append("grip")
            continue
        taken = {o.frame for o in cands}
        while f in taken and f + 1 < n:
            f += 1
        if f in taken:
            continue
        arms = "LR" if sync else h
        new = _Candidate(f, arms, ["grip"])
        for hh in arms:
            new.pause_end[hh] = f
        cands.append(new)
        cands.sort(key=lambda c: (c.frame, c.arms))

    # 3. densification of synchronous tasks
    n_before = len(cands)
    if sync and cfg.densify:
        cands = _densify(cands, motions, cfg, fps)

    if not cands:
        raise KeyframeError("no keyframe found: neither hand pauses after a motion nor changes its grip "
                            f"in {n} frames (speed noise floors L {motions['L'].floor_speed:.4f}, "
                            f"R {motions['R'].floor_speed:.4f} m/s)")

    # keyposes, grips, tied objects
    T_wc = getattr(objects, "T_world_camera", None) if objects is not None else None
    T_cw = np.linalg.inv(np.asarray(T_wc, float)) if T_wc is not None else None
    tracker = _ObjectTracker(_object_clouds(objects, cfg.max_object_points), cfg)
    window = max(1, int(round(cfg.pose_window_s * fps)))
    last_tied: dict[str, tuple[str | None, float | None]] = {h: (None, None) for h in HANDS}
    keyframes = []
    untracked: list[list] = []  # (keyframe, arm) whose keypose falls in a tracking gap (interpolated)
    rows: list[dict[str, dict]] = []
    for k, c in enumerate(cands):
        nxt = cands[k + 1].frame if k + 1 < len(cands) else n
        row: dict[str, dict] = {}
        for h in HANDS:
            m = motions[h]
            moved = h in c.arms
            if moved and "densified" not in c.sources:
                stop = min(c.pause_end.get(h, c.frame), c.frame + window - 1, n - 1)
            else:
                stop = c.frame
            frames = np.arange(c.frame, max(c.frame, stop) + 1)
            good = frames[m.valid[frames]]
            use = good if len(good) else frames
            if not len(good) and moved:
                untracked.append([k, h])
            if moved and "densified" not in c.sources:
                pos = np.median(m.raw_position[use], axis=0)
                R = _chordal_mean(m.raw_quat[use])
            else:
                pos, R = m.position[c.frame], m.rotation(c.frame)
            grip_frame = min(max(c.pause_end.get(h, c.frame), c.grip_at.get(h, -1)) if moved else c.frame,
                             nxt - 1, n - 1)
            grip = "closed" if m.grip[max(grip_frame, c.frame)] else "open"
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, pos
            tracker.carry(h, T)
            held = tracker.held.get(h, (None, None))[0]
            if moved or last_tied[h][0] is None:
                if tracker.clouds:
                    d = tracker.distances(pos, h)
                    name = min(d, key=d.get)
                    last_tied[h] = (name, d[name])
            tied, dist = last_tied[h]
            row[h] = {"moved": moved, "pos": np.asarray(pos, float), "R": R, "grip": grip, "tied": tied,
                      "dist": dist, "held": held}
            tracker.update_grip(h, grip, T)
        rows.append(row)
    # an object without joints is one rigid body in both hands
    jointless = {o.name for o in task.spec.objects if not KINDS[o.kind].joints}
    holds = rigid_holds(rows, cfg, jointless) if sync and cfg.rigid_hold else []
    for k, (c, row) in enumerate(zip(cands, rows)):
        poses = {}
        for h, r in row.items():
            pos, R = r["pos"], r["R"]
            pc = vec_tuple(T_cw[:3, :3] @ pos + T_cw[:3, 3]) if T_cw is not None else None
            Rc = matrix_tuple(T_cw[:3, :3] @ R) if T_cw is not None else None
            poses[h] = ArmKeypose(moved=r["moved"], position=vec_tuple(pos), rotation=matrix_tuple(R),
                                  position_camera=pc, rotation_camera=Rc, grip=r["grip"], tied_object=r["tied"],
                                  tied_distance_m=None if r["dist"] is None else round(r["dist"], 4),
                                  held_object=r["held"])
        keyframes.append(Keyframe(index=k, frame=int(c.frame), time_s=round(c.frame / fps, 6), arms=c.arms,
                                  sources=list(c.sources), poses=poses))

    diagnostics = {
        "synchronous": sync,
        "pauses": int(sum(1 for c in cands if "pause" in c.sources)),
        "grip_keyframes": int(sum(1 for c in cands if c.sources == ["grip"])),
        "densified": int(len(cands) - n_before),
        "speed_floor_m_s": {h: round(motions[h].floor_speed, 5) for h in HANDS},
        "angular_floor_rad_s": {h: round(motions[h].floor_angular, 5) for h in HANDS},
        "jitter_mm": {h: round(motions[h].noise_m * 1000, 3) for h in HANDS},
        "jitter_deg": {h: round(float(np.degrees(motions[h].noise_rad)), 3) for h in HANDS},
        "grip_changes": [[int(f), h, "closed" if g else "open"] for f, h, g in grip_events],
        "keyposes_in_gaps": untracked,
        "rigid_holds": holds,
    }
    return Keyframes(task=task.name, synchronous=sync, fps=fps, n_frames=n, keyframes=keyframes,
                     diagnostics=diagnostics)

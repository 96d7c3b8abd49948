"""Synthetic hand tracks for the keyframe tests: the teaching's hand motion exactly as the demo
renderer plays it (demo.timeline.HandTimeline over the teaching keyframes of the initial scene),
with tracker-like errors added: per-frame jitter (larger along the camera ray), a slow drift,
rotation jitter, glitches, flickering and late open/closed states, and tracking gaps.

Ground truth (keyframe frames, motion mask) comes from the timeline; the extractor under test never
sees it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from yoto_pipeline.demo.timeline import HandTimeline
from yoto_pipeline.keyframes.check import frame_recall
from yoto_pipeline.motion.keyposes import teaching_keyframes
from yoto_pipeline.perception.tracks import HandTrack, HandTracks
from yoto_pipeline.world.camera import calibration
from yoto_pipeline.world.scene import build_scene


@dataclass(frozen=True)
class TrackNoise:
    position_m: float = 0.002        # per-frame jitter per axis
    depth_m: float = 0.003           # extra jitter along the camera ray
    drift_m: float = 0.003           # slow drift amplitude
    rotation_deg: float = 3.0
    glitch_rate: float = 0.01        # fraction of frames with a jump
    glitch_m: float = 0.02
    glitch_deg: float = 15.0
    grip_delay_frames: tuple[int, int] = (1, 6)
    grip_flicker: float = 0.03       # probability of a one-frame wrong state near a change
    gaps: int = 2                    # NaN gaps per hand (not interpolated by the tracker)
    gap_frames: tuple[int, int] = (3, 12)


def teaching_timeline(task, fps: float | None = None) -> HandTimeline:
    scene = build_scene(task)
    return HandTimeline(teaching_keyframes(scene), task.spec.teaching.hold_s,
                        float(fps or task.workcell.camera.fps))


def synthetic_tracks(task, seed: int = 0, noise: TrackNoise = TrackNoise(), fps: float | None = None
                     ) -> tuple[HandTracks, HandTimeline]:
    rng = np.random.default_rng(seed)
    tl = teaching_timeline(task, fps)
    n = tl.n_frames
    cam = calibration(task.workcell.camera).T_world_camera
    hands = {}
    for hand in ("L", "R"):
        poses = np.array([tl.pose(hand, tl.time(f)) for f in range(n)])
        pos = poses[:, :3, 3].copy()
        ray = pos - cam[:3, 3]
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        pos += rng.normal(0, noise.position_m, (n, 3)) + rng.normal(0, noise.depth_m, (n, 1)) * ray
        drift = gaussian_filter1d(rng.normal(0, 1, (n, 3)), 2.0 * tl.fps, axis=0)
        drift *= noise.drift_m / max(1e-9, drift.std())
        pos += drift
        rot = Rotation.from_matrix(poses[:, :3, :3])
        jitter = Rotation.from_rotvec(rng.normal(0, np.radians(noise.rotation_deg) / np.sqrt(3), (n, 3)))
        R = (rot * jitter).as_matrix()
        glitch = np.flatnonzero(rng.random(n) < noise.glitch_rate)
        for f in glitch:
            pos[f] += rng.normal(0, noise.glitch_m / np.sqrt(3), 3)
            R[f] = Rotation.from_rotvec(rng.normal(0, np.radians(noise.glitch_deg) / np.sqrt(3), 3)).as_matrix() @ R[f]
        truth = np.array([tl.grip(hand, f) == "closed" for f in range(n)], int)
        grip = truth.copy()
        for f in np.flatnonzero(np.diff(truth)) + 1:
            d = int(rng.integers(noise.grip_delay_frames[0], noise.grip_delay_frames[1] + 1))
            grip[f:min(n, f + d)] = truth[f - 1]
        near = np.zeros(n, bool)
        for f in np.flatnonzero(np.diff(truth)) + 1:
            near[max(0, f - 10):f + 15] = True
        flick = near & (rng.random(n) < noise.grip_flicker)
        grip[flick] = 1 - grip[flick]
        tr = HandTrack.empty(n)
        tr.center_3d[:] = pos
        tr.rotation[:] = R
        tr.grip[:] = grip
        tr.detected[:] = True
        for _ in range(noise.gaps):
            length = int(rng.integers(noise.gap_frames[0], noise.gap_frames[1] + 1))
            s = int(rng.integers(5, max(6, n - length - 5)))
            tr.center_3d[s:s + length] = np.nan
            tr.rotation[s:s + length] = np.nan
            tr.detected[s:s + length] = False
        tr.center_mono_3d[:] = pos + rng.normal(0, 0.03, (n, 1)) * ray
        hands[hand] = tr
    return HandTracks(fps=tl.fps, n_frames=n, hands=hands, dropouts=[]), tl


def recall_within(found: list[int], truth: list[int], tol: int = 2) -> float:
    """Fraction of true keyframe frames with a found keyframe within +-tol frames (one-to-one)."""
    return frame_recall(found, truth, tol)

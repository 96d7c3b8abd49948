"""When and where the teacher's hands go: the teaching script as per-hand TCP trajectories.

Each hand starts at a rest pose near its side of the table (fingers forward, palm down). A hand
named in keyframe k moves from where it is to that keyframe's TCP pose over [t_{k-1} + hold_s, t_k]
(t_{-1} = 0; the first move starts after min(hold_s, 0.4 t_0)), minimum-jerk in position and slerp
with the same profile in rotation; a hand not named in keyframe k holds still (the motion mask).
On arrival it takes the keyframe's grip (a grip event when it changes). The clip ends hold_s +
TAIL_S after the last keyframe. Frame f is at t = f / fps; keyframe k's frame is the first frame at
or after t_k.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.keyposes import BimanualKeyframe, keypose_rotation
from .hand_model import HANDS

TAIL_S = 0.5
# Rest poses (world): TCP position, approach, jaw. Fingers pointing in toward the table's middle,
# seen from the side by the camera; the right palm faces +jaw and the left palm -jaw
# (hand_model.py), so both palms face down here.
REST = {
    "L": ((-0.12, 0.28, 0.12), (0.6, -1.0, -0.3), (0.3, 0.0, 1.0)),
    "R": ((-0.12, -0.28, 0.12), (0.6, 1.0, -0.3), (-0.3, 0.0, -1.0)),
}


def rest_pose(hand: str) -> np.ndarray:
    pos, approach, jaw = REST[hand]
    T = np.eye(4)
    T[:3, :3] = keypose_rotation(approach, jaw)
    T[:3, 3] = pos
    return T


def minimum_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
    rel = Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).as_rotvec()
    T[:3, :3] = T0[:3, :3] @ Rotation.from_rotvec(s * rel).as_matrix()
    return T


@dataclass(frozen=True)
class Segment:
    t0: float
    t1: float
    T0: np.ndarray
    T1: np.ndarray
    keyframe: int


@dataclass(frozen=True)
class GripEvent:
    frame: int
    t: float
    hand: str
    keyframe: int
    grip: str          # the state taken: "open" | "closed"


class HandTimeline:
    """Per-hand TCP trajectories and grip events of a teaching (first n keyframes)."""

    def __init__(self, keyframes: list[BimanualKeyframe], hold_s: float, fps: float):
        if not keyframes:
            raise ValueError("a demonstration needs at least one keyframe")
        self.keyframes = keyframes
        self.hold_s = float(hold_s)
        self.fps = float(fps)
        self.segments: dict[str, list[Segment]] = {h: [] for h in HANDS}
        self.events: list[GripEvent] = []
        current = {h: rest_pose(h) for h in HANDS}
        grip = {h: "open" for h in HANDS}
        times = [float(kf.t if kf.t is not None else 0.0) for kf in keyframes]
        for k, kf in enumerate(keyframes):
            t_k = times[k]
            t_prev = times[k - 1] if k > 0 else 0.0
            if t_k <= t_prev and k > 0:
                raise ValueError(f"keyframe {k}: t {t_k} s is not after the previous keyframe's {t_prev} s")
            start = t_prev + self.hold_s if k > 0 else min(self.hold_s, 0.4 * t_k)
            if start > t_k - 0.1:
                start = t_prev + 0.5 * (t_k - t_prev)
            for hand, target in kf.targets.items():
                self.segments[hand].append(Segment(start, t_k, current[hand], target.pose, k))
                current[hand] = target.pose
                if target.grip != grip[hand]:
                    self.events.append(GripEvent(self.frame_at(t_k), t_k, hand, k, target.grip))
                    grip[hand] = target.grip
        self.keyframe_times = times
        self.duration = times[-1] + self.hold_s + TAIL_S
        self.n_frames = int(math.floor(self.duration * self.fps + 1e-9)) + 1

    def frame_at(self, t: float) -> int:
        """The first frame at or after time t."""
        return int(math.ceil(t * self.fps - 1e-6))

    @property
    def keyframe_frames(self) -> list[int]:
        return [self.frame_at(t) for t in self.keyframe_times]

    def time(self, frame: int) -> float:
        return frame / self.fps

    def pose(self, hand: str, t: float) -> np.ndarray:
        T = rest_pose(hand)
        for seg in self.segments[hand]:
            if t >= seg.t1:
                T = seg.T1
            elif t > seg.t0:
                return interpolate_pose(seg.T0, seg.T1, minimum_jerk((t - seg.t0) / (seg.t1 - seg.t0)))
            else:
                return seg.T0
        return T

    def events_at(self, frame: int) -> list[GripEvent]:
        return [e for e in self.events if e.frame == frame]

    def grip(self, hand: str, frame: int) -> str:
        state = "open"
        for e in self.events:
            if e.hand == hand and e.frame <= frame:
                state = e.grip
        return state

    def moving(self, hand: str, t: float) -> bool:
        return any(seg.t0 < t < seg.t1 for seg in self.segments[hand])

"""Keypose centring: each substep's keyposes moved to the middle of the offsets the replay tolerates.

A keypose read off a video is a few millimetres off where the hand was (stereo, an occluded
fingertip), and the sim replay of inject.py only says that the motion works as read, not how far
it is from failing. Where a substep needs millimetres (open_box's fingertips dipped into the gap
beside a flap's free edge), the read motion can pass at a millimetre from its limit: every rollout
built on it passes too, the policy learns it, and any error of the policy's own fails.

centre_keyposes asks the replay how far each group of keyposes can move. A group is what one arm
executes in one substep and moves with an object (an object-anchored frame, inject.anchor_frames),
or in a "keyframe" pass each such keypose on its own; config.groups lists the passes, in order.
Along each axis of its anchor frame the group is shifted by multiples of step_mm, outward from zero
either way until the replay fails or max_mm is reached, and then moved to the middle of the passing
range (a middle half-way between two tried offsets is tried as well, else rounded toward zero)
before the next axis and the next group. This is what an operator does in the paper's three-minute
verification on the real robot, nudging keyposes that barely work; here the replay of the whole
sequence is the judge, so a shift that breaks a later substep is refused as well.
"""
from __future__ import annotations

from typing import Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from ..spec.models import KeyposeCentring, Substep
from ..world.robot import ARMS

AXES = ("x", "y", "z")
WORLD = "world"


class CentringWindow(BaseModel):
    """One axis of one keypose group: the offsets (mm) at which the replay passed and the shift taken."""
    model_config = ConfigDict(frozen=True)

    substep: str
    arm: Literal["L", "R"]
    keyframes: list[int]
    frame: str
    axis: Literal["x", "y", "z"]
    low_mm: float        # the most negative offset that passed (0 when the first step already failed)
    high_mm: float       # the most positive one
    limited: bool        # False where the replay passed up to max_mm both ways: the window may be wider
    shift_mm: float      # what the group moved by along this axis
    below: str | None = None   # why the replay failed one step below low_mm (None: not tried or passed)
    above: str | None = None   # ... and one step above high_mm


def keypose_groups(substeps: list[Substep], split: dict[str, list[int]], anchors: list[dict[str, str]],
                   only: list[str] | None = None, group: str = "substep") -> list[tuple[str, str, list[int]]]:
    """(substep, arm, keyframe indices) per substep and arm: the object-anchored keyposes the arm
    executes from the previous substep's end keyframe (exclusive) to this one's (inclusive); with
    group "keyframe", each of them on its own."""
    out = []
    start = 0
    for sub in substeps:
        end = sub.end_keyframe            # 1-based, inclusive
        if only is None or sub.name in only:
            for arm in ARMS:
                if arm not in sub.arm:
                    continue
                ks = [k for k in range(start, end) if k in split[arm] and anchors[k][arm] != WORLD]
                if ks and group == "keyframe":
                    out.extend((sub.name, arm, [k]) for k in ks)
                elif ks:
                    out.append((sub.name, arm, ks))
        start = end
    return out


def _shifted(poses: np.ndarray, ks: list[int], arm: str, anchors: list[dict[str, str]],
             frames: dict[str, np.ndarray], axis: int, offset_m: float) -> np.ndarray:
    out = poses.copy()
    i = ARMS.index(arm)
    for k in ks:
        out[k, i, :3, 3] += frames[anchors[k][arm]][:3, axis] * offset_m
    return out


def centre_keyposes(poses: np.ndarray, substeps: list[Substep], split: dict[str, list[int]],
                    anchors: list[dict[str, str]], frames: dict[str, np.ndarray], config: KeyposeCentring,
                    failure: Callable[[np.ndarray], str | None]) -> tuple[np.ndarray, list[CentringWindow], int]:
    """(K, 2, 4, 4) world poses whose replay passes -> (centred poses, one window per group and axis,
    replays run). failure(poses) replays a whole sequence: None where every substep passed, else
    what failed first."""
    step = config.step_mm / 1000.0
    n_steps = int(np.floor(config.max_mm / config.step_mm + 1e-9))
    current = np.array(poses, dtype=float, copy=True)
    windows: list[CentringWindow] = []
    replays = 0
    groups = [g for kind in config.groups for g in keypose_groups(substeps, split, anchors, config.substeps, kind)]
    for name, arm, ks in groups:
        for axis, label in enumerate(AXES):
            reach, why = {}, {}
            for sign in (1, -1):
                good, why[sign] = 0, None
                for n in range(1, n_steps + 1):
                    replays += 1
                    why[sign] = failure(_shifted(current, ks, arm, anchors, frames, axis, sign * n * step))
                    if why[sign] is not None:
                        break
                    good = n
                reach[sign] = good
            # the middle of [-reach[-1], reach[1]] steps; a middle half-way between two tried offsets
            # is tried too, else rounded toward zero
            middle = (reach[1] - reach[-1]) / 2.0
            shift = float(np.sign(middle) * np.floor(abs(middle)))
            if middle != shift:
                replays += 1
                if failure(_shifted(current, ks, arm, anchors, frames, axis, middle * step)) is None:
                    shift = middle
            if shift:
                current = _shifted(current, ks, arm, anchors, frames, axis, shift * step)
            windows.append(CentringWindow(
                substep=name, arm=arm, keyframes=list(ks), frame=anchors[ks[0]][arm], axis=label,
                low_mm=round(-reach[-1] * config.step_mm, 4), high_mm=round(reach[1] * config.step_mm, 4),
                limited=min(reach.values()) < n_steps, shift_mm=round(shift * config.step_mm, 4),
                below=why[-1], above=why[1]))
    return current, windows, replays


__all__ = ["CentringWindow", "centre_keyposes", "keypose_groups"]

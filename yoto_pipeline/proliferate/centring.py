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

A motion that fails as read is centred only where the task file asks for a repair
(config.repair): repair_keyposes then looks for the smallest nudge of one group of the failing
substep's keyposes, else of the previous substep's (the same groups, axes and offsets), whose
replay passes whole, and the centring starts from there. It is the operator's other move in the
paper's verification: a keypose the video put a few millimetres off is nudged until the motion
works. A repair that finds no passing nudge leaves the motion as read, and its failure is reported.
"""
from __future__ import annotations

from typing import Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from ..spec.models import KeyposeCentring, Substep
from ..world.robot import ARMS

AXES = ("x", "y", "z")
WORLD = "world"


class GroupAxis(BaseModel):
    """One axis of one keypose group: an arm's keyposes of a substep and the anchor frame they move in."""
    model_config = ConfigDict(frozen=True)

    substep: str
    arm: Literal["L", "R"]
    keyframes: list[int]
    frame: str
    axis: Literal["x", "y", "z"]


class CentringWindow(GroupAxis):
    """The offsets (mm) at which the replay passed along one group axis, and the shift taken."""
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


def _offset_steps(config: KeyposeCentring) -> tuple[float, int]:
    """The offset step in metres and how many of them fit within max_mm."""
    return config.step_mm / 1000.0, int(np.floor(config.max_mm / config.step_mm + 1e-9))


def centre_keyposes(poses: np.ndarray, substeps: list[Substep], split: dict[str, list[int]],
                    anchors: list[dict[str, str]], frames: dict[str, np.ndarray], config: KeyposeCentring,
                    failure: Callable[[np.ndarray], str | None]) -> tuple[np.ndarray, list[CentringWindow], int]:
    """(K, 2, 4, 4) world poses whose replay passes -> (centred poses, one window per group and axis,
    replays run). failure(poses) replays a whole sequence: None where every substep passed, else
    what failed first."""
    step, n_steps = _offset_steps(config)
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


class RepairShift(GroupAxis):
    """The nudge that made a failing motion pass: one keypose group moved along one axis."""
    shift_mm: float


def substep_of_keyframe(substeps: list[Substep], keyframe: int) -> str:
    """The substep whose keyframe range holds a 0-based keyframe index (the last one past the end)."""
    for sub in substeps:
        if keyframe < sub.end_keyframe:
            return sub.name
    return substeps[-1].name


def repair_keyposes(poses: np.ndarray, substeps: list[Substep], split: dict[str, list[int]],
                    anchors: list[dict[str, str]], frames: dict[str, np.ndarray], config: KeyposeCentring,
                    failure: Callable[[np.ndarray], str | None], failing_substep: str,
                    ) -> tuple[np.ndarray | None, RepairShift | None, int]:
    """(K, 2, 4, 4) world poses whose replay fails in failing_substep -> (the poses with the least
    passing nudge, the nudge, replays run), or (None, None, replays) when no nudge of one group along
    one axis, up to config.max_mm, passes. The failing substep's groups are tried first, then the
    previous substep's (a grasp set there is what the next substep lifts or turns with), each of
    those within config.substeps where it names some; within a substep smaller offsets come first,
    over every group and axis, so the nudge taken is the least that works there."""
    step, n_steps = _offset_steps(config)
    names = [s.name for s in substeps]
    at = names.index(failing_substep)
    scope = [name for name in names[max(0, at - 1): at + 1][::-1]
             if config.substeps is None or name in config.substeps]
    replays = 0
    for substep in scope:
        groups = []   # a substep group of one keypose is that keypose's group: tried once
        for kind in config.groups:
            for g in keypose_groups(substeps, split, anchors, [substep], kind):
                if all(g[1:] != h[1:] for h in groups):
                    groups.append(g)
        for n in range(1, n_steps + 1):
            for name, arm, ks in groups:
                for axis, label in enumerate(AXES):
                    for sign in (1, -1):
                        candidate = _shifted(poses, ks, arm, anchors, frames, axis, sign * n * step)
                        replays += 1
                        if failure(candidate) is None:
                            return candidate, RepairShift(substep=name, arm=arm, keyframes=list(ks),
                                                          frame=anchors[ks[0]][arm], axis=label,
                                                          shift_mm=round(sign * n * config.step_mm, 4)), replays
    return None, None, replays


__all__ = ["CentringWindow", "RepairShift", "centre_keyposes", "keypose_groups", "repair_keyposes",
           "substep_of_keyframe"]

"""Two-hand press holds (motion/press_hold.py): the squeeze is regulated by force, then held.

uncover_lid's lid is carried by friction between two closed hands alone. Keyposes a few millimetres
too far apart let it slip out; a few too close drag the box along with it. The executor sets the
squeeze by the contact force at the keyframe where both hands must touch the lid, and keeps the
hands that far apart until they let go.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.motion.executor import BimanualExecutor
from yoto_pipeline.motion.keyposes import teaching_keyframes
from yoto_pipeline.motion.press_hold import RELEASE_OPENING_M, SQUEEZE_FORCE_N, PressHold, press_part
from yoto_pipeline.proliferate.inject import execute_scored
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.scene import build_scene

ROOT = Path(__file__).resolve().parents[1]
UNCOVER = load_task(ROOT / "task_specs" / "uncover_lid.yaml")


def _pose(p, yaw_deg=0.0):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = p
    return T


def test_a_press_hold_is_two_closed_hands_on_one_part_not_a_grasp():
    closed = {"L": True, "R": True}
    grips = {"L": "closed", "R": "closed"}
    assert press_part({"L": "box/lid", "R": "box/lid"}, closed, grips) == "box/lid"
    assert press_part({"L": "box/lid", "R": "box/skirt"}, closed, grips) is None
    assert press_part({"L": "box/lid"}, closed, grips) is None
    # fingers that close on arrival grasp the part in their jaws
    assert press_part({"L": "box/lid", "R": "box/lid"}, {"L": True, "R": False}, grips) is None
    assert press_part({"L": "box/lid", "R": "box/lid"}, closed, {"L": "closed", "R": "open"}) is None


def test_the_held_pair_keeps_its_opening_its_rotations_and_follows_the_midpoint():
    hold = PressHold("box/lid", _pose([0.0, 0.09, 0.1]), _pose([0.0, -0.09, 0.1], 180.0))
    assert hold.opening_m == pytest.approx(0.18)
    target_L, target_R = _pose([0.05, 0.095, 0.2], 5.0), _pose([0.05, -0.082, 0.21], 183.0)
    pose_L, pose_R = hold.held_pair_targets(target_L, target_R)
    assert np.linalg.norm(pose_R[:3, 3] - pose_L[:3, 3]) == pytest.approx(0.18)
    np.testing.assert_allclose((pose_L[:3, 3] + pose_R[:3, 3]) / 2, (target_L[:3, 3] + target_R[:3, 3]) / 2)
    line = (pose_R[:3, 3] - pose_L[:3, 3]) / 0.18
    target_line = target_R[:3, 3] - target_L[:3, 3]
    np.testing.assert_allclose(line, target_line / np.linalg.norm(target_line))
    np.testing.assert_allclose(pose_L[:3, :3], target_L[:3, :3])
    np.testing.assert_allclose(pose_R[:3, :3], target_R[:3, :3])
    assert not hold.releases(target_L, target_R)
    opened = _pose([0.0, -0.09 - RELEASE_OPENING_M - 0.002, 0.1])
    assert hold.releases(_pose([0.0, 0.09, 0.1]), opened)


def _shifted_right_hand(dy_m: float):
    """uncover_lid with the right hand's keyposes from the squeeze on moved dy_m along the box's y
    (negative: away from the lid), the teaching's own otherwise."""
    kfs = list(UNCOVER.spec.teaching.keyframes)
    for i in range(2, 10):
        R = kfs[i].R
        kfs[i] = kfs[i].model_copy(update={"R": R.model_copy(update={"pos": [R.pos[0], R.pos[1] + dy_m, R.pos[2]]})})
    teaching = UNCOVER.spec.teaching.model_copy(update={"keyframes": kfs})
    return dataclasses.replace(UNCOVER, spec=UNCOVER.spec.model_copy(update={"teaching": teaching}))


def _scored_run(task, press_holds: bool):
    """The keyposes run as the injected motion's replay, rollouts and evaluation trials run theirs:
    scored per substep, with the contact substeps' guarded moves."""
    scene = build_scene(task)
    return execute_scored(task, scene, teaching_keyframes(scene), scene.make_data(),
                          executor=BimanualExecutor(scene, press_holds=press_holds))


def _passed(substeps) -> dict[str, bool]:
    return {s.name: s.passed for s in substeps}


def _describe(substeps) -> str:
    return "\n".join(f"{s.name}: {s.detail}" for s in substeps)


def _first_squeeze(result):
    squeeze = [r for r in result.keyframes if r.squeeze_force_n]
    assert squeeze, "no keyframe regulated a squeeze"
    return squeeze[0]


@pytest.mark.slow
def test_hands_too_far_apart_close_in_until_they_carry_the_lid():
    """The right hand's keyposes 6 mm away from the lid: run as given, the lid slips out at the lift."""
    task = _shifted_right_hand(-0.006)
    _, plain = _scored_run(task, press_holds=False)
    assert _passed(plain)["close_to_lid"] and not _passed(plain)["lift_lid"], _describe(plain)
    result, held = _scored_run(task, press_holds=True)
    assert all(_passed(held).values()), _describe(held)
    first = _first_squeeze(result)
    low, high = SQUEEZE_FORCE_N
    assert min(first.squeeze_force_n["before"].values()) < low, first.squeeze_force_n
    assert all(low <= f <= high for f in first.squeeze_force_n["after"].values()), first.squeeze_force_n
    assert first.squeeze_travel_m > 0
    assert [r.index for r in result.keyframes if r.press_hold] == list(range(2, 10))


@pytest.mark.slow
def test_hands_too_close_back_off_to_the_squeeze_band():
    """The right hand's keyposes 14 mm into the lid: run as given, the hands press it with 60-80 N
    (the shoe box happens to stay put; a lighter cookie box in other placements was dragged)."""
    task = _shifted_right_hand(0.014)
    result, held = _scored_run(task, press_holds=True)
    assert all(_passed(held).values()), _describe(held)
    first = _first_squeeze(result)
    low, high = SQUEEZE_FORCE_N
    assert min(first.squeeze_force_n["before"].values()) > high, first.squeeze_force_n
    assert all(low <= f <= high for f in first.squeeze_force_n["after"].values()), first.squeeze_force_n
    assert first.squeeze_travel_m < 0

"""Executing a dense-action plan: the DP3 baseline and Table III's dense-action rows predict both
TCPs' trajectory over the whole task, H evenly timed steps of [pos, rotvec, grip] per arm
(dataset layout meta/dense_action), instead of K keyposes.

The plan runs on the same executor as the keypose plans (IK, ruckig or straight lines while
holding, collision checks, physical grasps), as a sequence of waypoints: per step, a target for
each arm that moved at least WAYPOINT_MIN_M / WAYPOINT_MIN_DEG since its last target or changed its
grip (the trajectory's pauses add no waypoints); the scene settles only where a gripper changes
and at the end, so the waypoints pass through. Which object a waypoint refers to (whose contacts
the collision checks accept as intended) is the nearest of the anchor frames that arm works on in
the injected motion: the task's structure, as for keypose plans.

Scoring: dense steps have no keyframe boundaries to score at, so after every waypoint the next
substep not yet passed is evaluated and, if its predicate holds, counted; substeps pass in their
order only (CALVIN). A substep not reached by the end of the plan fails with its last evaluation.
"""
from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from ..motion.executor import BimanualExecutor, ExecutionResult
from ..motion.ik import pose_error
from ..motion.keyposes import ArmTarget, BimanualKeyframe
from ..proliferate.inject import WORLD, InjectedMotion, SubstepReport, anchor_object
from ..spec.loader import LoadedTask
from ..world.predicates import SubstepTracker
from ..world.robot import ARMS
from . import EvaluationError
from .plans import GRIP_THRESHOLD, action_pose

WAYPOINT_MIN_M = 0.01
WAYPOINT_MIN_DEG = 5.0


def arm_anchors(injected: InjectedMotion) -> dict[str, list[str]]:
    """The anchor frames each arm's executed keyposes refer to, in first-use order."""
    out: dict[str, list[str]] = {a: [] for a in ARMS}
    for kp in injected.keyposes:
        for a in ARMS:
            if kp[a].executed and kp[a].anchor not in out[a]:
                out[a].append(kp[a].anchor)
    return out


def dense_waypoints(injected: InjectedMotion, dense: np.ndarray,
                    frames: dict[str, np.ndarray]) -> list[BimanualKeyframe]:
    """(H, 2, 7) dense plan -> the waypoint sequence (module docstring). frames: the scene's anchor
    frames at the start (scene_frames)."""
    dense = np.asarray(dense, float)
    if dense.ndim != 3 or dense.shape[1:] != (len(ARMS), 7):
        raise EvaluationError(f"a dense plan must be (H, 2, 7), got {dense.shape}", reason="plan_shape")
    anchors = arm_anchors(injected)
    last: dict[str, tuple[np.ndarray, str] | None] = {a: None for a in ARMS}
    out: list[BimanualKeyframe] = []
    for j in range(dense.shape[0]):
        targets = {}
        for i, a in enumerate(ARMS):
            T = action_pose(dense[j, i])
            grip = "closed" if dense[j, i, 6] >= GRIP_THRESHOLD else "open"
            prev = last[a]
            if prev is not None and grip == prev[1]:
                moved_m, turned_deg = pose_error(prev[0], T)
                if moved_m < WAYPOINT_MIN_M and turned_deg < WAYPOINT_MIN_DEG:
                    continue
            if prev is None and grip == "open" and not anchors[a]:
                continue                      # an arm the task never moves stays at home
            candidates = [f for f in anchors[a] if f != WORLD and f in frames]
            ref = min(candidates, key=lambda f: float(np.linalg.norm(frames[f][:3, 3] - T[:3, 3]))) \
                if candidates else WORLD
            targets[a] = ArmTarget(T, grip, anchor_object(ref), ref)
            last[a] = (T, grip)
        if targets:
            out.append(BimanualKeyframe(len(out), targets, settle=False))
    if not out:
        raise EvaluationError("the dense plan never moves an arm", reason="plan")
    out[-1] = BimanualKeyframe(out[-1].index, out[-1].targets, settle=True)   # the end settles before scoring
    return out


def execute_dense_scored(task: LoadedTask, scene, waypoints: list[BimanualKeyframe], data: mujoco.MjData, *,
                         on_frame: Callable | None = None, frame_every: int = 0,
                         on_keyframe: Callable[[int, mujoco.MjData], None] | None = None,
                         executor: BimanualExecutor | None = None) -> tuple[ExecutionResult, list[SubstepReport]]:
    """Execute the waypoints, scoring the substeps in order after every waypoint (module docstring)."""
    subs = task.spec.substeps
    tracker = SubstepTracker(scene, data)
    executor = executor or BimanualExecutor(scene)
    passed: list[SubstepReport] = []
    last_detail = {"text": ""}

    def _on_waypoint(k: int, d: mujoco.MjData) -> bool:
        if on_keyframe is not None:
            on_keyframe(k, d)
        while len(passed) < len(subs):
            sub = subs[len(passed)]
            r = tracker.evaluate(sub, d)
            if not r.passed:
                last_detail["text"] = str(r.detail)
                break
            passed.append(SubstepReport(name=sub.name, end_keyframe=sub.end_keyframe, passed=True,
                                        detail=f"{r.detail} (after waypoint {k})"))
        return len(passed) == len(subs)        # everything done: stop

    result = executor.run(waypoints, data, on_keyframe=_on_waypoint, on_frame=on_frame, frame_every=frame_every)
    reason = "; ".join(str(f) for f in result.failures[:2])
    out = list(passed)
    for i in range(len(passed), len(subs)):
        sub = subs[i]
        if i == len(passed) and (last_detail["text"] or not reason):
            detail = last_detail["text"] or "the plan ended before it was evaluated"
            if reason:
                detail = f"{detail}; {reason}"
            out.append(SubstepReport(name=sub.name, end_keyframe=sub.end_keyframe, passed=False, detail=detail))
        else:
            out.append(SubstepReport(name=sub.name, end_keyframe=sub.end_keyframe, passed=False,
                                     detail=f"not evaluated: {reason or 'an earlier substep failed'}",
                                     evaluated=False))
    return result, out


__all__ = ["WAYPOINT_MIN_DEG", "WAYPOINT_MIN_M", "arm_anchors", "dense_waypoints", "execute_dense_scored"]

"""Keyposes kept clear of the table: the virtual floor of a robot controller.

A person picking up a pen that lies on the table rests the fingertips on it, and one whose hand
grasps a low handle brushes it; a gripper's fingers must not touch it. Where a keypose (taught,
carried to another placement, or predicted by a policy) leaves the gripper's body or fingers
closer than TABLE_CLEARANCE_M to the table top, the keypose is raised along the world's vertical by
what is missing, if that is at most MAX_TABLE_RAISE_M and the raised pose is reachable. A few
millimetres of perception or prediction error in height then decide nothing: reorient_pen's grasp
of the pen read from the video put a fingertip 0.8 mm into the table (another reading 0.5 mm above
it), and BiDP's plans for pull_drawer's low drawer handle put the lower finger of the open, upright
jaw 3-7 mm into it in 5 of 16 trials (cpu profile, 2026-12-22). A keypose deeper in the table is
wrong, not imprecise: it is left for the execution's collision checks to report.
"""
from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np

from .keyposes import BimanualKeyframe

TABLE_CLEARANCE_M = 0.002
MAX_TABLE_RAISE_M = 0.01
GRIPPER_BODIES = ("gripper", "finger_left_body", "finger_right_body")


class TableClearance:
    """Gap between an arm's gripper and the table top at a joint configuration of the scene, with the
    fingers fully open (the scene's initial state) whatever the keypose's grip: the widest the jaw
    gets, so an upright jaw's lower finger at its lowest; for a closed jaw the gap is larger than this."""

    def __init__(self, scene):
        m = scene.model
        self.scene = scene
        self.table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.data = scene.make_data()
        self.gripper: dict[str, list[int]] = {}
        for arm in scene.arm_qpos_adr:
            bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}/{b}") for b in GRIPPER_BODIES}
            self.gripper[arm] = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies]
        self._fromto = np.zeros(6)

    def gap(self, arm: str, q: np.ndarray, within_m: float) -> float:
        """Signed distance (m) from the arm's gripper to the table at joints q (within_m where farther)."""
        if self.table < 0 or not self.gripper.get(arm):
            return within_m
        m, d = self.scene.model, self.data
        d.qpos[self.scene.arm_qpos_adr[arm]] = q
        mujoco.mj_kinematics(m, d)
        return min(mujoco.mj_geomDistance(m, d, g, self.table, within_m, self._fromto) for g in self.gripper[arm])


def keep_above_table(executor, keyframes: list[BimanualKeyframe], q_start: dict[str, np.ndarray],
                     clearance_m: float = TABLE_CLEARANCE_M, max_raise_m: float = MAX_TABLE_RAISE_M,
                     clearance: TableClearance | None = None) -> tuple[list[BimanualKeyframe], list[list]]:
    """The keyframes with every target whose gripper would come closer than clearance_m to the table
    raised until it clears it (module docstring), and [keyframe, arm, raised mm] per raised target.
    IK per arm is chained from q_start through its targets (executor.solve_target, as the execution
    solves them); a target no seed reaches is left as it is (the execution reports it)."""
    clearance = clearance or TableClearance(executor.scene)
    q = {a: np.asarray(v, float).copy() for a, v in q_start.items()}
    out, raised = [], []
    for kf in keyframes:
        targets, changed = dict(kf.targets), False
        for arm, target in kf.targets.items():
            res, _, _ = executor.solve_target(kf.index, arm, target.pose, q[arm])
            if not res.success:
                continue
            missing = clearance_m - clearance.gap(arm, res.q, 2 * clearance_m)
            if 0 < missing <= max_raise_m:
                pose = target.pose.copy()
                pose[2, 3] += missing
                up, _, _ = executor.solve_target(kf.index, arm, pose, q[arm])
                if up.success:
                    targets[arm], res, changed = replace(target, pose=pose), up, True
                    raised.append([kf.index, arm, round(missing * 1e3, 3)])
            q[arm] = res.q
        out.append(replace(kf, targets=targets) if changed else kf)
    return out, raised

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
    """Gap between an arm's gripper and the table top, with the fingers fully open (the scene's
    initial state: the widest the jaw gets, so a tilted jaw's lower finger at its lowest) or, for an
    arm that holds something all along the move (held=True), fully closed: a jaw closed on an object
    is at most the object's width more open than that (uncover_lid's lid skirts, 3 mm), where the
    open jaw's corners put a tilted held jaw's lower finger lower than it is (3 mm at one of BiDP's
    uncover_lid put-downs; the more the jaw tilts, the more).

    The gripper is rigid in the TCP frame, so its gap at a TCP pose needs no IK: the corners of its
    boxes are stored in that frame once per jaw state and the lowest one, carried to the pose, is
    compared with the table top. gap() measures the open jaw at a joint configuration with MuJoCo's
    geom distance."""

    def __init__(self, scene):
        m = scene.model
        self.scene = scene
        self.table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.data = scene.make_data()
        mujoco.mj_kinematics(m, self.data)
        self.gripper: dict[str, list[int]] = {}
        self.corners_tcp: dict[str, np.ndarray] = {}
        self.closed_corners_tcp: dict[str, np.ndarray] = {}
        for arm in scene.arm_qpos_adr:
            bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}/{b}") for b in GRIPPER_BODIES}
            self.gripper[arm] = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies]
            self.corners_tcp[arm] = self._corners_in_tcp(arm)
        closed = scene.make_data()
        for arm in scene.arm_qpos_adr:
            for side in ("left", "right"):
                closed.qpos[m.jnt_qposadr[m.joint(f"{arm}/finger_{side}").id]] = 0.0   # pads touching
        mujoco.mj_kinematics(m, closed)
        for arm in scene.arm_qpos_adr:
            self.closed_corners_tcp[arm] = self._corners_in_tcp(arm, closed)
        if self.table >= 0:
            self.table_top_z = float(self.data.geom_xpos[self.table][2] + m.geom_size[self.table][2])
            centre, half = self.data.geom_xpos[self.table][:2].copy(), m.geom_size[self.table][:2].copy()
            self.table_xy = (centre - half, centre + half)
        self._fromto = np.zeros(6)

    def _corners_in_tcp(self, arm: str, data: mujoco.MjData | None = None) -> np.ndarray:
        m, d = self.scene.model, (self.data if data is None else data)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        corners = []
        for g in self.gripper[arm]:
            if int(m.geom_type[g]) != mujoco.mjtGeom.mjGEOM_BOX:
                raise ValueError(f"arm {arm}: gripper geom {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)} "
                                 "is not a box; the table clearance knows only boxes")
            R = d.geom_xmat[g].reshape(3, 3)
            corners.append(d.geom_xpos[g] + (signs * m.geom_size[g]) @ R.T)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{arm}/tcp")
        R_tcp, p_tcp = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
        return (np.concatenate(corners) - p_tcp) @ R_tcp if corners else np.zeros((0, 3))

    def gap_at_pose(self, arm: str, T_world_tcp: np.ndarray, within_m: float, held: bool = False) -> float | None:
        """Height (m) of the arm's gripper's lowest point above the table top with the TCP at the
        pose (within_m where farther; negative where it is below the top), or None where the gripper
        reaches past the table's edge and the corners alone do not tell (gap() does). held: the jaw
        is closed all along the move (class docstring)."""
        corners = (self.closed_corners_tcp if held else self.corners_tcp).get(arm)
        if self.table < 0 or corners is None or not len(corners):
            return within_m
        world = corners @ T_world_tcp[:3, :3].T + T_world_tcp[:3, 3]
        lowest = float(world[:, 2].min()) - self.table_top_z
        if lowest >= within_m:
            return within_m
        lo, hi = self.table_xy
        inside = np.all((world[:, :2] >= lo) & (world[:, :2] <= hi), axis=1)
        if inside.all():
            return lowest
        return within_m if not inside.any() and lowest > -within_m else None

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
                     clearance: TableClearance | None = None,
                     start_grips: dict[str, str] | None = None) -> tuple[list[BimanualKeyframe], list[list]]:
    """The keyframes with every target whose gripper would come closer than clearance_m to the table
    raised until it clears it (module docstring), and [keyframe, arm, raised mm] per raised target.
    The gap is read from the target pose alone (TableClearance.gap_at_pose; the jaw closed for an arm
    that holds something from its previous target on: start_grips, default open); only a raised target is
    solved by IK (executor.solve_target, seeded with the arm's previous raised solution or q_start),
    and one that IK does not reach is left as it is (the execution reports it)."""
    clearance = clearance or TableClearance(executor.scene)
    q = {a: np.asarray(v, float).copy() for a, v in q_start.items()}
    grip = dict.fromkeys(q_start, "open") if start_grips is None else dict(start_grips)
    out, raised = [], []
    for kf in keyframes:
        targets, changed = dict(kf.targets), False
        for arm, target in kf.targets.items():
            # the jaw moves to the target in its previous state and changes it there: closed all along
            # only between a grasp and a release
            held = grip.get(arm) == "closed" and target.grip == "closed"
            grip[arm] = target.grip
            gap = clearance.gap_at_pose(arm, target.pose, 2 * clearance_m, held)
            if gap is None:   # at the table's edge: measured at the IK solution, as the execution reaches it
                res, _, _ = executor.solve_target(kf.index, arm, target.pose, q[arm])
                if not res.success:
                    continue
                gap = clearance.gap(arm, res.q, 2 * clearance_m)
            missing = clearance_m - gap
            if not 0 < missing <= max_raise_m:
                continue
            pose = target.pose.copy()
            pose[2, 3] += missing
            up, _, _ = executor.solve_target(kf.index, arm, pose, q[arm])
            if up.success:
                targets[arm], changed = replace(target, pose=pose), True
                raised.append([kf.index, arm, round(missing * 1e3, 3)])
                q[arm] = up.q
        out.append(replace(kf, targets=targets) if changed else kf)
    return out, raised

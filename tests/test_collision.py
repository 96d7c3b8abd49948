"""Arm-arm, arm-scene and self collision checks with MuJoCo's collision detection, intended
contacts (fingers on the object being grasped, the gripper on a held object) left out."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.motion import (CollisionChecker, HeldObject, JointLimits, arm_solvers, down_pose,
                                  plan_joint_trajectory)
from yoto_pipeline.motion.planner import JointPathPlanner, PlanQuery
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).parent / "fixtures" / "pick_box.yaml"


@pytest.fixture(scope="module")
def scene():
    return build_scene(load_task(FIXTURE))


@pytest.fixture(scope="module")
def checker(scene):
    return CollisionChecker(scene)


@pytest.fixture(scope="module")
def solvers(scene):
    return arm_solvers(scene.task.workcell)


def _q(solvers, arm, pose, seed=None):
    res = solvers[arm].solve(pose, q_seed=seed)
    assert res.success, res.describe()
    return res.q


def _pairs(cols):
    return {(c.kind, c.arm, c.geom1, c.geom2) for c in cols}


def test_home_is_collision_free(scene, checker):
    assert checker.check(scene.home_q) == []


def test_gripper_in_the_table_is_an_arm_scene_collision(scene, checker, solvers):
    q = _q(solvers, "L", down_pose([0.0, 0.3, 0.0]))   # fingertips 2 cm into the table
    cols = checker.check({"L": q})
    assert cols, "fingers inside the table were not detected"
    assert all(c.kind == "arm_scene" and c.arm == "L" and c.geom2 == "table" for c in cols)
    assert any(c.geom1.startswith("L/finger") or c.geom1.startswith("L/pad") for c in cols)
    assert min(c.distance_m for c in cols) < -0.01
    q_free = _q(solvers, "L", down_pose([0.0, 0.3, 0.05]))  # fingertips 3 cm above
    assert checker.check({"L": q_free}) == []


def test_fingers_on_the_object_to_grasp_are_intended_but_not_the_palm(scene, checker, solvers):
    block = np.array(scene.poses["block"].xy)
    # one finger inside the block (TCP shifted along the jaw axis, x here)
    q = _q(solvers, "L", down_pose([block[0] + 0.03, block[1], 0.03], 0.0))
    cols = checker.check({"L": q})
    assert any(c.geom2 == "block/geom" and c.arm == "L" for c in cols)
    assert checker.check({"L": q}, allowed={"L": {"block"}}) == []
    assert any(c.geom2 == "block/geom" for c in checker.check({"L": q}, allowed={"R": {"block"}})), \
        "the other arm's permission must not cover L"
    # palm pressed into the block top: not a finger, stays a collision
    q_low = _q(solvers, "L", down_pose([block[0], block[1], 0.005], np.pi / 2))
    cols = checker.check({"L": q_low}, allowed={"L": {"block"}})
    assert ("arm_scene", "L", "L/gripper_body", "block/geom") in _pairs(cols)


def test_two_arms_at_one_point_collide(scene, checker, solvers):
    p = [0.05, 0.0, 0.2]
    qL = _q(solvers, "L", down_pose(p, 0.0))
    qR = _q(solvers, "R", down_pose(p, np.pi / 2))
    cols = checker.check({"L": qL, "R": qR})
    assert any(c.kind == "arm_arm" and c.arm == "LR" for c in cols)
    assert all(c.geom1.startswith("L/") or c.geom1.startswith("R/") for c in cols)


def test_self_collision_is_reported(scene, checker):
    q = np.radians([-58.2, 65.7, 145.9, -9.8, 90.0, 121.8])  # wrist folded onto the shoulder
    cols = checker.check({"L": q})
    assert any(c.kind == "self" and c.arm == "L" for c in cols), [c.describe() for c in cols]


def test_trajectory_check_reports_the_first_time_of_each_collision(scene, checker, solvers):
    limits = JointLimits.from_workcell(scene.task.workcell)
    home = scene.home_q
    q_in = _q(solvers, "L", down_pose([0.0, 0.3, -0.01]), home["L"])
    traj = plan_joint_trajectory(home["L"], q_in, limits)
    cols = checker.check_trajectory({"L": traj}, {"R": home["R"]})
    assert cols and all(0 < c.time_s <= traj.duration for c in cols)
    table = [c for c in cols if c.geom2 == "table"]
    assert table and min(c.time_s for c in table) < traj.duration
    q_ok = _q(solvers, "L", down_pose([0.0, 0.3, 0.12]), home["L"])
    assert checker.check_trajectory({"L": plan_joint_trajectory(home["L"], q_ok, limits)}, {"R": home["R"]}) == []


def test_a_held_object_travels_with_the_gripper(scene, checker, solvers):
    data = scene.make_data()
    block = np.array(scene.poses["block"].xy)
    q_grasp = _q(solvers, "L", down_pose([block[0], block[1], 0.03], 0.0))
    data.qpos[scene.arm_qpos_adr["L"]] = q_grasp
    import mujoco
    mujoco.mj_kinematics(scene.model, data)
    held = checker.held_from_state(data, {"L": "block", "R": None})
    assert set(held) == {"L"} and isinstance(held["L"], HeldObject)
    # carry the block over to where the R gripper waits, approaching from its side (+y), jaw
    # vertical, level with the block's bottom and 2 cm too far in: R meets the carried block
    p = np.array([0.05, -0.05, 0.2])
    qL = _q(solvers, "L", down_pose(p, 0.0), q_grasp)
    T_R = np.eye(4)
    T_R[:3, :3] = np.column_stack([[-1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])  # jaw vertical, approach +y
    T_R[:3, 3] = [p[0], p[1] + 0.02, p[2] - 0.03]
    qR = _q(solvers, "R", T_R)
    cols = checker.check({"L": qL, "R": qR}, np.array(data.qpos), held=held)
    assert any(c.arm == "R" and c.geom2 == "block/geom" for c in cols), [c.describe() for c in cols]
    assert not any(c.kind == "arm_arm" for c in cols)
    # the same without carrying: the block stayed behind, R touches nothing
    assert not any(c.geom2 == "block/geom" for c in checker.check({"L": qL, "R": qR}, np.array(data.qpos)))
    # the holding gripper around its own block is intended
    assert not any(c.arm == "L" for c in checker.check({"L": qL}, np.array(data.qpos), held=held))


def test_arriving_contact_counts_only_when_it_lasts_to_the_end(scene, checker, solvers):
    limits = JointLimits.from_workcell(scene.task.workcell)
    block = np.array([*scene.poses["block"].xy, 0.0])
    q_above = _q(solvers, "L", down_pose(block + [0.03, 0, 0.15], 0.0))
    q_press = _q(solvers, "L", down_pose(block + [0.03, 0, 0.03], 0.0), q_above)   # a finger ends in the block
    into = {"L": plan_joint_trajectory(q_above, q_press, limits)}
    assert checker.check_trajectory(into, {"R": scene.home_q["R"]})
    assert checker.check_trajectory(into, {"R": scene.home_q["R"]}, arriving={"L": {"block"}}) == []
    # through the block and out again: the contact does not last to the end
    q_a = _q(solvers, "L", down_pose(block + [-0.1, 0, 0.035], 0.0), q_above)
    q_b = _q(solvers, "L", down_pose(block + [0.1, 0, 0.035], 0.0), q_a)
    through = {"L": plan_joint_trajectory(q_a, q_b, limits)}
    cols = checker.check_trajectory(through, {"R": scene.home_q["R"]}, arriving={"L": {"block"}})
    assert any(c.geom2 == "block/geom" for c in cols)


def test_planner_finds_a_path_around_an_object(scene, checker, solvers):
    limits = JointLimits.from_workcell(scene.task.workcell)
    can = np.array([*scene.poses["can"].xy, 0.0])
    qa = _q(solvers, "R", down_pose(can + [-0.1, 0, 0.06], 0.0))
    qb = _q(solvers, "R", down_pose(can + [0.1, 0, 0.06], 0.0), qa)
    direct = {"R": plan_joint_trajectory(qa, qb, limits)}
    assert any(c.geom2 == "can/geom" for c in checker.check_trajectory(direct, {"L": scene.home_q["L"]}))
    planner = JointPathPlanner(checker, limits)
    query = PlanQuery(("R",), qa, qb, {"L": scene.home_q["L"]}, None, {}, {})
    path = planner.plan(query, np.random.default_rng(0))
    assert path is not None and len(path) >= 3
    assert np.allclose(path[0], qa) and np.allclose(path[-1], qb)
    for a, b in zip(path[:-1], path[1:]):
        seg = {"R": plan_joint_trajectory(a, b, limits)}
        assert checker.check_trajectory(seg, {"L": scene.home_q["L"]}) == []
    # the same query, the same path
    again = planner.plan(query, np.random.default_rng(0))
    assert len(again) == len(path) and all(np.allclose(x, y) for x, y in zip(again, path))


def test_a_carried_object_may_touch_the_keypose_object_only_at_the_ends(scene, checker, solvers):
    """Held object vs the object its keypose refers to: a collision along the way (dragging it
    over that object), intended only within held_ref_free_m of the move's start or end."""
    import mujoco
    from yoto_pipeline.motion.linear import plan_linear
    limits = JointLimits.from_workcell(scene.task.workcell)
    data = scene.make_data()
    block, can = np.array(scene.poses["block"].xy), np.array(scene.poses["can"].xy)
    yaw = -np.pi / 2  # jaw along y: the block leads when carried along x
    q_grasp = _q(solvers, "L", down_pose([block[0], block[1], 0.03], yaw))
    data.qpos[scene.arm_qpos_adr["L"]] = q_grasp
    mujoco.mj_kinematics(scene.model, data)
    held = checker.held_from_state(data, {"L": "block", "R": None})
    base = np.array(data.qpos)
    q0 = _q(solvers, "L", down_pose([can[0] - 0.12, can[1], 0.06], yaw), q_grasp)
    hold = {"R": scene.home_q["R"]}

    def line(x_end):
        lin = plan_linear({"L": (solvers["L"], solvers["L"].fk(q0), down_pose([x_end, can[1], 0.06], yaw), q0)}, limits)
        assert lin is not None
        return lin

    def held_cols(traj, **kw):
        return [c for c in checker.check_trajectory(traj, hold, base, held=held, **kw) if c.kind == "held_scene"]

    through = line(can[0] + 0.12)   # the block (5 cm, bottom 3 cm up) sweeps through the can
    cols = held_cols(through, held_ref={"L": {"can"}}, held_ref_free_m=(0.03, 0.03))
    assert cols and all(c.arm == "L" and c.body1 == "block" and c.geom2.startswith("can") for c in cols), cols
    assert 0.0 < cols[0].time_s < max(t.duration for t in through.values())
    assert held_cols(through) == []   # not asked for: not checked
    # set against the can's side at the end (2 mm in): intended near the end only
    against = line(can[0] - 0.053)
    assert held_cols(against, held_ref={"L": {"can"}}, held_ref_free_m=(0.03, 0.03)) == []
    assert held_cols(against, held_ref={"L": {"can"}}, held_ref_free_m=(-1.0, -1.0))

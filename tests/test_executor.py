"""The bimanual executor in MuJoCo and the oracle runner on the pick_box fixture: friction grasps
(no weld) of a 5 cm block and a 6 cm can, the motion mask (the holding arm keeps its pose),
synchronous keyframes arriving together, failure reports, callbacks and frame recording.

world/predicates.py (another engineer's) scores substeps in production; here a minimal
evaluation of the `lifted`, `grasped` and `all` predicates stands in for it.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest

from yoto_pipeline.motion import (ArmTarget, BimanualExecutor, BimanualKeyframe, MotionError, down_pose,
                                  teaching_keyframes)
from yoto_pipeline.oracle import instance_combinations, run_oracle, run_oracle_all_instances
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).parent / "fixtures" / "pick_box.yaml"


@dataclass
class _Result:
    passed: bool
    detail: str


class MiniTracker:
    """Test stand-in for world.predicates.SubstepTracker: lifted, grasped and all."""

    def __init__(self, scene, data):
        self.model = scene.model
        self.z0 = {o.name: float(data.body(o.name).xpos[2]) for o in scene.task.spec.objects}

    def _geoms_of(self, obj: str) -> set[int]:
        m = self.model
        root = m.body(obj).id
        return {g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] == root}

    def _check(self, pred, data) -> _Result:
        if pred.type == "all":
            parts = [self._check(p, data) for p in pred.of]
            return _Result(all(p.passed for p in parts), "; ".join(p.detail for p in parts))
        if pred.type == "lifted":
            dz = float(data.body(pred.object).xpos[2]) - self.z0[pred.object]
            return _Result(dz >= pred.min_height_m, f"{pred.object} lifted {dz:.3f} m (need {pred.min_height_m})")
        if pred.type == "grasped":
            geoms = self._geoms_of(pred.object)
            pads = {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"{pred.arm}/pad_{s}") for s in ("left", "right")}
            touching = set()
            for c in data.contact[:data.ncon]:
                for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                    if a in pads and b in geoms:
                        touching.add(a)
            return _Result(touching == pads, f"{len(touching)}/2 pads of {pred.arm} on {pred.object}")
        raise NotImplementedError(pred.type)

    def evaluate(self, substep, data) -> _Result:
        return self._check(substep.success, data)


@pytest.fixture(scope="module")
def task():
    return load_task(FIXTURE)


@pytest.fixture(scope="module")
def scene(task):
    return build_scene(task)


@pytest.fixture(scope="module")
def teaching_run(scene):
    """The pick_box teaching executed once, with frames every 50 steps recording the servo targets."""
    data = scene.make_data()
    frames, at_keyframe = [], []

    def on_frame(step, d):
        frames.append((step, float(d.time), {a: np.array(d.ctrl[scene.arm_actuators[a]]) for a in "LR"},
                       {a: float(d.ctrl[scene.gripper_actuator[a]]) for a in "LR"}))

    def on_keyframe(k, d):
        at_keyframe.append((k, float(d.time), float(d.body("block").xpos[2]), float(d.body("can").xpos[2])))
        return False

    result = BimanualExecutor(scene).run(teaching_keyframes(scene), data, on_keyframe=on_keyframe,
                                         on_frame=on_frame, frame_every=50)
    return result, data, frames, at_keyframe


def test_teaching_keyframes_follow_the_handkeypose_convention(scene):
    kfs = teaching_keyframes(scene)
    assert [kf.arms for kf in kfs] == ["L", "L", "L", "R", "R", "R"]
    grasp = kfs[1].targets["L"]
    block = np.array([*scene.poses["block"].xy, 0.0])
    assert np.allclose(grasp.pose[:3, 3], block + [0, 0, 0.03])
    assert np.allclose(grasp.pose[:3, 2], [0, 0, -1])      # approach = z
    assert np.allclose(grasp.pose[:3, 1], [1, 0, 0])       # jaw = y
    assert np.allclose(grasp.pose[:3, 0], np.cross([1, 0, 0], [0, 0, -1]))
    assert grasp.grip == "closed" and grasp.object == "block"


def test_the_grasps_are_friction_not_welds(scene):
    m = scene.model
    types = {int(t) for t in m.eq_type}
    assert types <= {int(mujoco.mjtEq.mjEQ_JOINT)}, "only the finger couplings may be equality constraints"
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_pick_box_lifts_both_objects_by_friction(teaching_run, scene):
    result, data, _, at_keyframe = teaching_run
    assert result.completed, result.summary()
    assert not result.failures
    z_block0, z_can0 = 0.0, 0.0
    # keyframe 3 (index 2): block lifted with the TCP 12 cm higher; the can still on the table
    _, _, zb, zc = at_keyframe[2]
    assert zb - z_block0 > 0.11 and abs(zc - z_can0) < 1e-3
    _, _, zb, zc = at_keyframe[5]
    assert zb - z_block0 > 0.11, "the block slipped while the other arm worked"
    assert zc - z_can0 > 0.12
    for r in result.keyframes:
        for arm in r.tcp_position_error_m:
            assert r.tcp_position_error_m[arm] < 2e-3 and r.tcp_rotation_error_deg[arm] < 0.5, r
        assert r.planned_duration_s > 0.2 and not r.planned_collisions and not r.live_contacts
    tracker = MiniTracker(scene, scene.make_data())
    for sub in scene.task.spec.substeps:
        assert tracker.evaluate(sub, data).passed
    # the grasps hold: two more seconds with nothing commanded
    zb, zc = data.body("block").xpos[2], data.body("can").xpos[2]
    mujoco.mj_step(scene.model, data, nstep=1000)
    assert abs(data.body("block").xpos[2] - zb) < 1e-3 and abs(data.body("can").xpos[2] - zc) < 1e-3


def test_the_holding_arm_keeps_its_pose(teaching_run, scene):
    result, _, frames, at_keyframe = teaching_run
    t_l_done = at_keyframe[2][1]
    home_R = scene.home_q["R"]
    q_L_hold = result.keyframes[2].q_target["L"]
    for _, t, ctrl, grip in frames:
        if t <= t_l_done:
            assert np.allclose(ctrl["R"], home_R), "R moved while only L had keyframes"
        else:
            assert np.allclose(ctrl["L"], q_L_hold), "L moved while it was holding"
            assert grip["L"] == pytest.approx(0.0), "L's gripper let go"
    assert len(frames) == result.sim_steps // 50


def test_callback_stops_the_run_early(scene):
    seen = []
    result = BimanualExecutor(scene).run(teaching_keyframes(scene), on_keyframe=lambda k, d: seen.append(k) or k == 1)
    assert seen == [0, 1] and len(result.keyframes) == 2
    assert result.stopped_by_callback and not result.completed


def test_unreachable_keyframe_is_reported_and_stops(scene):
    kfs = teaching_keyframes(scene)[:1]
    kfs.append(BimanualKeyframe(1, {"R": ArmTarget(down_pose([0.0, 0.7, 0.2]), "open")}))  # 1.25 m from R
    kfs.append(BimanualKeyframe(2, {"L": ArmTarget(down_pose([0.0, 0.2, 0.2]), "open")}))
    result = BimanualExecutor(scene).run(kfs)
    assert len(result.failures) == 1
    f = result.failures[0]
    assert (f.keyframe, f.arm, f.reason) == (1, "R", "ik_unreachable")
    assert len(result.keyframes) == 2 and not result.keyframes[1].q_target
    assert not result.completed


def test_planned_collision_with_the_table_is_not_executed(scene):
    kfs = [BimanualKeyframe(0, {"L": ArmTarget(down_pose([0.0, 0.3, -0.01]), "open")})]
    data = scene.make_data()
    result = BimanualExecutor(scene).run(kfs, data)
    assert result.failures and all(f.reason == "collision" and f.keyframe == 0 for f in result.failures)
    assert any("table" in f.detail for f in result.failures)
    assert result.sim_steps == 0 and data.time == 0.0
    assert result.keyframes[0].planned_collisions


def test_synchronous_keyframe_moves_both_arms_and_they_arrive_together(scene):
    block = np.array([*scene.poses["block"].xy, 0.0])
    can = np.array([*scene.poses["can"].xy, 0.0])
    home_L = scene.make_data().site("L/tcp").xpos.copy()
    kfs = [  # L a short step from home, R a long move; then the other way round
        BimanualKeyframe(0, {"L": ArmTarget(down_pose(home_L + [0.03, -0.03, 0.03], 0.0), "open"),
                             "R": ArmTarget(down_pose(can + [0.05, 0, 0.25], np.pi / 2), "open")}),
        BimanualKeyframe(1, {"L": ArmTarget(down_pose(block + [0.1, -0.05, 0.2]), "open"),
                             "R": ArmTarget(down_pose(can + [0.05, 0.02, 0.22], np.pi / 2), "open")}),
    ]
    arrivals: dict[str, list[float]] = {"L": [], "R": []}
    ex = BimanualExecutor(scene)

    def on_frame(step, d):
        for a in "LR":
            arrivals[a].append(float(np.linalg.norm(d.ctrl[scene.arm_actuators[a]] - goal[a])))

    goal: dict[str, np.ndarray] = {}
    data = scene.make_data()
    for kf in kfs:
        # servo targets along the time-scaled plans: both reach their goals at the same step
        for a in "LR":
            arrivals[a].clear()
        res_ik = {a: ex.solve_target(kf.index, a, t.pose, np.array(data.ctrl[scene.arm_actuators[a]]))
                  for a, t in kf.targets.items()}
        goal = {a: r[0].q for a, r in res_ik.items()}
        result = ex.run([kf], data, on_frame=on_frame, frame_every=1)
        assert result.completed, result.summary()
        r = result.keyframes[0]
        assert set(r.q_target) == {"L", "R"}
        own = r.arm_durations_s
        assert r.planned_duration_s == pytest.approx(max(own.values()))
        dt = scene.model.opt.timestep
        # arrival: the servo target within 0.1 % of the move from the goal
        arrive = {a: dt * (1 + int(np.flatnonzero(np.array(arrivals[a]) < 1e-3 * arrivals[a][0])[0])) for a in "LR"}
        shorter = min(own, key=own.get)
        assert own[shorter] < 0.85 * r.planned_duration_s, "the test needs moves of different lengths"
        # together, and the shorter move later than its own time-optimal duration would have it
        assert abs(arrive["L"] - arrive["R"]) < 0.02, (arrive, own)
        assert min(arrive.values()) > own[shorter] + 0.1, (arrive, own)
        for a in "LR":
            assert r.tcp_position_error_m[a] < 2e-3


def test_oracle_on_pick_box_passes_both_substeps_calvin_style(task):
    result = run_oracle(task, tracker_factory=MiniTracker)
    assert [s.name for s in result.substeps] == ["lift_block", "lift_can"]
    assert all(s.passed and s.evaluated for s in result.substeps), result.summary()
    assert result.length == 2 and result.total == 2 and result.success
    assert result.sim_time_s > 5 and result.wall_time_s > 0
    assert result.instances == {"block": "wood_block", "can": "soda_can"}


def test_oracle_stops_at_the_first_failed_substep(task):
    class Strict(MiniTracker):
        def evaluate(self, substep, data):
            if substep.name == "lift_block":
                return _Result(False, "forced failure")
            return super().evaluate(substep, data)

    result = run_oracle(task, tracker_factory=Strict)
    assert result.length == 0 and not result.success
    assert result.substeps[0].detail == "forced failure"
    assert not result.substeps[1].evaluated and not result.substeps[1].passed
    assert len(result.execution.keyframes) == 3  # stopped at lift_block's end keyframe


def test_all_instance_combinations(task):
    assert instance_combinations(task.spec) == [{"block": "wood_block", "can": "soda_can"}]
    summary = run_oracle_all_instances(task, tracker_factory=MiniTracker)
    assert len(summary.results) == 1 and summary.all_passed
    assert summary.average_length == 2.0 and summary.success_rate == 1.0


def test_a_held_object_moves_in_a_straight_line_with_a_constant_jaw_turn(scene):
    """Lifts with a closed gripper are straight TCP lines; the jaw half-turn chosen for a grasp is
    kept until the release (turning it would turn the object)."""
    tcp_log: list[np.ndarray] = []
    ex = BimanualExecutor(scene)
    kfs = teaching_keyframes(scene)
    data = scene.make_data()
    first = ex.run(kfs[:2], data)
    start = data.site("L/tcp").xpos.copy()
    result = ex.run(kfs[2:3], data, on_frame=lambda s, d: tcp_log.append(d.site("L/tcp").xpos.copy()),
                    frame_every=5, holding=first.final_holding, flips=first.final_flips)
    r = result.keyframes[0]
    assert r.method == "linear" and result.completed
    goal = r.targets["L"][:3, 3]
    axis = (goal - start) / np.linalg.norm(goal - start)
    off_line = [np.linalg.norm((p - start) - np.dot(p - start, axis) * axis) for p in tcp_log]
    assert max(off_line) < 2e-3, f"TCP left the straight line by {max(off_line) * 1e3:.1f} mm"
    assert first.final_flips["L"] == r.jaw_flipped["L"] == first.keyframes[1].jaw_flipped["L"]
    assert data.body("block").xpos[2] > 0.1


def test_an_open_gripper_backs_off_an_object_it_touches(scene):
    block = np.array([*scene.poses["block"].xy, 0.0])
    kfs = [  # one fingertip presses 5 mm into the block top, then the arm goes elsewhere
        BimanualKeyframe(0, {"L": ArmTarget(down_pose(block + [0.04, 0, 0.065], 0.0), "open", "block", "block")}),
        BimanualKeyframe(1, {"L": ArmTarget(down_pose(block + [0.15, 0.05, 0.2], 0.0), "open")}),
    ]
    data = scene.make_data()
    result = BimanualExecutor(scene).run(kfs, data)
    assert result.completed, result.summary()
    assert not result.keyframes[0].planned_collisions   # pressing the object of the keypose is intended
    assert result.keyframes[1].method.startswith("retreat+")
    assert result.keyframes[1].segments >= 2
    assert np.linalg.norm(data.body("block").xpos[:2] - block[:2]) < 5e-3, "the block was dragged along"


def test_keyposes_follow_moved_objects(scene):
    from yoto_pipeline.motion import keyframes_from_object_poses, object_local_frames, scene_frames
    from yoto_pipeline.motion.keyposes import pose2d_matrix
    frames = scene_frames(scene)
    local = object_local_frames(scene)
    shift = pose2d_matrix([0.03, -0.02], 15.0)
    moved = {o: shift @ frames[f"{o}/body"] for o in ("block", "can")}
    original = teaching_keyframes(scene)
    derived = keyframes_from_object_poses(scene.task.spec, moved, local)
    for a, b in zip(original, derived):
        for arm in a.targets:
            assert np.allclose(b.targets[arm].pose, shift @ a.targets[arm].pose, atol=1e-9)
            assert b.targets[arm].grip == a.targets[arm].grip
    with pytest.raises(MotionError, match="no pose given for object"):
        keyframes_from_object_poses(scene.task.spec, {"block": moved["block"]}, local)


def _wrist_limit_lift(scene):
    """R grasps the can from above with its last joint at 165 deg (the jaw turned to suit), then
    lifts it 13 cm turning it 30 deg about the vertical -- toward that joint's +175 deg limit. From
    the nearest IK branch the straight lift cannot be followed; the lift's IK goal lies in another
    branch (the wrist flipped, a joint move of about a turn)."""
    ik = BimanualExecutor(scene).solvers["R"]
    can = np.array([*scene.poses["can"].xy, 0.0])
    q = ik.solve(down_pose(can + [0, 0, 0.18], 0.0), q_seed=scene.home_q["R"]).q
    q[5] = np.radians(165.0)
    T_pre = ik.fk(q)
    dq = q.copy()
    dq[5] += 0.1
    sign = np.sign((T_pre[:3, :3].T @ ik.fk(dq)[:3, :3])[1, 0])  # which way the last joint turns the TCP about z
    c, s = np.cos(sign * np.radians(30.0)), np.sin(sign * np.radians(30.0))
    T_grasp = T_pre.copy()
    T_grasp[2, 3] -= 0.11
    T_lift = T_grasp.copy()
    T_lift[:3, :3] = T_grasp[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    T_lift[2, 3] += 0.13
    return [BimanualKeyframe(0, {"R": ArmTarget(T_pre, "open", "can", "can")}),
            BimanualKeyframe(1, {"R": ArmTarget(T_grasp, "closed", "can", "can")}),
            BimanualKeyframe(2, {"R": ArmTarget(T_lift, "closed", "can", "can")})]


def test_a_held_move_needing_an_ik_branch_switch_is_reported_not_flung(scene):
    kfs = _wrist_limit_lift(scene)
    ex = BimanualExecutor(scene, jaw_symmetric=False)
    data = scene.make_data()
    first = ex.run(kfs[:2], data)   # no held move ahead in this sequence: the nearest branch (165 deg)
    assert first.completed, first.summary()
    assert np.degrees(first.keyframes[1].q_target["R"][5]) == pytest.approx(165.0, abs=3.0)
    can0 = data.body("can").xpos.copy()
    result = ex.run(kfs[2:], data, holding=first.final_holding, flips=first.final_flips)
    assert [(f.keyframe, f.arm, f.reason) for f in result.failures] == [(2, "R", "held_branch_switch")]
    assert "can" in result.failures[0].detail and not result.completed
    assert result.sim_steps == 0, "the joint move into the other branch was executed"
    assert np.linalg.norm(data.body("can").xpos - can0) < 1e-6


def test_lookahead_picks_the_ik_branch_from_which_the_held_moves_go_straight(scene):
    kfs = _wrist_limit_lift(scene)
    ex = BimanualExecutor(scene, jaw_symmetric=False)
    data = scene.make_data()
    q0 = np.array(data.ctrl[scene.arm_actuators["R"]])
    chain = ex._held_chain(kfs, 0, "R")
    assert ex._score_chain("R", chain, False, q0)[1], "from the nearest branch the lift should not go straight"
    result = ex.run(kfs, data)
    assert result.completed, result.summary()
    r0, r2 = result.keyframes[0], result.keyframes[2]
    assert abs(np.degrees(r0.q_target["R"][5]) - 165.0) > 30.0   # another branch, taken while still open
    assert r2.method == "linear"
    assert data.body("can").xpos[2] > 0.1
    assert np.linalg.norm(data.body("can").xpos[:2] - np.array(scene.poses["can"].xy)) < 0.01


def test_a_detour_to_a_grasp_still_ends_with_the_head_on_approach(scene):
    """R starts low beside the can (its fingers at the can's height, 10 cm to +y): the direct joint
    move to the grasp sweeps through the can, so a collision-free detour is planned -- and it ends
    at the pre-approach pose, the last 4 cm a straight descent along the approach axis rather than
    a sideways joint leg."""
    import mujoco
    from yoto_pipeline.motion.executor import _Contacts
    ex = BimanualExecutor(scene)
    ik = ex.solvers["R"]
    can = np.array([*scene.poses["can"].xy, 0.0])
    q_start = ik.solve(down_pose(can + [0.0, 0.1, 0.03], 0.0), q_seed=scene.home_q["R"]).q
    T = down_pose(can + [0.0, 0.0, 0.07], 0.0)
    q_goal = ik.solve(T, q_seed=q_start).q
    kf = BimanualKeyframe(0, {"R": ArmTarget(T, "closed", "can", "can")})
    data = scene.make_data()
    data.qpos[scene.arm_qpos_adr["R"]] = q_start
    mujoco.mj_forward(scene.model, data)
    grip, holding = {"L": "open", "R": "open"}, {"L": None, "R": None}
    ctx = _Contacts({}, {"R": {"can"}}, {}, {})
    seg, actx, q_pre = ex._approach(kf, {"R": q_goal}, {"R": T}, data, grip, ctx)
    assert seg is not None
    plain = ex.plan_keyframe(0, {"R": q_start}, {"R": q_goal}, {"R": T}, data, grip, holding, ctx)
    assert plain.method == "planned" and plain.avoided   # the direct move collides
    plan = ex.plan_keyframe(0, {"R": q_start}, {"R": q_goal}, {"R": T}, data, grip, holding, ctx,
                            final_approach=(seg, actx, q_pre))
    assert plan.method == "planned+approach" and not plan.collisions and plan.avoided
    assert plan.segments[-1] is seg and np.allclose(plan.q_goal["R"], seg["R"].q_goal)
    p0 = ik.fk(q_pre["R"])[:3, 3]
    assert np.allclose(plan.segments[-2]["R"].q_goal, q_pre["R"])   # the detour ends at the pre-approach pose
    axis = T[:3, 2]
    assert np.dot(T[:3, 3] - p0, axis) == pytest.approx(ex.approach_m, abs=1e-3)
    for t in np.linspace(0.0, seg["R"].duration, 11):
        d = ik.fk(seg["R"].at(float(t))[0])[:3, 3] - p0
        assert np.linalg.norm(d - np.dot(d, axis) * axis) < 2e-3   # head-on: along the approach axis


def test_a_carried_object_dragged_over_the_keypose_object_is_a_collision(scene):
    """L carries the block straight through the can to a pose given relative to the can: the
    block-vs-can contacts along the way are collisions (intended only in the last few cm), so the
    straight move is avoided and a detour that keeps the block off the can is executed."""
    block = np.array([*scene.poses["block"].xy, 0.0])
    can = np.array([*scene.poses["can"].xy, 0.0])
    yaw = -np.pi / 2
    kfs = [BimanualKeyframe(0, {"L": ArmTarget(down_pose(block + [0, 0, 0.12], yaw), "open", "block", "block")}),
           BimanualKeyframe(1, {"L": ArmTarget(down_pose(block + [0, 0, 0.03], yaw), "closed", "block", "block")}),
           BimanualKeyframe(2, {"L": ArmTarget(down_pose(can + [-0.12, 0, 0.07], yaw), "closed", "block", "block")}),
           BimanualKeyframe(3, {"L": ArmTarget(down_pose(can + [0.12, 0, 0.07], yaw), "closed", "can", "can")})]
    data = scene.make_data()
    result = BimanualExecutor(scene).run(kfs, data)
    assert result.completed, result.summary()
    r = result.keyframes[3]
    assert any(c.kind == "held_scene" and c.body1 == "block" and c.body2 == "can" for c in r.avoided_collisions)
    assert r.method == "planned" and not r.planned_collisions
    assert not any(c.geom1.startswith("block") or c.geom2.startswith("block") for c in r.live_contacts)
    assert np.linalg.norm(data.body("can").xpos[:2] - can[:2]) < 2e-3, "the can was pushed"


def _press_from_above(scene, tcp_height_m: float, goals):
    """Closed fingers lowered over the block onto a TCP height (the tips reach 2 cm below it)."""
    block = np.array([*scene.poses["block"].xy, 0.0])
    kfs = [BimanualKeyframe(0, {"L": ArmTarget(down_pose(block + [0, 0, 0.14], 0.0), "closed")}),
           BimanualKeyframe(1, {"L": ArmTarget(down_pose(block + [0, 0, tcp_height_m], 0.0), "closed", "block", "block")})]
    data = scene.make_data()
    result = BimanualExecutor(scene).run(kfs, data, contact_goals=goals)
    from yoto_pipeline.world.state import gripper_contacts
    return result, bool(gripper_contacts(scene, data, "L", "block"))


def test_a_contact_keyframe_that_stops_short_is_a_guarded_move(scene):
    from yoto_pipeline.motion.executor import GUARD_TRAVEL_M
    # the tips stop 5 mm above the 5 cm block's top
    result, touching = _press_from_above(scene, 0.075, None)
    assert result.completed, result.summary()
    assert not touching and not result.keyframes[1].guard_travel_m
    result, touching = _press_from_above(scene, 0.075, {1: {"L": "block"}})
    assert result.completed, result.summary()
    assert touching
    assert 0.004 <= result.keyframes[1].guard_travel_m["L"] <= 0.008
    # a part farther than the guard's travel is not searched for further
    result, touching = _press_from_above(scene, 0.095, {1: {"L": "block"}})
    assert not touching
    assert result.keyframes[1].guard_travel_m["L"] == pytest.approx(GUARD_TRAVEL_M)
    # an arm already touching makes no guarded move
    result, touching = _press_from_above(scene, 0.068, {1: {"L": "block"}})
    assert touching and not result.keyframes[1].guard_travel_m


def test_contact_goals_come_from_the_substeps_that_ask_for_contact():
    from yoto_pipeline.world.predicates import contact_goals
    spec = load_task(Path(__file__).parents[1] / "task_specs" / "open_box.yaml").spec
    assert contact_goals(spec.substeps) == {2: {"L": "flap_box/flap_long_a", "R": "flap_box/flap_long_b"},
                                            10: {"L": "flap_box/flap_short_b", "R": "flap_box/flap_short_a"}}
    spec = load_task(Path(__file__).parents[1] / "task_specs" / "uncover_lid.yaml").spec
    goals = contact_goals(spec.substeps)
    assert all(set(v.values()) == {"lidded_box/lid"} for v in goals.values())   # "not contact" is no goal
    assert len(goals) == 2

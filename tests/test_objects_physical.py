"""Physically demanding objects (capped bottle, water bottle, flap box): frames and joints per
kinds.py, resting still, and the interactions their tasks need, driven by a test gripper.

The test gripper is the workcell's own gripper geometry (world.robot._gripper_xml: body, finger
links, pads, coupled fingers, one squeeze-limited position servo on the finger tendon) on a free
body welded to a mocap target, spliced into the task scene's MJCF. The weld gives the gripper real
velocities, so its pad contacts carry friction (a bare mocap body teleports: its pads would not
drag what they touch). The gripper's frame is the TCP frame (z = approach, y = jaw).
"""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from yoto_pipeline.spec import KINDS, load_task
from yoto_pipeline.spec.models import Pose2D
from yoto_pipeline.world import state
from yoto_pipeline.world.objects import ObjectBuildError, builder_for
from yoto_pipeline.world.objects.base import ObjectContext
from yoto_pipeline.world.objects.flap_box import OPEN_LIMIT_DEG, net_torque, solve_spring
from yoto_pipeline.world.robot import _gripper_xml
from yoto_pipeline.world.runtime import (RuntimeRuleError, apply_runtime_rules, compile_runtime_rules,
                                         rules_of, scene_rules)
from yoto_pipeline.world.scene import build_scene

FIXTURES = Path(__file__).parent / "fixtures"
FLAPS = ("flap_long_a", "flap_long_b", "flap_short_a", "flap_short_b")


def _task(name: str):
    return load_task(FIXTURES / f"objects_phys_{name}.yaml")


@pytest.fixture(scope="module")
def unscrew_task():
    return _task("unscrew")


@pytest.fixture(scope="module")
def pour_task():
    return _task("pour")


@pytest.fixture(scope="module")
def box_task():
    return _task("box")


# --------------------------------------------------------------------------- test gripper

def tcp_rotation(approach, jaw) -> np.ndarray:
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(jaw, float) - (np.asarray(jaw, float) @ z) * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def with_gripper(scene, p: str = "H/") -> mujoco.MjModel:
    """The scene plus a free-flying copy of the workcell gripper named p..., driven by mocap p+'hand'."""
    robot = scene.task.workcell.robot
    g = robot.gripper
    tcp_z = g.body_length_m + g.finger_length_m - g.tcp_depth_m
    body = (f'<body name="{p}hand" mocap="true" pos="0 0 1"/>'
            f'<body name="{p}base" pos="0 0 1"><freejoint name="{p}free"/>'
            f'<body name="{p}mount" pos="0 0 {-tcp_z}">{_gripper_xml(robot, p, [])}</body></body>')
    tendon = (f'<fixed name="{p}jaw"><joint joint="{p}finger_left" coef="1"/>'
              f'<joint joint="{p}finger_right" coef="1"/></fixed>')
    eq = (f'<joint name="{p}finger_couple" joint1="{p}finger_left" joint2="{p}finger_right" '
          f'polycoef="0 1 0 0 0" solref="0.005 1"/>'
          f'<weld name="{p}drive" body1="{p}hand" body2="{p}base" solref="0.004 1" solimp="0.95 0.99 0.001"/>')
    act = (f'<position name="{p}gripper" tendon="{p}jaw" kp="{g.squeeze_force_n / 0.004:.6g}" kv="20" '
           f'ctrlrange="0 {g.max_opening_m}" forcerange="{-g.squeeze_force_n} {g.squeeze_force_n}"/>')
    xml = scene.xml
    for tag, extra in (("</worldbody>", body), ("</tendon>", tendon), ("</equality>", eq), ("</actuator>", act)):
        assert tag in xml
        xml = xml.replace(tag, extra + tag, 1)
    return mujoco.MjModel.from_xml_string(xml)


class Gripper:
    """Moves the mocap target along smooth (cosine-eased) paths, steps physics, applies the
    scene's runtime rules every step."""

    def __init__(self, scene, opening: float | None = None):
        self.scene = scene
        self.model = with_gripper(scene)
        self.data = mujoco.MjData(self.model)
        self.g = scene.task.workcell.robot.gripper
        self.mocap = self.model.body("H/hand").mocapid[0]
        self.act = self.model.actuator("H/gripper").id
        self.rules = compile_runtime_rules(self.model, rules_of(scene.objects))
        self.fired: list[tuple[float, str]] = []
        open_q = (self.g.max_opening_m if opening is None else opening) / 2
        for side in ("left", "right"):
            self.data.qpos[self.model.jnt_qposadr[self.model.joint(f"H/finger_{side}").id]] = open_q
        self.data.ctrl[self.act] = 2 * open_q
        mujoco.mj_forward(self.model, self.data)

    def place(self, pos, R) -> None:
        self._set(pos, R)
        adr = self.model.jnt_qposadr[self.model.joint("H/free").id]
        self.data.qpos[adr:adr + 3] = pos
        self.data.qpos[adr + 3:adr + 7] = self.data.mocap_quat[self.mocap]
        mujoco.mj_forward(self.model, self.data)

    def _set(self, pos, R) -> None:
        q = np.empty(4)
        mujoco.mju_mat2Quat(q, np.asarray(R, float).ravel())
        self.data.mocap_pos[self.mocap] = pos
        self.data.mocap_quat[self.mocap] = q

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.data.mocap_quat[self.mocap])
        return self.data.mocap_pos[self.mocap].copy(), R.reshape(3, 3)

    def step(self, n: int = 1, hook=None) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            self.fired += [(self.data.time, name) for name in self.rules.apply(self.data)]
            if hook is not None:
                hook()

    def _n(self, duration: float) -> int:
        return max(1, int(round(duration / self.model.opt.timestep)))

    def move(self, pos=None, R=None, duration: float = 1.0, grip: float | None = None, hook=None) -> None:
        p0, R0 = self.pose()
        p1 = p0 if pos is None else np.asarray(pos, float)
        slerp = Slerp([0, 1], Rotation.from_matrix([R0, R0 if R is None else R]))
        c0, n = self.data.ctrl[self.act], self._n(duration)
        for i in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * i / n)
            self._set(p0 + s * (p1 - p0), slerp([s]).as_matrix()[0])
            if grip is not None:
                self.data.ctrl[self.act] = c0 + s * (grip - c0)
            self.step(1, hook)

    def rotate_about(self, point, axis, angle_rad: float, duration: float, hook=None) -> None:
        p0, R0 = self.pose()
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        n = self._n(duration)
        for i in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * i / n)
            Rs = Rotation.from_rotvec(axis * angle_rad * s).as_matrix()
            self._set(point + Rs @ (p0 - point), Rs @ R0)
            self.step(1, hook)

    def squeeze(self, duration: float = 0.4) -> None:
        self.move(duration=duration, grip=0.0)
        self.step(100)

    def release(self, duration: float = 0.3) -> None:
        self.move(duration=duration, grip=self.g.max_opening_m)

    def joint(self, name: str) -> float:
        return float(self.data.qpos[self.model.jnt_qposadr[self.model.joint(name).id]])

    def site(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()


def assert_no_warnings(data) -> None:
    """MuJoCo raised no instability or overflow warning (bad qacc, too many contacts, ...)."""
    counts = {w.name: data.warning[int(w)].number for w in (
        mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL)}
    assert not any(counts.values()), counts


def yaw_deg(data, body: str) -> float:
    q = data.body(body).xquat
    return math.degrees(2 * math.atan2(q[3], q[0]))


def tilt_deg(data, body: str) -> float:
    return math.degrees(math.acos(np.clip(data.body(body).xmat.reshape(3, 3)[2, 2], -1, 1)))


# --------------------------------------------------------------------------- structure

CASES = [("unscrew", "bottle"), ("pour", "bottle"), ("box", "box")]


def _instances(task, obj):
    return [i.category for i in task.spec.object(obj).instances]


@pytest.mark.parametrize("fixture,obj", CASES)
def test_frames_joints_and_bodies_exist(fixture, obj):
    task = _task(fixture)
    kind = task.spec.object(obj).kind
    info = KINDS[kind]
    for category in _instances(task, obj):
        scene = build_scene(task, instances={obj: category})
        m = scene.model
        assert m.body(obj).id > 0
        for frame in info.frames:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{obj}/{frame}") >= 0, (category, frame)
        for joint in info.joints:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{obj}/{joint}")
            assert jid >= 0, (category, joint)
        # the world's state queries see them: an object, its frames, its joints
        assert obj in state.object_names(m)
        assert {f"{obj}/{f}" for f in info.frames} <= set(state.object_frames(m))
        assert {f"{obj}/{j}" for j in info.joints} <= set(state.object_joints(m))


def test_capped_bottle_layout(unscrew_task):
    for category in _instances(unscrew_task, "bottle"):
        scene = build_scene(unscrew_task, instances={"bottle": category})
        m, d = scene.model, scene.make_data()
        inst = scene.instances["bottle"]
        h = inst.size_cm[0] / 100
        params = {k: inst.params.get(k, v) for k, v in KINDS["capped_bottle"].params.items()}
        T_body = state.frame_pose(m, d, "bottle")
        T_cap = state.frame_pose(m, d, "bottle/cap")
        local = np.linalg.inv(T_body) @ T_cap
        np.testing.assert_allclose(local[:3, 3], [0, 0, h], atol=1e-6)   # cap top centre
        np.testing.assert_allclose(local[:3, :3], np.eye(3), atol=1e-9)  # z up, axes of the body
        turn, rise = m.joint("bottle/cap_turn"), m.joint("bottle/cap_rise")
        assert int(turn.type[0]) == state.HINGE and int(rise.type[0]) == state.SLIDE
        np.testing.assert_allclose(turn.axis, [0, 0, 1])
        np.testing.assert_allclose(rise.axis, [0, 0, 1])
        assert turn.range[0] == 0.0 and turn.range[1] > 2 * np.pi * params["free_after_turns"]
        assert turn.armature[0] >= 0.01
        # the pads can out-torque the hinge friction: frictionloss below 2 mu F r
        cap_r = params["cap_diameter_cm"] / 200
        squeeze = scene.task.workcell.robot.gripper.squeeze_force_n
        capacity = 2 * scene.task.workcell.physics.contact_friction[0] * squeeze * cap_r
        assert 0 < turn.frictionloss[0] < 0.25 * capacity
        thread = m.equality("bottle/thread")
        np.testing.assert_allclose(thread.data[1], params["thread_pitch_m"] / (2 * np.pi))
        # the cap is a free body of its own, the bottle's part for object queries, a grippable size
        cap = m.body("bottle/cap")
        assert cap.parentid[0] == 0 and m.jnt_type[cap.jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE
        assert m.body("bottle/cap").id in state.target_body_ids(m, "bottle")
        assert state.target_body_ids(m, "bottle/cap") == {cap.id}
        assert 0.02 <= params["cap_diameter_cm"] / 100 <= 0.05 and 0.05 <= inst.size_cm[1] / 100 <= 0.07
        assert 0.002 < cap.mass[0] < 0.01
        total = m.body_subtreemass[m.body("bottle").id] + cap.mass[0]
        assert total == pytest.approx(inst.mass_kg, rel=1e-3)
        assert scene.objects["bottle"].runtime_rules[0]["min_value"] == pytest.approx(
            2 * np.pi * params["free_after_turns"])


def test_water_bottle_layout(pour_task):
    for category in _instances(pour_task, "bottle"):
        scene = build_scene(pour_task, instances={"bottle": category})
        m, d = scene.model, scene.make_data()
        inst = scene.instances["bottle"]
        h, dia = (v / 100 for v in inst.size_cm)
        count = int(inst.params.get("particles", KINDS["water_bottle"].params["particles"]))
        radius = KINDS["water_bottle"].params["particle_radius_m"]
        local = np.linalg.inv(state.frame_pose(m, d, "bottle")) @ state.frame_pose(m, d, "bottle/mouth")
        np.testing.assert_allclose(local[:3, 3], [0, 0, h], atol=1e-6)
        np.testing.assert_allclose(local[:3, :3], np.eye(3), atol=1e-9)
        names = scene.objects["bottle"].particle_bodies
        assert len(names) == count == len(set(names))
        for name in names:
            body = m.body(name)
            assert body.parentid[0] == 0
            geom = m.geom(body.geomadr[0])
            assert int(geom.type[0]) == mujoco.mjtGeom.mjGEOM_SPHERE and geom.size[0] == pytest.approx(radius)
            assert int(geom.condim[0]) == 1
            assert body.mass[0] == pytest.approx(1000 * 4 / 3 * np.pi * radius ** 3)
        pts = state.particle_positions(scene, d, "bottle")
        assert state.points_in_container(m, d, state.container_of(scene, "bottle"), pts).all()
        # particles do not overlap each other at t=0
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(count)
        assert dist.min() >= 2 * radius
        # a particle of the bottle is not the bottle for contact queries
        assert not set(m.body(n).id for n in names) & state.target_body_ids(m, "bottle", names)
        assert m.body_subtreemass[m.body("bottle").id] == pytest.approx(inst.mass_kg)
        assert 0.05 <= dia <= 0.07


def test_flap_box_layout(box_task):
    for category in _instances(box_task, "box"):
        scene = build_scene(box_task, instances={"box": category})
        m, d = scene.model, scene.make_data()
        inst = scene.instances["box"]
        L, W, H = (v / 100 for v in inst.size_cm)
        params = {k: inst.params.get(k, v) for k, v in KINDS["flap_box"].params.items()}
        T_inv = np.linalg.inv(state.frame_pose(m, d, "box"))
        expect = {  # free-edge midpoint, hinge axis (+ opens), hinge -> free edge
            "flap_long_a": ((0, W / 2 - params["long_flap_cm"] / 100), (-1, 0, 0), (0, -1, 0)),
            "flap_long_b": ((0, -W / 2 + params["long_flap_cm"] / 100), (1, 0, 0), (0, 1, 0)),
            "flap_short_a": ((L / 2 - params["short_flap_cm"] / 100, 0), (0, 1, 0), (-1, 0, 0)),
            "flap_short_b": ((-L / 2 + params["short_flap_cm"] / 100, 0), (0, -1, 0), (1, 0, 0)),
        }
        for flap, (xy, axis, inward) in expect.items():
            local = T_inv @ state.frame_pose(m, d, f"box/{flap}")
            np.testing.assert_allclose(local[:2, 3], xy, atol=1e-6)
            assert H - 0.008 < local[2, 3] < H
            np.testing.assert_allclose(local[:3, 0], axis, atol=1e-9)
            np.testing.assert_allclose(local[:3, 1], inward, atol=1e-9)
            np.testing.assert_allclose(local[:3, 2], [0, 0, 1], atol=1e-9)
            j = m.joint(f"box/{flap}")
            assert int(j.type[0]) == state.HINGE
            assert j.range[0] == 0.0 and math.degrees(j.range[1]) == pytest.approx(OPEN_LIMIT_DEG)
            # the hinge axis in the box frame is the site's x axis (positive opens)
            R_flap = T_inv[:3, :3] @ d.body(f"box/{flap}").xmat.reshape(3, 3)
            np.testing.assert_allclose(R_flap @ j.axis, axis, atol=1e-9)
        assert m.body_subtreemass[m.body("box").id] == pytest.approx(inst.mass_kg, rel=1e-6)


def test_builders_are_deterministic(unscrew_task, pour_task, box_task):
    for task in (unscrew_task, pour_task, box_task):
        assert build_scene(task).xml == build_scene(task).xml


def _ctx(task, obj, **params):
    o = task.spec.object(obj)
    inst = o.instances[0].model_copy(update={"params": {**o.instances[0].params, **params}})
    return ObjectContext(o, inst, Pose2D(xy=(0.0, 0.0)), task.workcell.physics)


def test_builders_reject_impossible_instances(unscrew_task, pour_task, box_task):
    cases = [
        (unscrew_task, "bottle", {"cap_diameter_cm": 7.0}, "cap_diameter_cm"),
        (unscrew_task, "bottle", {"thread_pitch_m": 0.0}, "thread_pitch_m"),
        (pour_task, "bottle", {"particles": 2000}, "do not fit"),
        (pour_task, "bottle", {"mouth_diameter_cm": 1.5}, "mouth_diameter_cm"),
        (box_task, "box", {"long_flap_cm": 16.0}, "long flaps"),
        (box_task, "box", {"short_flap_cm": 18.0}, "short flaps"),
        (box_task, "box", {"overcentre_deg": 60.0}, "overcentre_deg"),
        (box_task, "box", {"spring_nm_per_rad": 1e-5}, "turns over"),
    ]
    for task, obj, params, needle in cases:
        ctx = _ctx(task, obj, **params)
        with pytest.raises(ObjectBuildError, match=needle) as err:
            builder_for(ctx.obj.kind)(ctx)
        assert repr(obj) in str(err.value)


# --------------------------------------------------------------------------- resting

@pytest.mark.parametrize("fixture", ["unscrew", "pour", "box"])
def test_objects_rest_still_for_2s(fixture):
    task = _task(fixture)
    for category in _instances(task, task.spec.objects[0].name):
        obj = task.spec.objects[0].name
        scene = build_scene(task, instances={obj: category})
        m, d = scene.model, scene.make_data()
        p0, yaw0 = d.body(obj).xpos.copy(), yaw_deg(d, obj)
        joints0 = {j: state.joint_value(m, d, f"{obj}/{j}") for j in KINDS[scene.task.spec.object(obj).kind].joints}
        cap0 = d.site("bottle/cap").xpos.copy() if fixture == "unscrew" else None
        for _ in range(int(2.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
            assert not apply_runtime_rules(scene, d)
        assert np.isfinite(d.qpos).all()
        assert_no_warnings(d)
        assert np.linalg.norm(d.body(obj).xpos - p0) < 1e-3, category
        assert abs(yaw_deg(d, obj) - yaw0) < 0.5 and tilt_deg(d, obj) < 0.5, category
        for j, v0 in joints0.items():
            tol = 0.5 if state.joint_unit(m, f"{obj}/{j}") == "deg" else 2e-4
            assert abs(state.joint_value(m, d, f"{obj}/{j}") - v0) < tol, (category, j)
        if fixture == "unscrew":
            assert np.linalg.norm(d.site("bottle/cap").xpos - cap0) < 3e-4
            assert d.eq_active[m.equality("bottle/thread").id] and d.eq_active[m.equality("bottle/cap_hold").id]
        if fixture == "pour":
            pts = state.particle_positions(scene, d, "bottle")
            assert state.points_in_container(m, d, state.container_of(scene, "bottle"), pts).all(), category
            vel = np.array([np.linalg.norm(d.body(n).cvel[3:]) for n in scene.objects["bottle"].particle_bodies])
            assert vel.max() < 0.02, category
        if fixture == "box":
            for flap in FLAPS:
                assert abs(state.joint_value(m, d, f"box/{flap}")) < 0.5


# --------------------------------------------------------------------------- runtime rules

def test_cap_release_rule_fires_once_past_free_after_turns(unscrew_task):
    scene = build_scene(unscrew_task)
    m, d = scene.model, scene.make_data()
    rules = scene_rules(scene)
    assert scene_rules(scene) is rules  # compiled once, cached on the scene
    assert rules.names == ("bottle/cap_release",)
    turn_adr = m.jnt_qposadr[m.joint("bottle/cap_turn").id]
    eqs = [m.equality("bottle/thread").id, m.equality("bottle/cap_hold").id]
    limit = 2 * np.pi * KINDS["capped_bottle"].params["free_after_turns"]
    d.qpos[turn_adr] = limit - 0.01
    assert apply_runtime_rules(scene, d) == [] and d.eq_active[eqs].all()
    d.qpos[turn_adr] = limit + 0.01
    assert apply_runtime_rules(scene, d) == ["bottle/cap_release"]
    assert not d.eq_active[eqs].any()
    assert rules.fired(d) == ["bottle/cap_release"]
    d.qpos[turn_adr] = 0.0  # one-way: turning back does not re-thread the cap
    assert apply_runtime_rules(scene, d) == [] and not d.eq_active[eqs].any()
    scene.reset(d)
    assert d.eq_active[eqs].all() and rules.fired(d) == []


def test_runtime_rules_reject_bad_rules(unscrew_task):
    scene = build_scene(unscrew_task)
    good = scene.objects["bottle"].runtime_rules[0]
    bad = [
        ({**good, "type": "weld_later"}, "rule type"),
        ({**good, "joint": "bottle/nope"}, "joint 'bottle/nope'"),
        ({**good, "joint": "bottle/cap_free"}, "not a hinge or slide"),
        ({**good, "equalities": ["bottle/nope"]}, "equality 'bottle/nope'"),
        ({**good, "equalities": []}, "at least one equality"),
        ({k: v for k, v in good.items() if k != "min_value"}, "missing fields"),
        ({**good, "extra": 1}, "unknown fields"),
    ]
    for rule, needle in bad:
        with pytest.raises(RuntimeRuleError, match=needle) as err:
            compile_runtime_rules(scene.model, {"bottle": [rule]})
        assert "object 'bottle' runtime_rules[0]" in str(err.value)
    assert compile_runtime_rules(scene.model, {}).apply(scene.make_data()) == []


# --------------------------------------------------------------------------- unscrewing

def _unscrew(scene, twist_deg: float, max_cycles: int = 12):
    """Grip the cap from above, twist +twist_deg (loosening: CCW seen from above) at about the
    robot wrist's speed, release, twist back; until the cap comes free. Then lift it 10 cm, carry
    it 12 cm aside and put it down on the table. Returns the per-cycle log and the gripper."""
    grip = Gripper(scene)
    d = grip.data
    inst = scene.instances["bottle"]
    params = {k: inst.params.get(k, v) for k, v in KINDS["capped_bottle"].params.items()}
    cap_h = params["cap_height_cm"] / 100
    R = tcp_rotation([0, 0, -1], [0, 1, 0])
    grip.place(grip.site("bottle/cap") + [0, 0, 0.06], R)
    grip.step(100)
    yaw0 = yaw_deg(d, "bottle")
    log = []
    for _ in range(max_cycles):
        top = grip.site("bottle/cap")
        turn0 = grip.joint("bottle/cap_turn")
        grip.move(pos=top - [0, 0, cap_h / 2], duration=0.4)
        grip.squeeze()
        grip.rotate_about(grip.pose()[0], [0, 0, 1], math.radians(twist_deg), twist_deg / 75.0)
        turned = grip.joint("bottle/cap_turn")
        grip.release()
        grip.move(pos=grip.pose()[0] + [0, 0, 0.012], duration=0.2)
        free = bool(grip.fired)
        log.append({"turn0": turn0, "turn": turned, "dz": grip.site("bottle/cap")[2] - top[2], "free": free,
                    "bottle_yaw": yaw_deg(d, "bottle")})
        if free:
            break
        grip.move(R=R, duration=twist_deg / 150.0)
    # lift the freed cap away, put it down beside the bottle
    top = grip.site("bottle/cap")
    grip.move(pos=top - [0, 0, cap_h / 2], duration=0.4)
    grip.squeeze()
    grip.move(pos=grip.pose()[0] + [0, 0, 0.1], duration=1.0)
    lifted = grip.site("bottle/cap")[2] - top[2]
    bottle_z = d.body("bottle").xpos[2]
    aside = grip.pose()[0] + [-0.12, 0.0, 0.0]
    grip.move(pos=aside, duration=1.0)
    grip.move(pos=[aside[0], aside[1], cap_h / 2 + 0.002], duration=1.0)
    grip.release()
    grip.move(pos=grip.pose()[0] + [0, 0, 0.1], duration=0.5)
    grip.step(500)
    return log, grip, {"lifted": lifted, "bottle_z_while_lifting": bottle_z, "cap_h": cap_h,
                       "pitch": params["thread_pitch_m"], "turns": params["free_after_turns"], "yaw0": yaw0}


def _check_unscrew(log, grip, info, twist_deg):
    d = grip.data
    pitch, turns = info["pitch"], info["turns"]
    threaded = [c for c in log if not c["free"]]
    assert threaded, "the cap came free in the first twist"
    for c in threaded:
        turned = c["turn"] - c["turn0"]
        assert math.degrees(turned) > 0.85 * twist_deg  # the pads turn the cap, little slip
        assert c["dz"] == pytest.approx(pitch * turned / (2 * np.pi), rel=0.15, abs=1e-4)  # rises with the pitch
        assert abs(c["bottle_yaw"] - info["yaw0"]) < 2.0  # the bottle, on the table alone, does not turn
    # free after free_after_turns turns, within the twist that crossed it
    assert len(grip.fired) == 1 and grip.fired[0][1] == "bottle/cap_release"
    last = log[-1]
    assert last["free"] and not grip.data.eq_active[grip.model.equality("bottle/thread").id]
    assert last["turn0"] < 2 * np.pi * turns <= last["turn"] + 1e-3
    total_turns = last["turn"] / (2 * np.pi)
    assert turns <= total_turns < turns + twist_deg / 360 + 0.05
    # lifted away with the gripper, the bottle stays down
    assert info["lifted"] > 0.095
    assert abs(info["bottle_z_while_lifting"]) < 2e-3
    # put down upright on the table, away from the bottle
    cap = grip.site("bottle/cap")
    assert cap[2] == pytest.approx(info["cap_h"], abs=2e-3)
    assert tilt_deg(d, "bottle/cap") < 5.0
    bottle = d.body("bottle").xpos
    assert np.hypot(*(cap[:2] - bottle[:2])) > 0.1
    assert tilt_deg(d, "bottle") < 2.0
    assert_no_warnings(d)


def test_cap_unscrews_comes_free_and_is_put_down(unscrew_task):
    scene = build_scene(unscrew_task)
    log, grip, info = _unscrew(scene, twist_deg=120.0)
    _check_unscrew(log, grip, info, 120.0)
    assert len(log) == 5  # 5 x ~118 deg crosses 1.5 turns


def test_cap_stays_on_a_carried_and_tilted_bottle(unscrew_task):
    """Held by the bottle, lifted, swung and turned upside down: the threaded cap does not move."""
    scene = build_scene(unscrew_task)
    grip = Gripper(scene)
    m, d = grip.model, grip.data
    bx, by = unscrew_task.spec.placement.objects["bottle"].teach.xy
    grasp = np.array([bx, by, 0.09])
    grip.place(grasp - [0.08, 0, 0], tcp_rotation([1, 0, 0], [0, 1, 0]))
    grip.step(100)
    grip.move(pos=grasp, duration=0.6)
    grip.squeeze()
    rest = np.linalg.inv(state.frame_pose(m, d, "bottle")) @ state.frame_pose(m, d, "bottle/cap")
    grip.move(pos=grasp + [-0.1, -0.1, 0.15], duration=1.0)
    grip.rotate_about(grip.pose()[0], [1, 0, 0], math.radians(180), 2.0)
    grip.step(200)
    now = np.linalg.inv(state.frame_pose(m, d, "bottle")) @ state.frame_pose(m, d, "bottle/cap")
    assert tilt_deg(d, "bottle") > 170  # upside down, still held
    assert np.linalg.norm(now[:3, 3] - rest[:3, 3]) < 3e-4
    assert abs(grip.joint("bottle/cap_turn")) < math.radians(0.5) and not grip.fired
    assert_no_warnings(d)


@pytest.mark.slow
@pytest.mark.parametrize("category,twist", [("soda_bottle", 90.0), ("soda_bottle", 170.0), ("narrow_bottle", 150.0)])
def test_cap_unscrews_other_twists_and_sizes(unscrew_task, category, twist):
    scene = build_scene(unscrew_task, instances={"bottle": category})
    log, grip, info = _unscrew(scene, twist_deg=twist)
    _check_unscrew(log, grip, info, twist)


# --------------------------------------------------------------------------- pouring

TILT_DEG = 110.0
MUG_BEYOND_MOUTH = 0.045


def _pour(task, category: str, rest_s: float = 0.2):
    """After rest_s with the gripper 8 cm away, grip the bottle from the side at half height, lift it 15 cm, shake it along the table,
    carry it over the mug and tilt it 110 deg over 3 s about the gripper's approach axis, with the
    mouth ending 8 cm above the mug's rim. The mug stands where the stream lands: its centre
    MUG_BEYOND_MOUTH past the mouth's final position along the pour (the stream leaves the mouth
    with some speed; with the mug under the mouth 4-7 of 40 particles land beyond its rim)."""
    inst = next(i for i in task.spec.object("bottle").instances if i.category == category)
    h = inst.size_cm[0] / 100
    bx, by = task.spec.placement.objects["bottle"].teach.xy
    px = 0.0  # pour above x = 0
    reach = 0.5 * h * math.sin(math.radians(TILT_DEG))
    mug_xy = (px, by - reach - MUG_BEYOND_MOUTH)
    scene = build_scene(task, instances={"bottle": category}, poses={"mug": Pose2D(xy=mug_xy)})
    grip = Gripper(scene)
    m, d = grip.model, grip.data
    bottle_in = state.container_of(scene, "bottle")
    mug_in = state.container_of(scene, "mug")

    def counts():
        pts = state.particle_positions(scene, d, "bottle")
        return (int(state.points_in_container(m, d, bottle_in, pts).sum()),
                int(state.points_in_container(m, d, mug_in, pts).sum()))

    R = tcp_rotation([1, 0, 0], [0, 1, 0])
    grasp = np.array([bx, by, 0.5 * h])
    grip.place(grasp - [0.08, 0, 0], R)
    grip.step(int(round(rest_s / m.opt.timestep)))
    water = [m.body(n).id for n in scene.objects["bottle"].particle_bodies]
    asleep = not d.body_awake[[m.body("bottle").id] + water].any()
    grip.move(pos=grasp, duration=0.6)
    grip.squeeze()
    lift = grasp + [0, 0, 0.15]
    grip.move(pos=lift, duration=1.0)
    grip.move(pos=lift + [0.05, -0.03, 0], duration=0.5)
    grip.move(pos=lift, duration=0.5)
    carried = counts()
    rim = state.frame_position(m, d, "mug/mouth")[2]
    pour_at = np.array([px, by, rim + 0.08 + 0.5 * h * abs(math.cos(math.radians(TILT_DEG)))])
    grip.move(pos=pour_at, duration=0.8)
    upright = counts()
    grip.rotate_about(grip.pose()[0], [1, 0, 0], math.radians(TILT_DEG), 3.0)
    mouth_above_rim = grip.site("bottle/mouth")[2] - rim
    grip.step(int(1.5 / m.opt.timestep))
    return {"n": len(water), "asleep_before": asleep, "carried": carried, "upright": upright,
            "poured": counts(), "mouth_above_rim": mouth_above_rim,
            "bottle_z": d.body("bottle").xpos[2], "mug_moved": np.linalg.norm(d.body("mug").xpos[:2] - mug_xy),
            "warnings": {w.name: d.warning[int(w)].number for w in (mujoco.mjtWarning.mjWARN_BADQACC,
                                                                       mujoco.mjtWarning.mjWARN_CONTACTFULL)}}


def _check_pour(r):
    n = r["n"]
    assert r["carried"] == (n, 0) and r["upright"] == (n, 0)  # the water stays in the carried bottle
    assert r["mouth_above_rim"] == pytest.approx(0.08, abs=0.01)
    in_bottle, in_mug = r["poured"]
    assert in_mug >= 0.9 * n, r
    assert r["bottle_z"] > 0.1  # still held
    assert r["mug_moved"] < 0.01
    assert not any(r["warnings"].values()), r["warnings"]


def test_water_stays_in_bottle_and_pours_into_mug(pour_task):
    _check_pour(_pour(pour_task, "water_bottle"))


def test_resting_water_sleeps_and_the_grasp_wakes_it(pour_task):
    """The workcell's sleeping islands (physics.sleep): the settled bottle and its water leave the
    pipeline, and the gripper's first contact wakes them; the pour is then the same as ever."""
    assert build_scene(pour_task).model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    r = _pour(pour_task, "water_bottle", rest_s=1.5)
    assert r["asleep_before"]
    _check_pour(r)


@pytest.mark.slow
@pytest.mark.parametrize("category", ["big_bottle", "small_bottle"])
def test_other_bottles_pour_into_mug(pour_task, category):
    _check_pour(_pour(pour_task, category))


# --------------------------------------------------------------------------- flaps

def _box_scene(task, category):
    scene = build_scene(task, instances={"box": category})
    return scene, scene.model, scene.make_data()


def _params(scene):
    inst = scene.instances["box"]
    return {k: inst.params.get(k, v) for k, v in KINDS["flap_box"].params.items()}


def _set_flaps(m, d, values_deg: dict[str, float]) -> None:
    for flap, deg in values_deg.items():
        d.qpos[m.jnt_qposadr[m.joint(f"box/{flap}").id]] = math.radians(deg)
    mujoco.mj_forward(m, d)


def _settle_from(task, category, flap, start_deg, seconds=1.5) -> float:
    """Let a flap go from start_deg at rest (long flaps opened out of the way for a short flap)."""
    scene, m, d = _box_scene(task, category)
    preset = {f: OPEN_LIMIT_DEG - 1 for f in ("flap_long_a", "flap_long_b")} if "short" in flap else {}
    _set_flaps(m, d, {**preset, flap: start_deg})
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return state.joint_value(m, d, f"box/{flap}")


@pytest.mark.parametrize("category", ["parcel_box", "small_box"])
def test_flaps_rebound_below_overcentre_and_stay_open_beyond(box_task, category):
    oc = _params(_box_scene(box_task, category)[0])["overcentre_deg"]
    for flap in FLAPS:
        for start in (30.0, 80.0, oc - 8):
            assert abs(_settle_from(box_task, category, flap, start)) < 1.0, (flap, start)
        for start in (oc + 8, 170.0):
            assert _settle_from(box_task, category, flap, start) > OPEN_LIMIT_DEG - 3, (flap, start)


def test_flap_spring_torque_curve(box_task):
    scene, m, d = _box_scene(box_task, "parcel_box")
    p = _params(scene)
    mujoco.mj_forward(m, d)
    for flap in FLAPS:
        j = m.joint(f"box/{flap}")
        torques = []
        for deg in np.arange(0.0, OPEN_LIMIT_DEG, 1.0):
            probe = mujoco.MjData(m)
            probe.qpos[:] = d.qpos
            probe.qpos[j.qposadr[0]] = math.radians(deg)
            mujoco.mj_forward(m, probe)
            torques.append(probe.qfrc_passive[j.dofadr[0]] - probe.qfrc_bias[j.dofadr[0]])
        torques = np.array(torques)
        crossing = np.flatnonzero(np.diff(np.sign(torques)))
        assert len(crossing) == 1, flap
        assert crossing[0] == pytest.approx(p["overcentre_deg"], abs=1.5)
        # stiffness at closed: spring_nm_per_rad (gravity's slope is zero at 0 deg)
        assert (torques[1] - torques[0]) / math.radians(1) == pytest.approx(-p["spring_nm_per_rad"], rel=0.05)
        assert torques[0] < 0 and torques[-1] > 0  # held closed at 0, held against the wall when open
    spring, beta = solve_spring(0.02, math.radians(140), 0.01)
    assert net_torque(np.radians([140.0]), spring, beta, 0.01)[0] == pytest.approx(0, abs=1e-9)


def _flick(task, category, flap, target_deg, seconds=3.0, push=0.002, below=0.015):
    """The closed gripper, pointing down with its jaw along the flap's inward direction, dips its
    fingertips `below` under the flap's free edge in the gap, then follows the edge's arc about the
    hinge up to target_deg with its hinge-side finger face `push` past the edge: friction on the
    edge carries the flap up (a purely horizontal slide at constant height friction-locks: the
    contact force is horizontal and mu = 1 holds the edge down). push must stay below the board's
    thickness (at 5 mm the box-box contact flips to the plate's face). Then it rises away. Returns the
    flap's largest and final angles (deg) and the final angles of the other flaps."""
    scene = build_scene(task, instances={"box": category})
    grip = Gripper(scene, opening=0.0)
    m, d = grip.model, grip.data
    if "short" in flap:
        _set_flaps(m, d, {f: OPEN_LIMIT_DEG - 1 for f in ("flap_long_a", "flap_long_b")})
    body = d.body(f"box/{flap}")
    hinge, Rf = body.xpos.copy(), body.xmat.reshape(3, 3).copy()
    inward, up = Rf[:, 1], Rf[:, 2]
    length = 2 * m.geom(f"box/{flap}_plate").size[1]
    R = tcp_rotation([0, 0, -1], inward)
    half = 0.013  # the closed fingers reach 13 mm either side of the TCP along the jaw

    def tcp_at(theta, clear=0.0):
        edge = hinge + length * (math.cos(theta) * inward + math.sin(theta) * up)
        return edge + (half - push + clear) * inward + np.array([0.0, 0.0, grip.g.tcp_depth_m - below])

    grip.place(tcp_at(0.0, 0.01) + [0, 0, 0.1], R)
    grip.step(100)
    grip.move(pos=tcp_at(0.0, 0.01), duration=0.8)
    grip.move(pos=tcp_at(0.0), duration=0.4)
    peak = [0.0]

    def watch():
        peak[0] = max(peak[0], state.joint_value(m, d, f"box/{flap}"))

    n = grip._n(seconds)
    for i in range(1, n + 1):
        grip._set(tcp_at(math.radians(target_deg) * (0.5 - 0.5 * math.cos(math.pi * i / n))), R)
        grip.step(1, watch)
    grip.move(pos=grip.pose()[0] + [0, 0, 0.08], duration=0.5)
    grip.step(int(1.5 / m.opt.timestep))
    assert_no_warnings(d)
    others = {f: state.joint_value(m, d, f"box/{f}") for f in FLAPS if f != flap}
    return peak[0], state.joint_value(m, d, f"box/{flap}"), others


def test_gripper_flicks_long_flap_back_and_open(box_task):
    peak, final, others = _flick(box_task, "parcel_box", "flap_long_a", 80.0)
    assert 70.0 < peak < 95.0 and abs(final) < 1.0
    assert all(abs(v) < 1.0 for v in others.values())
    peak, final, others = _flick(box_task, "parcel_box", "flap_long_a", 170.0)
    assert peak > 160.0 and final > OPEN_LIMIT_DEG - 3
    assert all(abs(v) < 1.0 for v in others.values())


@pytest.mark.slow
@pytest.mark.parametrize("flap", FLAPS)
def test_gripper_flicks_every_flap(box_task, flap):
    for category in ("parcel_box", "small_box"):
        peak, final, _ = _flick(box_task, category, flap, 80.0)
        assert 70.0 < peak < 95.0 and abs(final) < 1.0, (category, flap)
        peak, final, _ = _flick(box_task, category, flap, 160.0, push=0.0, below=0.02)
        assert peak > 150.0 and final > OPEN_LIMIT_DEG - 3, (category, flap)

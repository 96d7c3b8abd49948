"""Articulated and container objects (drawer, lidded box, mug, pen, cup, basket): frames and joints
per kinds.py, resting still, and the physical interactions their tasks need, driven by test probes.

Probes: a gripper-like hand (a gravity-compensated free body welded to a mocap target, with two
coupled slide fingers and a squeeze-limited position servo, like the robot's gripper) and plain
box pushers welded the same way. The weld gives the probe real velocities, so its contacts carry
friction (a bare mocap body teleports and its pads would slide without friction).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yoto_pipeline.spec import KINDS, load_task
from yoto_pipeline.spec.models import Pose2D
from yoto_pipeline.world import state
from yoto_pipeline.world.objects import ObjectBuildError, builder_for
from yoto_pipeline.world.objects.base import ObjectContext, ObjectXml
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).parent / "fixtures" / "objects_articulated.yaml"
MINE = ("drawer", "lidded_box", "mug", "pen", "cup", "basket")


@pytest.fixture(scope="module")
def task():
    return load_task(FIXTURE)


@pytest.fixture(scope="module")
def scene(task):
    return build_scene(task)


# --------------------------------------------------------------------------- probe harness

def tcp_rotation(approach, jaw) -> np.ndarray:
    """Columns x = y cross z, y = jaw (made orthogonal), z = approach: the TCP convention."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(jaw, float) - (np.asarray(jaw, float) @ z) * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def _wxyz(R: np.ndarray) -> str:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return f"{w:.9g} {x:.9g} {y:.9g} {z:.9g}"


def _v(p) -> str:
    return " ".join(f"{float(v):.9g}" for v in p)


@dataclasses.dataclass
class Extra:
    bodies: str = ""
    tendons: str = ""
    equalities: str = ""
    actuators: str = ""

    def __add__(self, other: "Extra") -> "Extra":
        return Extra(*(a + b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other))))


def probe_hand(name: str, pos, R, squeeze: float = 30.0) -> Extra:
    """Two 3 mm pads 22 x 40 mm on 8 mm finger links, 0..80 mm opening, TCP at the origin with the
    pads reaching 18 mm past it along the approach (z), the fingertips 20 mm (as the robot's)."""
    q = _wxyz(R)
    out = [f'<body name="{name}/target" mocap="true" pos="{_v(pos)}" quat="{q}"/>',
           f'<body name="{name}" pos="{_v(pos)}" quat="{q}" gravcomp="1"><freejoint name="{name}/free"/>',
           '<inertial pos="0 0 -0.05" mass="1.0" diaginertia="0.004 0.004 0.004"/>',
           f'<geom name="{name}/palm" type="box" pos="0 0 -0.05" size="0.03 0.05 0.01" class="arm"/>']
    for side, s in (("left", 1), ("right", -1)):
        out += [f'<body name="{name}/finger_{side}">',
                f'<joint name="{name}/finger_{side}" type="slide" axis="0 {s} 0" range="0 0.04" damping="5" armature="0.01"/>',
                '<inertial pos="0 0 0" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>',
                f'<geom name="{name}/link_{side}" type="box" pos="0 {s * 0.009} -0.01" size="0.011 0.004 0.03" class="arm"/>',
                f'<geom name="{name}/pad_{side}" type="box" pos="0 {s * 0.0015} -0.002" size="0.011 0.0015 0.02" class="pad"/>',
                '</body>']
    out.append('</body>')
    return Extra(
        "\n".join(out),
        f'<fixed name="{name}/jaw"><joint joint="{name}/finger_left" coef="1"/>'
        f'<joint joint="{name}/finger_right" coef="1"/></fixed>',
        f'<weld body1="{name}/target" body2="{name}" solref="0.01 1"/>'
        f'<joint joint1="{name}/finger_left" joint2="{name}/finger_right" polycoef="0 1 0 0 0" solref="0.005 1"/>',
        f'<position name="{name}/grip" tendon="{name}/jaw" kp="{squeeze / 0.004:.6g}" kv="20" ctrlrange="0 0.08" '
        f'forcerange="{-squeeze} {squeeze}"/>')


def pusher(name: str, pos, half) -> Extra:
    return Extra(f'<body name="{name}/target" mocap="true" pos="{_v(pos)}"/>'
                 f'<body name="{name}" pos="{_v(pos)}" gravcomp="1"><freejoint name="{name}/free"/>'
                 '<inertial pos="0 0 0" mass="1.0" diaginertia="0.002 0.002 0.002"/>'
                 f'<geom name="{name}/geom" type="box" size="{_v(half)}" class="arm"/></body>',
                 equalities=f'<weld body1="{name}/target" body2="{name}" solref="0.01 1"/>')


def particles(name: str, centre, floor_z: float, layers: int = 4) -> tuple[Extra, list[str]]:
    """3 x 3 x layers water spheres (r 5 mm, condim 1) stacked from floor_z above centre."""
    bodies, names = [], []
    for layer in range(layers):
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                p = np.asarray(centre, float) + [0.012 * i, 0.012 * j, floor_z + 0.006 + 0.011 * layer]
                bname = f"{name}/p{len(names)}"
                bodies.append(f'<body name="{bname}" pos="{_v(p)}"><freejoint/><geom type="sphere" size="0.005" '
                              f'mass="0.0005" condim="1" rgba="0.2 0.4 1 1"/></body>')
                names.append(bname)
    return Extra("".join(bodies)), names


def extend(scene, extra: Extra, objects: dict[str, ObjectXml] | None = None):
    xml = scene.xml.replace("</worldbody>", extra.bodies + "\n</worldbody>", 1)
    for tag, add in (("tendon", extra.tendons), ("equality", extra.equalities), ("actuator", extra.actuators)):
        xml = xml.replace(f"</{tag}>", add + f"</{tag}>", 1)
    merged = dict(scene.objects)
    merged.update(objects or {})
    return dataclasses.replace(scene, xml=xml, model=mujoco.MjModel.from_xml_string(xml), objects=merged)


class Path3:
    """Piecewise-linear mocap path through (time, position) waypoints, plus a gripper schedule."""

    def __init__(self, waypoints, grip=None):
        self.t = np.array([w[0] for w in waypoints], float)
        self.p = np.array([w[1] for w in waypoints], float)
        self.grip = grip or []

    def __call__(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.t, self.p[:, k]) for k in range(3)])

    def opening(self, t: float) -> float:
        g = np.array(self.grip, float)
        return float(np.interp(t, g[:, 0], g[:, 1]))


def drive(scene, data, seconds: float, paths: dict[str, Path3]) -> None:
    m = scene.model
    mocap = {n: m.body(f"{n}/target").mocapid[0] for n in paths}
    grips = {n: m.actuator(f"{n}/grip").id for n, p in paths.items() if p.grip}
    for _ in range(int(round(seconds / m.opt.timestep))):
        for n, path in paths.items():
            data.mocap_pos[mocap[n]] = path(data.time)
            if n in grips:
                data.ctrl[grips[n]] = path.opening(data.time)
        mujoco.mj_step(m, data)


def grasp_and_move(start, at, offset, approach_s=0.5, close_s=0.6, move_s=1.5, open_after=None) -> Path3:
    """Approach `at` from `start`, close the jaws, then move by `offset`."""
    t1, t2, t3 = approach_s, approach_s + close_s, approach_s + close_s + move_s
    at = np.asarray(at, float)
    grip = [(0, 0.08), (t1, 0.08), (t2, 0.0)]
    if open_after is not None:
        grip += [(open_after, 0.0), (open_after + 0.3, 0.08)]
    return Path3([(0, start), (t1, at), (t2, at), (t3, at + offset)], grip)


# --------------------------------------------------------------------------- frames and joints

def test_every_kind_provides_its_frames_and_joints(task, scene):
    m = scene.model
    for obj in task.spec.objects:
        info = KINDS[obj.kind]
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, obj.name) >= 0
        for frame in info.frames:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{obj.name}/{frame}") >= 0, (obj.name, frame)
        for joint in info.joints:
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{obj.name}/{joint}") >= 0, (obj.name, joint)
    assert {o.kind for o in task.spec.objects} >= set(MINE)
    # the second drawer instance builds too, with its own travel
    other = build_scene(task, instances={"drawer": "plastic_drawer"})
    assert other.model.jnt_range[other.model.joint("drawer/slide").id][1] == pytest.approx(0.14)


def _local(scene, data, frame, obj):
    T = np.linalg.inv(state.frame_pose(scene.model, data, obj)) @ state.frame_pose(scene.model, data, frame)
    return T


def test_frame_conventions_in_the_body_frame(task):
    yawed = {n: Pose2D(xy=p.teach.xy, yaw_deg=37.0) for n, p in task.spec.placement.objects.items()}
    sc = build_scene(task, poses=yawed)
    d = sc.make_data()
    for obj in ("drawer", "mug", "basket", "lid_box", "cup", "pen"):
        body = state.frame_pose(sc.model, d, obj)
        assert body[:3, 3] == pytest.approx([*yawed[obj].xy, 0.0], abs=1e-9)
        assert np.degrees(np.arctan2(body[1, 0], body[0, 0])) == pytest.approx(37.0)
    # drawer 30 x 25 x 15: handle bar centre 4.2 cm in front of the front face at mid height
    T = _local(sc, d, "drawer/handle", "drawer")
    assert T[:3, 3] == pytest.approx([0.15 + 0.042, 0.0, 0.075], abs=1e-9)
    assert T[:3, :3] == pytest.approx(np.eye(3))
    inner = _local(sc, d, "drawer/inner", "drawer")[:3, 3]
    assert inner[2] == pytest.approx(0.008 + 0.003 + 0.008) and abs(inner[1]) < 1e-12
    # mug 10 x 8: mouth at the rim centre, handle on +x, 4 cm out from the wall
    assert _local(sc, d, "mug/mouth", "mug")[:3, 3] == pytest.approx([0, 0, 0.10])
    h = _local(sc, d, "mug/handle", "mug")[:3, 3]
    assert h[0] == pytest.approx(0.04 + 0.04 - 0.006) and h[1] == pytest.approx(0) and 0.03 < h[2] < 0.07
    assert _local(sc, d, "cup/mouth", "cup")[:3, 3] == pytest.approx([0, 0, 0.10])
    # basket rests mouth down: the rim frame's z points down at first
    rim = _local(sc, d, "basket/rim", "basket")
    assert rim[:3, 3] == pytest.approx([0, 0, 0]) and rim[:3, 2] == pytest.approx([0, 0, -1])
    # lid 3 cm high on a 10 cm box: its centre 1.5 cm under the top
    assert _local(sc, d, "lid_box/lid", "lid_box")[:3, 3] == pytest.approx([0, 0, 0.085], abs=1e-9)


def _ctx(kind, size, mass, **params):
    from yoto_pipeline.spec.models import Instance, SceneObject
    from yoto_pipeline.spec.workcell import PhysicsSpec
    inst = Instance(category="x", size_cm=list(size), mass_kg=mass, params=params)
    return ObjectContext(SceneObject(name="o", kind=kind, instances=[inst]), inst, Pose2D(xy=(0, 0)), PhysicsSpec())


@pytest.mark.parametrize("kind,size,mass,params,needle", [
    ("drawer", (10, 25, 15), 2.0, {}, "too small"),
    ("drawer", (30, 25, 15), 2.0, {"travel_m": 0.5}, "travel_m"),
    ("lidded_box", (20, 15, 10), 0.05, {}, "must exceed lid_mass_kg"),
    ("lidded_box", (20, 15, 10), 0.3, {"lid_height_cm": 0.5}, "no skirt"),
    ("mug", (5, 8), 0.3, {}, "too small"),
    ("basket", (20, 8, 10), 0.1, {}, "wider than the"),
    ("pen", (14, 5), 0.02, {}, "not a pen"),
    ("cup", (10, 8), 0.2, {"wall_m": 0.05}, "wall_m"),
])
def test_builders_reject_shapes_the_gripper_cannot_use(kind, size, mass, params, needle):
    with pytest.raises(ObjectBuildError, match=needle):
        builder_for(kind)(_ctx(kind, size, mass, **params))


# --------------------------------------------------------------------------- physics

def test_objects_rest_still_for_two_seconds(scene):
    m, d = scene.model, scene.make_data()
    watched = ["drawer", "lid_box", "lid_box/lid", "mug", "pen", "cup", "basket"]
    before = {f: state.frame_pose(m, d, f) for f in watched}
    slide = state.joint_value(m, d, "drawer/slide")
    for _ in range(1000):
        mujoco.mj_step(m, d)
    for f in watched:
        T0, T = before[f], state.frame_pose(m, d, f)
        assert np.linalg.norm(T[:3, 3] - T0[:3, 3]) < 1e-3, f
        assert np.degrees(np.arccos(np.clip((np.trace(T0[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1))) < 0.5, f
    assert abs(state.joint_value(m, d, "drawer/slide") - slide) < 1e-4


def _pull_drawer(scene, stabilise: bool, approach=(-1, 0, 0), jaw=(0, 0, 1)):
    """Grasp the handle bar (default: jaws opening vertically, approaching against the drawer's
    +x), pull 14 cm along +x, with the cabinet pressed down at its back or not."""
    d0 = scene.make_data()
    handle = state.frame_position(scene.model, d0, "drawer/handle")
    top = state.frame_position(scene.model, d0, "drawer") + [-0.08, 0, 0.15 + 0.02]
    start = handle - 0.1 * np.asarray(approach, float)
    extra = probe_hand("hand", start, tcp_rotation(approach, jaw))
    press_z = -0.003 if stabilise else 0.05  # 3 mm into the cabinet top, or hovering clear of it
    extra += pusher("press", top + [0, 0, press_z], (0.02, 0.02, 0.02))
    sc = extend(scene, extra)
    d = sc.make_data()
    cab0 = state.object_position(sc.model, d, "drawer")
    pull = grasp_and_move(start, handle, [0.14, 0, 0], open_after=3.0)
    hold = Path3([(0, top + [0, 0, press_z])])
    drive(sc, d, 3.0, {"hand": pull, "press": hold})
    opened = state.joint_value(sc.model, d, "drawer/slide")
    dragged = float(np.linalg.norm(state.object_position(sc.model, d, "drawer") - cab0))
    return sc, d, opened, dragged, pull, hold


def test_drawer_opens_when_the_cabinet_is_stabilised_and_stays_open(scene):
    sc, d, opened, dragged, pull, hold = _pull_drawer(scene, stabilise=True)
    assert opened > 0.12 and dragged < 0.005, (opened, dragged)
    drive(sc, d, 0.4, {"hand": pull, "press": hold})  # the jaws open and the hand lets go
    pull.p[-1] += [0.1, 0, 0]
    pull.t[-1] += 0.5
    drive(sc, d, 1.0, {"hand": pull, "press": hold})
    assert abs(state.joint_value(sc.model, d, "drawer/slide") - opened) < 2e-3


def test_drawer_handle_can_be_pinched_from_above_too(scene):
    # jaws opening along the pull direction: the rear finger fits between the bar and the front
    _, _, opened, dragged, _, _ = _pull_drawer(scene, stabilise=True, approach=(0, 0, -1), jaw=(1, 0, 0))
    assert opened > 0.12 and dragged < 0.005, (opened, dragged)


def test_pulling_an_unheld_drawer_drags_the_cabinet(scene):
    _, _, opened, dragged, _, _ = _pull_drawer(scene, stabilise=False)
    assert dragged > 0.05 and opened < 0.08, (opened, dragged)


def test_drawer_tray_keeps_a_dropped_object_and_carries_it(scene):
    m = scene.model
    d = scene.make_data()
    slide = m.jnt_qposadr[m.joint("drawer/slide").id]
    d.qpos[slide] = 0.14
    mujoco.mj_forward(m, d)
    inner = state.frame_pose(m, d, "drawer/inner")
    # the item 3 cm above the tray floor, 10 cm in front of the floor centre (the open part)
    drop = inner[:3, 3] + inner[:3, 0] * 0.10 + [0, 0, 0.03]
    adr = m.jnt_qposadr[m.joint("item/free").id]
    d.qpos[adr:adr + 3] = drop
    mujoco.mj_forward(m, d)
    for _ in range(500):
        mujoco.mj_step(m, d)
    spec = state.container_of(scene, "drawer")
    item = state.object_position(m, d, "item") + [0, 0, 0.02]  # the item's centre
    assert state.points_in_container(m, d, spec, item)[0]
    assert item[2] - inner[2, 3] < 0.025  # resting on the floor
    # close the drawer at about 0.1 m/s (a servo force on the drawer body) with the cabinet pinned
    before = state.object_position(m, d, "item") - state.frame_position(m, d, "drawer/inner")
    tray = m.body("drawer/drawer").id
    cab_adr = m.jnt_qposadr[m.joint("drawer/free").id]
    cab_dof = m.jnt_dofadr[m.joint("drawer/free").id]
    pinned = d.qpos[cab_adr:cab_adr + 7].copy()
    dof = m.jnt_dofadr[m.joint("drawer/slide").id]
    t0 = d.time
    for _ in range(1000):
        q_ref = max(0.0, 0.14 - 0.1 * (d.time - t0))
        force = 1000.0 * (q_ref - d.qpos[slide]) - 40.0 * d.qvel[dof]
        d.xfrc_applied[tray, :3] = state.frame_pose(m, d, "drawer")[:3, 0] * force
        mujoco.mj_step(m, d)
        d.qpos[cab_adr:cab_adr + 7] = pinned
        d.qvel[cab_dof:cab_dof + 6] = 0
    assert state.joint_value(m, d, "drawer/slide") < 0.01
    after = state.object_position(m, d, "item") - state.frame_position(m, d, "drawer/inner")
    assert np.linalg.norm(after - before) < 0.02
    assert state.points_in_container(m, d, spec, state.object_position(m, d, "item") + [0, 0, 0.02])[0]


def test_lid_lifts_off_from_two_sides_and_the_box_stays(scene):
    d0 = scene.make_data()
    lid = state.frame_position(scene.model, d0, "lid_box/lid")
    side = state.frame_pose(scene.model, d0, "lid_box")[:3, 1]  # the box's y axis
    half_w, lid_h = 0.075, 0.03
    extra, paths = Extra(), {}
    for name, s in (("left", 1), ("right", -1)):
        # lower middle part of each long side; press 2 mm into the skirt, lift 7 cm, move aside
        contact = lid + s * side * (half_w + 0.01 - 0.002) + [0, 0, -lid_h / 2 + 0.01]
        start = contact + s * side * 0.03
        extra += pusher(name, start, (0.02, 0.01, 0.01))
        paths[name] = Path3([(0, start), (0.5, contact), (0.7, contact), (1.7, contact + [0, 0, 0.07]),
                             (2.7, contact + [0.12, 0, 0.07])])
    sc = extend(scene, extra)
    d = sc.make_data()
    body0 = state.object_position(sc.model, d, "lid_box")
    drive(sc, d, 3.0, paths)
    lid_now = state.frame_position(sc.model, d, "lid_box/lid")
    assert lid_now[2] - lid[2] > 0.06
    assert lid_now[0] - lid[0] > 0.1
    assert np.linalg.norm(state.object_position(sc.model, d, "lid_box") - body0) < 0.003


def test_basket_flips_mouth_up_when_tipped_over_an_edge(task, scene):
    d0 = scene.make_data()
    c = state.frame_position(scene.model, d0, "basket")
    W, H = 0.15, 0.10  # yaw 90: the basket's width runs along world x
    y = c[1]

    def arc(pivot_x, r, deg):
        a = np.radians(deg)
        return np.array([pivot_x + r[0] * np.cos(a) + r[1] * np.sin(a), y, -r[0] * np.sin(a) + r[1] * np.cos(a)])

    # push the near wall just under its top edge along an arc about the far bottom edge
    pivot, r = c[0] + W / 2, (-W - 0.012, H - 0.015)
    way = [(0.0, arc(pivot, (r[0] - 0.02, r[1]), 0)), (0.5, arc(pivot, r, 0))]
    way += [(0.5 + 1.5 * k / 6, arc(pivot, r, 65 * k / 6)) for k in range(1, 7)]
    end = way[-1][1]
    way += [(2.5, end + [-0.05, 0, 0.05]), (3.5, end + [-0.05, 0, 0.05])]
    extra = pusher("push", way[0][1], (0.01, 0.03, 0.01))
    sc = extend(scene, extra)
    d = sc.make_data()
    drive(sc, d, 3.5, {"push": Path3(way)})
    rim = state.frame_pose(sc.model, d, "basket/rim")
    assert rim[2, 2] > np.cos(np.radians(15)), rim[:3, 2]  # the mouth faces up
    assert abs(rim[2, 3] - 0.10) < 0.01  # resting on its floor: the mouth 10 cm up


def test_mug_lifted_by_its_handle_keeps_its_water(task):
    # handle turned to -x, away from the other objects; the hand comes from -x, jaws horizontal
    sc0 = build_scene(task, poses={"mug": Pose2D(xy=(-0.25, -0.05), yaw_deg=180)})
    d0 = sc0.make_data()
    handle = state.frame_position(sc0.model, d0, "mug/handle")
    mug0 = state.frame_position(sc0.model, d0, "mug")
    water, names = particles("water", mug0, 0.006)
    extra = probe_hand("hand", handle + [-0.1, 0, 0], tcp_rotation((1, 0, 0), (0, 1, 0))) + water
    sc = extend(sc0, extra, {"water": ObjectXml("", particle_bodies=names)})
    d = sc.make_data()
    spec = state.container_of(sc, "mug")
    drive(sc, d, 3.0, {"hand": grasp_and_move(handle + [-0.1, 0, 0], handle, [0, 0, 0.06])})
    mug = state.frame_pose(sc.model, d, "mug")
    assert mug[2, 3] - mug0[2] > 0.05
    assert np.degrees(np.arccos(mug[2, 2])) < 10
    inside = state.points_in_container(sc.model, d, spec, state.particle_positions(sc, d, "water"))
    assert inside.all(), f"{inside.sum()}/{len(inside)} particles inside"


def test_pen_is_picked_from_the_table_and_stays_in_the_cup(scene):
    d0 = scene.make_data()
    pen = state.frame_pose(scene.model, d0, "pen")
    # from above, jaws across the pen; the fingertips stop 1 mm over the table
    at = pen[:3, 3] + [0, 0, 0.021]
    extra = probe_hand("hand", at + [0, 0, 0.1], tcp_rotation((0, 0, -1), pen[:3, 1]))
    sc = extend(scene, extra)
    d = sc.make_data()
    drive(sc, d, 2.6, {"hand": grasp_and_move(at + [0, 0, 0.1], at, [0, 0, 0.08])})
    assert state.frame_position(sc.model, d, "pen")[2] > 0.07
    # a pen dropped upright into the cup stays inside it
    m, d = scene.model, scene.make_data()
    cup = state.frame_position(m, d, "cup")
    adr = m.jnt_qposadr[m.joint("pen/free").id]
    d.qpos[adr:adr + 3] = cup + [0.01, 0, 0.006 + 0.075]  # the pen's middle: its lower end 5 mm up
    d.qpos[adr + 3:adr + 7] = Rotation.from_euler("y", -80, degrees=True).as_quat()[[3, 0, 1, 2]]
    mujoco.mj_forward(m, d)
    for _ in range(750):
        mujoco.mj_step(m, d)
    tip_mid = state.frame_pose(m, d, "pen")
    centre = tip_mid[:3, 3] + tip_mid[:3, 2] * 0.006  # the pen's axis point under its body frame
    assert state.points_in_container(m, d, state.container_of(scene, "cup"), centre)[0]
    assert abs(tip_mid[2, 0]) > np.cos(np.radians(45))  # leaning on the rim at most, not lying

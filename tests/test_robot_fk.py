"""One robot description, two models: MuJoCo and pinocchio agree on every link frame and the TCP;
the home poses keep the arms low beside their table edges, out of the camera's view of the centre."""
from __future__ import annotations

import itertools
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from yoto_pipeline.spec import load_task
from yoto_pipeline.world.camera import camera_positions
from yoto_pipeline.world.robot import ARMS, build_pinocchio_arm, tcp_in_flange
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).parent / "fixtures" / "pick_box.yaml"


@pytest.fixture(scope="module")
def task():
    return load_task(FIXTURE)


@pytest.fixture(scope="module")
def scene(task):
    return build_scene(task)


def _mj_pose(data, kind: str, name: str) -> np.ndarray:
    obj = data.site(name) if kind == "site" else data.body(name)
    T = np.eye(4)
    T[:3, :3] = np.asarray(obj.xmat).reshape(3, 3)
    T[:3, 3] = obj.xpos
    return T


@pytest.mark.parametrize("arm", ARMS)
def test_mujoco_and_pinocchio_agree_on_every_frame(task, scene, arm):
    cell = task.workcell
    model = build_pinocchio_arm(cell.robot, cell.arms[arm])
    pdata = model.createData()
    m, d = scene.model, scene.make_data()
    rng = np.random.default_rng(20240 + ARMS.index(arm))
    frames = [(f"{j.name}_link", "body", f"{arm}/{j.name}_link") for j in cell.robot.joints]
    frames += [("tcp", "site", f"{arm}/tcp")]
    worst = 0.0
    for _ in range(100):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        d.qpos[scene.arm_qpos_adr[arm]] = q
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(model, pdata, q)
        for pin_name, kind, mj_name in frames:
            T_pin = pdata.oMf[model.getFrameId(pin_name)].homogeneous
            T_mj = _mj_pose(d, kind, mj_name)
            worst = max(worst, float(np.abs(T_pin - T_mj).max()))
    assert worst < 1e-6, f"largest FK disagreement {worst:.3g} (position m / rotation entry)"


def test_joint_limits_and_tcp_offset_are_the_same_in_both_models(task, scene):
    cell = task.workcell
    m = scene.model
    for arm in ARMS:
        model = build_pinocchio_arm(cell.robot, cell.arms[arm])
        for i, j in enumerate(cell.robot.joints):
            lo, hi = m.jnt_range[m.joint(f"{arm}/{j.name}").id]
            assert np.isclose(lo, model.lowerPositionLimit[i]) and np.isclose(hi, model.upperPositionLimit[i])
    # TCP between the pads, tcp_depth_m back from the fingertips, on the flange's z axis
    g = cell.robot.gripper
    assert np.allclose(tcp_in_flange(cell.robot)[:3, 3], [0, 0, g.body_length_m + g.finger_length_m - g.tcp_depth_m])


def test_kinematic_table_reach_matches_the_aubo_i5(task):
    """The cited table: 0.408 + 0.376 m arm links, reach from the shoulder to the flange ~886.5 mm."""
    cell = task.workcell
    model = build_pinocchio_arm(cell.robot, cell.arms["L"])
    data = model.createData()
    q = np.zeros(6)  # stretched out
    pin.framesForwardKinematics(model, data, q)
    shoulder = data.oMf[model.getFrameId("upper_arm_link")].translation
    flange = data.oMf[model.getFrameId("flange")].translation
    assert np.linalg.norm(flange - shoulder) == pytest.approx(0.8865, abs=0.02)


# ------------------------------------------------------------------------------------ home poses

def _arm_geoms(m, arm: str, include_base: bool = False) -> list[int]:
    out = []
    for g in range(m.ngeom):
        body = m.body(m.geom_bodyid[g]).name
        if body.startswith(f"{arm}/") and (include_base or body != f"{arm}/base"):
            out.append(g)
    return out


def _geom_corners(m, d, g) -> np.ndarray:
    c, h = m.geom_aabb[g][:3], m.geom_aabb[g][3:]
    local = np.array([c + h * np.array(s) for s in itertools.product([-1, 1], repeat=3)])
    return d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T


def test_home_gripper_points_down_and_arm_stays_low_beside_its_edge(scene):
    m, d = scene.model, scene.make_data()
    for arm in ARMS:
        R = d.site(f"{arm}/tcp").xmat.reshape(3, 3)
        angle = np.degrees(np.arccos(np.clip(R[:, 2] @ [0, 0, -1], -1, 1)))
        assert angle < 0.5, f"{arm}: home approach axis {angle:.2f} deg from straight down"
        corners = np.vstack([_geom_corners(m, d, g) for g in _arm_geoms(m, arm)])
        side = 1 if arm == "L" else -1
        assert (side * corners[:, 1]).min() > 0.4, f"{arm}: a link reaches toward the table centre at home"
        assert corners[:, 2].max() < 0.5, f"{arm}: home is not low (top {corners[:, 2].max():.3f} m)"
        assert d.site(f"{arm}/tcp").xpos[2] > 0.1


def test_home_has_clearance_from_table_self_and_other_arm(scene):
    import copy
    m = copy.deepcopy(scene.model)
    arm_geoms = _arm_geoms(m, "L", True) + _arm_geoms(m, "R", True)
    m.geom_margin[arm_geoms] = 0.015
    d = mujoco.MjData(m)
    d.qpos[:] = scene.make_data().qpos
    mujoco.mj_forward(m, d)
    bad = [(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact[:d.ncon]
           if c.geom1 in arm_geoms or c.geom2 in arm_geoms]
    # the bases stand on the table by design
    bad = [p for p in bad if not ("table" in p and any(n.endswith("base_g0") for n in p))]
    assert not bad, f"home is closer than 15 mm: {bad}"


def test_home_does_not_occlude_the_table_centre_from_the_camera(task, scene):
    m, d = scene.model, scene.make_data()
    arm_bodies = {b for b in range(m.nbody) if m.body(b).name[:2] in ("L/", "R/")}
    geomid = np.zeros(1, np.int32)
    blocked, total = 0, 0
    for cam in camera_positions(task.workcell.camera).values():
        for x, y, z in itertools.product(np.linspace(-0.25, 0.3, 12), np.linspace(-0.3, 0.3, 13), (0.005, 0.15, 0.3)):
            vec = np.array([x, y, z]) - cam
            dist = mujoco.mj_ray(m, d, cam, vec / np.linalg.norm(vec), None, 1, -1, geomid)
            total += 1
            if 0 <= dist < np.linalg.norm(vec) - 1e-6 and m.geom_bodyid[geomid[0]] in arm_bodies:
                blocked += 1
    assert blocked == 0, f"{blocked}/{total} camera rays to the table region hit an arm at home"

"""One robot description -> the MuJoCo arm (MJCF) and the pinocchio arm model.

Both are generated from the same RobotSpec (the workcell file's `robot` section) and the arm's
mount, so the two kinematic chains agree by construction; tests/test_robot_fk.py measures it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..spec.workcell import ArmMount, GeomSpec, RobotSpec

ARMS = ("L", "R")


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a rotation matrix."""
    return Rotation.from_euler("xyz", rpy).as_matrix()


def mj_quat(matrix: np.ndarray) -> str:
    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return f"{w:.12g} {x:.12g} {y:.12g} {z:.12g}"


def _vec(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def mount_transform(mount: ArmMount) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", mount.base_yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = mount.base_xyz
    return T


def tcp_in_flange(robot: RobotSpec) -> np.ndarray:
    """TCP pose in the wrist-3 (flange) frame: gripper mount, then along z to between the pads."""
    g = robot.gripper
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(robot.flange_rpy) @ rpy_matrix(g.mount_rpy)
    offset = np.array(robot.flange_xyz) + rpy_matrix(robot.flange_rpy) @ np.array(g.mount_xyz)
    depth = g.body_length_m + g.finger_length_m - g.tcp_depth_m
    T[:3, 3] = offset + T[:3, :3] @ np.array([0.0, 0.0, depth])
    return T


@dataclass
class ArmXml:
    """MJCF fragments of one arm, to be spliced into the scene document."""
    body: str
    actuators: str
    tendons: str
    equalities: str
    excludes: str
    joint_names: list[str] = field(default_factory=list)
    body_names: list[str] = field(default_factory=list)


def _geom_xml(g: GeomSpec, name: str, extra: str = "") -> str:
    size = _vec(g.size)
    place = f'fromto="{_vec(g.fromto)}"' if g.fromto is not None else f'pos="{_vec(g.pos or (0, 0, 0))}"'
    return (f'<geom name="{name}" type="{g.type}" {place} size="{size}" rgba="{_vec(g.rgba)}" '
            f'class="arm" {extra}/>')


def _skeleton_geom(link_index: int, child_offset, radius: float) -> GeomSpec:
    """Capsule from a link's origin to its child's origin: the link outline when none is given."""
    end = np.asarray(child_offset, float)
    if np.linalg.norm(end) < 1e-6:
        return GeomSpec(type="sphere", pos=(0, 0, 0), size=[radius])
    return GeomSpec(type="capsule", fromto=(0, 0, 0, *end.tolist()), size=[radius])


LINK_RADII = (0.065, 0.055, 0.045, 0.04, 0.04, 0.04)


def arm_mjcf(robot: RobotSpec, arm: str, mount: ArmMount) -> ArmXml:
    """The arm as nested MJCF bodies under a base body placed by its mount, with its gripper."""
    p = f"{arm}/"
    T = mount_transform(mount)
    lines = [f'<body name="{p}base" pos="{_vec(T[:3, 3])}" quat="{mj_quat(T[:3, :3])}">']
    for i, g in enumerate(robot.base_geoms):
        lines.append(_geom_xml(g, f"{p}base_g{i}"))
    bodies = [f"{p}base"]
    joints = []
    depth = 1
    for i, j in enumerate(robot.joints):
        child = robot.joints[i + 1].origin_xyz if i + 1 < len(robot.joints) else robot.flange_xyz
        lo, hi = np.radians(j.limit_deg)
        body = f"{p}{j.name}_link"
        # gravcomp: the arm's controller compensates the links' weight, as an industrial arm's does;
        # actuatorgravcomp routes that torque through the joint's motor.
        lines.append(f'<body name="{body}" pos="{_vec(j.origin_xyz)}" quat="{mj_quat(rpy_matrix(j.origin_rpy))}" '
                     f'gravcomp="1">')
        lines.append(f'<joint name="{p}{j.name}" type="hinge" axis="0 0 1" range="{lo:.12g} {hi:.12g}" '
                     f'armature="{j.armature}" damping="{j.damping}" limited="true" actuatorgravcomp="true"/>')
        lines.append(f'<inertial pos="{_vec(j.link.com)}" mass="{j.link.mass_kg}" diaginertia="{_vec(j.link.diag_inertia)}"/>')
        geoms = j.geoms or [_skeleton_geom(i, child, LINK_RADII[i])]
        for k, g in enumerate(geoms):
            lines.append(_geom_xml(g, f"{p}{j.name}_g{k}"))
        bodies.append(body)
        joints.append(f"{p}{j.name}")
        depth += 1
    lines.append(_gripper_xml(robot, p, bodies))
    lines.append("</body>" * depth)

    actuators = []
    for j in robot.joints:
        lo, hi = np.radians(j.limit_deg)
        actuators.append(
            f'<position name="{p}{j.name}" joint="{p}{j.name}" kp="{robot.position_kp}" kv="{robot.position_kv}" '
            f'ctrlrange="{lo:.12g} {hi:.12g}" forcerange="{-j.effort_nm} {j.effort_nm}"/>')
    g = robot.gripper
    # One position servo on the tendon q_left + q_right: when the jaws stall on an object the
    # servo error turns into squeeze, bounded by forcerange.
    actuators.append(
        f'<position name="{p}gripper" tendon="{p}jaw" kp="{g.squeeze_force_n / 0.004:.6g}" kv="20" '
        f'ctrlrange="0 {g.max_opening_m}" forcerange="{-g.squeeze_force_n} {g.squeeze_force_n}"/>')
    tendons = (f'<fixed name="{p}jaw"><joint joint="{p}finger_left" coef="1"/>'
               f'<joint joint="{p}finger_right" coef="1"/></fixed>')
    equalities = (f'<joint name="{p}finger_couple" joint1="{p}finger_left" joint2="{p}finger_right" '
                  f'polycoef="0 1 0 0 0" solref="0.005 1"/>')
    # The capsule skeleton overlaps at the joints of non-adjacent links; self-collision of one arm
    # is not what we check (arm-arm and arm-scene are), so exclude close pairs along the chain.
    all_bodies = bodies + [f"{p}gripper", f"{p}finger_left_body", f"{p}finger_right_body"]
    chain_index = {b: min(i, len(bodies)) for i, b in enumerate(all_bodies)}
    excludes = []
    for a in range(len(all_bodies)):
        for b in range(a + 1, len(all_bodies)):
            ba, bb = all_bodies[a], all_bodies[b]
            if abs(chain_index[ba] - chain_index[bb]) <= 3:
                excludes.append(f'<exclude body1="{ba}" body2="{bb}"/>')
    return ArmXml("\n".join(lines), "\n".join(actuators), tendons, equalities, "\n".join(excludes),
                  joints, all_bodies)


def _gripper_xml(robot: RobotSpec, p: str, bodies: list[str]) -> str:
    g = robot.gripper
    half = g.max_opening_m / 2
    R_mount = rpy_matrix(robot.flange_rpy) @ rpy_matrix(g.mount_rpy)
    pos = np.array(robot.flange_xyz) + rpy_matrix(robot.flange_rpy) @ np.array(g.mount_xyz)
    L, fl, fw, ft = g.body_length_m, g.finger_length_m, g.finger_width_m, g.finger_thickness_m
    tcp_z = L + fl - g.tcp_depth_m
    out = [f'<body name="{p}gripper" pos="{_vec(pos)}" quat="{mj_quat(R_mount)}" gravcomp="1">',
           f'<inertial pos="0 0 {L / 2}" mass="{g.mass_kg}" diaginertia="0.001 0.001 0.0006"/>',
           # housing 94 mm along the jaw axis (DH PGI-140-80 class); the open fingers stand 6 mm out
           f'<geom name="{p}gripper_body" type="box" pos="0 0 {L / 2}" size="0.03 {half + 0.007} {L / 2}" '
           f'rgba="0.2 0.2 0.22 1" class="arm"/>',
           f'<site name="{p}tcp" pos="0 0 {tcp_z}" size="0.006" rgba="1 0.2 0.2 1"/>']
    for side, sign in (("left", 1), ("right", -1)):
        # finger joint q in [0, half]: 0 closed (pads touching at y=0), half fully open
        out += [
            f'<body name="{p}finger_{side}_body" pos="0 0 {L}" gravcomp="1">',
            f'<joint name="{p}finger_{side}" type="slide" axis="0 {sign} 0" range="0 {half}" '
            f'armature="0.01" damping="5"/>',
            f'<inertial pos="0 {sign * ft / 2} {fl / 2}" mass="{g.finger_mass_kg}" diaginertia="2e-5 2e-5 1e-5"/>',
            f'<geom name="{p}finger_{side}_link" type="box" pos="0 {sign * (ft / 2 + 0.003)} {fl / 2}" '
            f'size="{fw / 2} {ft / 2 - 0.002} {fl / 2}" rgba="0.35 0.35 0.38 1" class="arm"/>',
            f'<geom name="{p}pad_{side}" type="box" pos="0 {sign * 0.0015} {fl - 0.022}" '
            f'size="{fw / 2} 0.0015 0.02" rgba="0.1 0.1 0.1 1" class="pad"/>',
            "</body>",
        ]
    out.append("</body>")
    return "\n".join(out)


def build_pinocchio_arm(robot: RobotSpec, mount: ArmMount) -> pin.Model:
    """Pinocchio model of one arm in world coordinates (the mount is the first joint's parent);
    frames 'tcp' and 'flange' are operational frames."""
    model = pin.Model()
    model.name = robot.name
    parent = 0
    Tm = mount_transform(mount)
    prefix = pin.SE3(Tm[:3, :3], Tm[:3, 3])
    for j in robot.joints:
        placement = pin.SE3(rpy_matrix(j.origin_rpy), np.array(j.origin_xyz, float))
        if prefix is not None:
            placement = prefix * placement
            prefix = None
        lo, hi = np.radians(j.limit_deg)
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, j.name,
                             np.array([j.effort_nm]), np.array([np.radians(j.max_velocity_deg_s)]),
                             np.array([lo]), np.array([hi]))
        inertia = pin.Inertia(j.link.mass_kg, np.array(j.link.com, float), np.diag(j.link.diag_inertia))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame(f"{j.name}_link", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        parent = jid
    flange = np.eye(4)
    flange[:3, :3] = rpy_matrix(robot.flange_rpy)
    flange[:3, 3] = robot.flange_xyz
    model.addFrame(pin.Frame("flange", parent, 0, pin.SE3(flange[:3, :3], flange[:3, 3]), pin.FrameType.OP_FRAME))
    tcp = tcp_in_flange(robot)
    model.addFrame(pin.Frame("tcp", parent, 0, pin.SE3(tcp[:3, :3], tcp[:3, 3]), pin.FrameType.OP_FRAME))
    return model

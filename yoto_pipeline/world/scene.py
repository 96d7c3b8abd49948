"""Assemble the MuJoCo workcell of one task: table, two arms with grippers, binocular camera and
the task's objects at given placements and instances."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from ..spec.loader import LoadedTask
from ..spec.models import Instance, Pose2D
from .camera import camera_mjcf
from .objects import ObjectContext, ObjectXml, builder_for
from .objects.surface import apply_surface
from .robot import ARMS, arm_mjcf


class SceneBuildError(ValueError):
    pass


@dataclass
class Scene:
    """A compiled workcell: the model plus what is needed to address arms and objects by name."""
    task: LoadedTask
    xml: str
    model: mujoco.MjModel
    instances: dict[str, Instance]
    poses: dict[str, Pose2D]
    objects: dict[str, ObjectXml]
    arm_joints: dict[str, list[str]]

    @cached_property
    def arm_qpos_adr(self) -> dict[str, np.ndarray]:
        return {a: np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in names])
                for a, names in self.arm_joints.items()}

    @cached_property
    def arm_dof_adr(self) -> dict[str, np.ndarray]:
        return {a: np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in names])
                for a, names in self.arm_joints.items()}

    @cached_property
    def arm_actuators(self) -> dict[str, np.ndarray]:
        return {a: np.array([self.model.actuator(n).id for n in names]) for a, names in self.arm_joints.items()}

    @cached_property
    def gripper_actuator(self) -> dict[str, int]:
        return {a: self.model.actuator(f"{a}/gripper").id for a in ARMS}

    @property
    def home_q(self) -> dict[str, np.ndarray]:
        return {a: np.radians(self.task.workcell.arms[a].home_deg) for a in ARMS}

    def make_data(self) -> mujoco.MjData:
        """Fresh state: arms at home with the servos holding there, grippers open, objects placed."""
        data = mujoco.MjData(self.model)
        self.reset(data)
        return data

    def reset(self, data: mujoco.MjData) -> None:
        mujoco.mj_resetData(self.model, data)
        opening = self.task.workcell.robot.gripper.max_opening_m
        for arm in ARMS:
            data.qpos[self.arm_qpos_adr[arm]] = self.home_q[arm]
            data.ctrl[self.arm_actuators[arm]] = self.home_q[arm]
            for side in ("left", "right"):
                data.qpos[self.model.jnt_qposadr[self.model.joint(f"{arm}/finger_{side}").id]] = opening / 2
            data.ctrl[self.gripper_actuator[arm]] = opening
        mujoco.mj_forward(self.model, data)


def _physics_xml(task: LoadedTask) -> str:
    ph = task.workcell.physics
    sleep = "enable" if ph.sleep else "disable"
    return (f'<option timestep="{ph.timestep_s}" integrator="{ph.integrator}" cone="{ph.cone}" '
            f'impratio="{ph.impratio}" solver="{ph.solver}" iterations="{ph.iterations}" noslip_iterations="0" '
            f'sleep_tolerance="{ph.sleep_tolerance}"><flag multiccd="enable" sleep="{sleep}"/></option>')


def _defaults_xml(task: LoadedTask) -> str:
    ph = task.workcell.physics
    fr = " ".join(str(v) for v in ph.contact_friction)
    solref = " ".join(str(v) for v in ph.contact_solref)
    solimp = " ".join(str(v) for v in ph.contact_solimp)
    return f"""
<default>
  <default class="arm"><geom contype="1" conaffinity="1" condim="3" friction="0.6 0.01 0.001" density="0"/></default>
  <default class="pad"><geom contype="1" conaffinity="1" condim="4" friction="{fr}" solref="{solref}"
      solimp="{solimp}" priority="1" density="0"/></default>
  <default class="object"><geom contype="1" conaffinity="1" condim="4" friction="{fr}" solref="{solref}"
      solimp="{solimp}"/></default>
  <default class="visual"><geom contype="0" conaffinity="0" group="2" density="0"/></default>
</default>"""


def build_scene(task: LoadedTask, instances: dict[str, str] | None = None,
                poses: dict[str, Pose2D] | None = None) -> Scene:
    """The task's workcell with each object as the named instance category (default: the teaching
    instance) at the given pose (default: its teaching placement)."""
    spec, cell = task.spec, task.workcell
    chosen: dict[str, Instance] = {}
    placed: dict[str, Pose2D] = {}
    for obj in spec.objects:
        category = (instances or {}).get(obj.name) or obj.teaching_instance or obj.instances[0].category
        match = [i for i in obj.instances if i.category == category]
        if not match:
            raise SceneBuildError(f"{task.path}: object {obj.name!r} has no instance {category!r}; "
                                  f"expected one of {[i.category for i in obj.instances]}")
        chosen[obj.name] = match[0]
        placed[obj.name] = (poses or {}).get(obj.name) or spec.placement.objects[obj.name].teach

    arms = {a: arm_mjcf(cell.robot, a, cell.arms[a]) for a in ARMS}
    objects = {o.name: apply_surface(o.name, chosen[o.name].surface,
                                     builder_for(o.kind)(ObjectContext(o, chosen[o.name], placed[o.name], cell.physics)))
               for o in spec.objects}
    tx, ty = cell.table.size_m
    th = cell.table.thickness_m
    parts = objects.values()
    xml = f"""<mujoco model="{spec.name}">
<compiler angle="radian" autolimits="true"/>
{_physics_xml(task)}
<size memory="64M"/>
<visual><global offwidth="{cell.camera.width}" offheight="{cell.camera.height}"/>
  <quality shadowsize="0"/><map znear="0.01" zfar="20"/></visual>
{_defaults_xml(task)}
<asset>
  <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.32 0.34 0.36" rgb2="0.28 0.3 0.32" width="256" height="256"/>
  <material name="floor_mat" texture="floor_tex" texrepeat="6 6"/>
  {''.join(p.assets for p in parts)}
</asset>
<worldbody>
  <light name="key" pos="-0.6 0.3 1.8" dir="0.35 -0.15 -1" diffuse="0.75 0.75 0.75" castshadow="false"/>
  <light name="fill" pos="0.8 -0.5 1.6" dir="-0.4 0.3 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>
  <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor_mat" class="visual"/>
  <geom name="table" type="box" pos="0 0 {-th / 2}" size="{tx / 2} {ty / 2} {th / 2}"
        rgba="{' '.join(str(c) for c in cell.table.rgba)}" friction="{cell.table.friction} 0.01 0.001" condim="4"/>
  <geom name="table_leg" type="box" pos="0 0 {-(0.75 + th) / 2}" size="{tx / 2 - 0.05} {ty / 2 - 0.05} {(0.75 - th) / 2}"
        rgba="0.3 0.26 0.22 1" class="visual"/>
  {camera_mjcf(cell.camera)}
  {arms['L'].body}
  {arms['R'].body}
  {''.join(p.body for p in parts)}
</worldbody>
<tendon>{arms['L'].tendons}{arms['R'].tendons}{''.join(p.tendons for p in parts)}</tendon>
<equality>{arms['L'].equalities}{arms['R'].equalities}{''.join(p.equalities for p in parts)}</equality>
<contact>{arms['L'].excludes}{arms['R'].excludes}{''.join(p.excludes for p in parts)}</contact>
<actuator>{arms['L'].actuators}{arms['R'].actuators}{''.join(p.actuators for p in parts)}</actuator>
{('<sensor>' + ''.join(p.sensors for p in parts) + '</sensor>') if any(p.sensors for p in parts) else ''}
</mujoco>"""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise SceneBuildError(f"{task.path}: the generated workcell does not compile: {exc}") from exc
    return Scene(task=task, xml=xml, model=model, instances=chosen, poses=placed, objects=dict(objects),
                 arm_joints={a: arms[a].joint_names for a in ARMS})

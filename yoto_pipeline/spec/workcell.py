"""Pydantic models of the shared workcell file: the robot description, the two arms' mounting,
the table, the binocular camera and the physics settings.

The robot section is the ONE kinematic description from which both the MuJoCo model and the
pinocchio model are generated (yoto_pipeline.world.robot).
"""
from __future__ import annotations

from typing import Literal

from pydantic import Field, PositiveFloat, PositiveInt, model_validator

from .models import Strict, Vec3


class GeomSpec(Strict):
    """Collision/visual primitive attached to a link, in the link's frame (m)."""
    type: Literal["capsule", "cylinder", "box", "sphere"]
    fromto: tuple[float, float, float, float, float, float] | None = None
    pos: Vec3 | None = None
    size: list[PositiveFloat] = Field(min_length=1, max_length=3)
    rgba: tuple[float, float, float, float] = (0.75, 0.75, 0.78, 1.0)

    @model_validator(mode="after")
    def _placement(self) -> "GeomSpec":
        if self.type == "capsule" and self.fromto is None:
            raise ValueError("a capsule needs fromto")
        return self


class InertialSpec(Strict):
    mass_kg: PositiveFloat
    com: Vec3 = (0.0, 0.0, 0.0)
    diag_inertia: Vec3 = (0.01, 0.01, 0.01)


class JointSpec(Strict):
    """A revolute joint about its local z after the fixed transform origin_xyz / origin_rpy (URDF style)."""
    name: str
    origin_xyz: Vec3
    origin_rpy: Vec3 = Field(description="fixed rotation, radians, URDF roll-pitch-yaw")
    limit_deg: tuple[float, float]
    max_velocity_deg_s: PositiveFloat
    max_acceleration_deg_s2: PositiveFloat
    max_jerk_deg_s3: PositiveFloat
    effort_nm: PositiveFloat
    armature: float = 0.1
    damping: float = 1.0
    link: InertialSpec
    geoms: list[GeomSpec] = Field(default_factory=list)


class GripperSpec(Strict):
    """Parallel-jaw gripper (DH-Robotics PGI style): two coupled fingers, one position actuator."""
    mount_xyz: Vec3 = (0.0, 0.0, 0.0)
    mount_rpy: Vec3 = (0.0, 0.0, 0.0)
    max_opening_m: PositiveFloat = 0.08
    body_length_m: PositiveFloat = 0.10
    finger_length_m: PositiveFloat = 0.06
    finger_width_m: PositiveFloat = 0.02
    finger_thickness_m: PositiveFloat = 0.01
    tcp_depth_m: PositiveFloat = Field(0.02, description="TCP this far back from the fingertips, between the pads")
    mass_kg: PositiveFloat = 0.5
    finger_mass_kg: PositiveFloat = 0.05
    squeeze_force_n: PositiveFloat = 30.0
    close_time_s: PositiveFloat = 0.6


class RobotSpec(Strict):
    name: str
    source: str = Field(description="where the kinematic table comes from")
    base_geoms: list[GeomSpec] = Field(default_factory=list)
    joints: list[JointSpec] = Field(min_length=6, max_length=6)
    flange_xyz: Vec3 = (0.0, 0.0, 0.0)
    flange_rpy: Vec3 = (0.0, 0.0, 0.0)
    gripper: GripperSpec = GripperSpec()
    position_kp: PositiveFloat = 2000.0
    position_kv: PositiveFloat = 100.0


class ArmMount(Strict):
    base_xyz: Vec3
    base_yaw_deg: float
    home_deg: list[float] = Field(min_length=6, max_length=6)


class TableSpec(Strict):
    size_m: tuple[PositiveFloat, PositiveFloat]
    thickness_m: PositiveFloat = 0.04
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.55, 0.45, 0.35, 1.0)


class CameraSpec(Strict):
    """Binocular camera: two identical pinhole cameras, the right one baseline_m along the left's +x."""
    width: PositiveInt = 640
    height: PositiveInt = 480
    fovy_deg: PositiveFloat = 60.0
    baseline_m: PositiveFloat = 0.06
    position: Vec3
    look_at: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    fps: PositiveInt = 20


class PhysicsSpec(Strict):
    timestep_s: PositiveFloat = 0.002
    integrator: Literal["implicitfast", "implicit", "RK4", "Euler"] = "implicitfast"
    cone: Literal["elliptic", "pyramidal"] = "elliptic"
    impratio: PositiveFloat = 10.0
    solver: Literal["Newton", "CG", "PGS"] = "Newton"
    iterations: PositiveInt = 50
    sleep: bool = Field(False, description="MuJoCo's sleeping islands: a settled object (and what rests in it) "
                        "leaves the pipeline until something awake touches it, its speeds below "
                        "sleep_tolerance dropped; the servo-driven arms never sleep")
    sleep_tolerance: PositiveFloat = Field(1e-3, description="joint speed (m/s, rad/s) below which a tree may sleep")
    contact_friction: Vec3 = (1.0, 0.05, 0.001)
    contact_solref: tuple[float, float] = (0.01, 1.0)
    contact_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)


class MotionSpec(Strict):
    """Execution settings: limits are scaled from the joints' maxima for safe sim execution."""
    velocity_scale: float = Field(0.5, gt=0, le=1)
    acceleration_scale: float = Field(0.5, gt=0, le=1)
    jerk_scale: float = Field(0.5, gt=0, le=1)
    settle_s: float = Field(0.3, ge=0, description="wait after each keyframe before the next")
    ik_position_tol_m: PositiveFloat = 1e-4
    ik_rotation_tol_deg: PositiveFloat = 0.1
    ik_seeds: PositiveInt = 8


class WorkcellSpec(Strict):
    name: str
    robot: RobotSpec
    arms: dict[Literal["L", "R"], ArmMount]
    table: TableSpec
    camera: CameraSpec
    physics: PhysicsSpec = PhysicsSpec()
    motion: MotionSpec = MotionSpec()

    @model_validator(mode="after")
    def _both_arms(self) -> "WorkcellSpec":
        if set(self.arms) != {"L", "R"}:
            raise ValueError("arms must define exactly L and R")
        return self

"""What an object builder receives and returns."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...spec.kinds import KINDS, KindInfo
from ...spec.models import Instance, Pose2D, SceneObject
from ...spec.workcell import PhysicsSpec


@dataclass(frozen=True)
class ObjectContext:
    obj: SceneObject
    instance: Instance
    pose: Pose2D
    physics: PhysicsSpec

    @property
    def name(self) -> str:
        return self.obj.name

    @property
    def info(self) -> KindInfo:
        return KINDS[self.obj.kind]

    @property
    def size_m(self) -> np.ndarray:
        return np.asarray(self.instance.size_cm, float) / 100.0

    def param(self, key: str) -> float:
        """Instance override, else the kind's default (kinds.py)."""
        return float(self.instance.params.get(key, self.info.params[key]))

    @property
    def rgba(self) -> str:
        r, g, b = self.instance.color
        return f"{r:.4g} {g:.4g} {b:.4g} 1"

    def root_open(self, free: bool = True, z: float = 0.0) -> str:
        """Root body placed by the Pose2D; free objects get a free joint named '<object>/free'."""
        yaw = np.radians(self.pose.yaw_deg)
        quat = f"{np.cos(yaw / 2):.12g} 0 0 {np.sin(yaw / 2):.12g}"
        x, y = self.pose.xy
        joint = f'<freejoint name="{self.name}/free"/>' if free else ""
        return f'<body name="{self.name}" pos="{x:.12g} {y:.12g} {z:.12g}" quat="{quat}">{joint}'

    def site(self, frame: str, pos=(0, 0, 0), quat: str = "1 0 0 0") -> str:
        p = " ".join(f"{v:.12g}" for v in pos)
        return f'<site name="{self.name}/{frame}" pos="{p}" quat="{quat}" size="0.004" rgba="0 1 0 0"/>'


@dataclass(frozen=True)
class ContainerSpec:
    """The interior of an open container, in the frame of one of the object's bodies.

    The container frame has its origin at `floor` (the interior's bottom centre, body frame,
    metres) and the orientation `quat` (w x y z, relative to the body; identity: axes of the body).
    shape "cylinder": a cylinder of `radius` about the container z; shape "box": half extents
    `half_xy` along the container x and y. Both run from the floor up by `height` along the
    container z. world.state.points_in_container uses it (particles_in predicates).
    """
    body: str
    shape: str
    floor: tuple[float, float, float]
    height: float
    radius: float = 0.0
    half_xy: tuple[float, float] = (0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.shape not in ("cylinder", "box"):
            raise ValueError(f"container of body {self.body!r}: shape must be 'cylinder' or 'box', got {self.shape!r}")
        if self.height <= 0 or (self.shape == "cylinder" and self.radius <= 0) or (
                self.shape == "box" and min(self.half_xy) <= 0):
            raise ValueError(f"container of body {self.body!r}: height and radius/half_xy must be positive")


@dataclass
class ObjectXml:
    body: str
    assets: str = ""
    equalities: str = ""
    excludes: str = ""
    tendons: str = ""
    actuators: str = ""
    sensors: str = ""
    particle_bodies: list[str] = field(default_factory=list)
    # joints whose equality constraints switch off at runtime (e.g. a cap freed after its turns)
    runtime_rules: list[dict] = field(default_factory=list)
    # the open interior, for objects that hold things (mug, cup, drawer tray, ...); None otherwise
    container: ContainerSpec | None = None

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

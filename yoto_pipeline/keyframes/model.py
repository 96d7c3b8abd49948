"""The keyframes asset: K keyposes per arm with time stamps, the motion mask, the tied objects.

Every keyframe holds both arms' poses (world frame and left-camera frame, TCP convention of the
DSL: z = approach, y = jaw), their grip state after arriving, and the object each pose is tied to;
`moved` per arm is the motion mask (C^L_k, C^R_k): 1 where that arm moves into the keyframe, 0
where it holds. `sources` says which heuristic made the keyframe: "pause" (a local minimum of hand
speed after a motion), "grip" (a gripper-state change, absorbed into a pause or on its own),
"densified" (inserted between far-apart keyframes of a synchronous task, the paper's appendix).

Saved as JSON (keyframes.json) through an atomic write; load() validates it back.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..artifacts import atomic_write_text
from .errors import KeyframeError

SCHEMA = "yoto.keyframes/1"
ArmName = Literal["L", "R"]
Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ArmKeypose(_Model):
    moved: bool = Field(description="the arm moves into this keyframe (motion mask 1) or holds (0)")
    position: Vec3 = Field(description="TCP position, world frame (m)")
    rotation: Mat3 = Field(description="TCP rotation, world frame (rows of the 3x3 matrix)")
    position_camera: Vec3 | None = Field(description="TCP position in the left camera frame (OpenCV axes, m); "
                                                     "None when no camera pose was given")
    rotation_camera: Mat3 | None
    grip: Literal["open", "closed"] = Field(description="gripper state after arriving")
    tied_object: str | None = Field(description="object the keypose is tied to (nearest observed object)")
    tied_distance_m: float | None = None
    held_object: str | None = Field(None, description="object the hand carries into the keyframe, if any")

    @property
    def pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = np.asarray(self.rotation)
        T[:3, 3] = self.position
        return T


class Keyframe(_Model):
    index: int = Field(ge=0, description="0-based keyframe index")
    frame: int = Field(ge=0, description="video frame of arrival")
    time_s: float = Field(ge=0)
    arms: Literal["L", "R", "LR"]
    sources: list[Literal["pause", "grip", "densified"]] = Field(min_length=1)
    poses: dict[ArmName, ArmKeypose]

    @model_validator(mode="after")
    def _consistent(self) -> "Keyframe":
        if set(self.poses) != {"L", "R"}:
            raise ValueError(f"keyframe {self.index}: poses must hold both arms L and R, got {sorted(self.poses)}")
        moved = "".join(a for a in ("L", "R") if self.poses[a].moved)
        if moved != self.arms:
            raise ValueError(f"keyframe {self.index}: arms {self.arms!r} but the moved flags say {moved!r}")
        return self

    @property
    def mask(self) -> tuple[int, int]:
        return int(self.poses["L"].moved), int(self.poses["R"].moved)


class Keyframes(_Model):
    schema_: Literal["yoto.keyframes/1"] = Field(SCHEMA, alias="schema")
    task: str
    synchronous: bool
    fps: float = Field(gt=0)
    n_frames: int = Field(ge=1)
    keyframes: list[Keyframe]
    diagnostics: dict = Field(default_factory=dict)

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _ordered(self) -> "Keyframes":
        for i, kf in enumerate(self.keyframes):
            if kf.index != i:
                raise ValueError(f"keyframe {i} has index {kf.index}; indices must be 0..K-1 in order")
            if i and kf.frame <= self.keyframes[i - 1].frame:
                raise ValueError(f"keyframe {i} at frame {kf.frame} is not after keyframe {i - 1} "
                                 f"(frame {self.keyframes[i - 1].frame})")
            if kf.frame >= self.n_frames:
                raise ValueError(f"keyframe {i} at frame {kf.frame} is beyond the video's {self.n_frames} frames")
        return self

    @property
    def count(self) -> int:
        return len(self.keyframes)

    @property
    def motion_mask(self) -> list[tuple[int, int]]:
        """(C^L_k, C^R_k) per keyframe, as TaskSpec.motion_mask."""
        return [kf.mask for kf in self.keyframes]

    @property
    def motion_mask_string(self) -> str:
        return " ".join(kf.arms for kf in self.keyframes)

    @property
    def frames(self) -> list[int]:
        return [kf.frame for kf in self.keyframes]

    def arm_keyposes(self, arm: str) -> list[tuple[int, ArmKeypose]]:
        """(keyframe index, keypose) of every keyframe where the arm moves (the paper's A^L / A^R split)."""
        return [(kf.index, kf.poses[arm]) for kf in self.keyframes if kf.poses[arm].moved]

    def summary(self) -> dict:
        return {"task": self.task, "count": self.count, "motion_mask": self.motion_mask_string,
                "frames": self.frames, "times_s": [round(kf.time_s, 3) for kf in self.keyframes],
                "sources": [",".join(kf.sources) for kf in self.keyframes],
                "tied_objects": [{a: kf.poses[a].tied_object for a in kf.arms} for kf in self.keyframes]}

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True, indent=1)

    def save(self, path: str | Path) -> Path:
        return atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> "Keyframes":
        file = Path(path)
        try:
            text = file.read_text()
        except OSError as exc:
            raise KeyframeError(f"cannot read keyframes: {exc.strerror}", source=str(file)) from exc
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise KeyframeError(f"not JSON: {exc}", source=str(file)) from exc
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            got = data.get("schema") if isinstance(data, dict) else type(data).__name__
            raise KeyframeError(f"schema is {got!r}; expected {SCHEMA!r}", source=str(file))
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            loc = ".".join(str(p) for p in first["loc"])
            raise KeyframeError(f"invalid keyframes at {loc}: {first['msg']} ({exc.error_count()} problem(s))",
                                source=str(file)) from None


def matrix_tuple(R: np.ndarray) -> Mat3:
    R = np.asarray(R, float)
    return tuple(tuple(float(round(v, 9)) for v in row) for row in R)  # type: ignore[return-value]


def vec_tuple(v: np.ndarray) -> Vec3:
    return tuple(float(round(x, 9)) for x in np.asarray(v, float))  # type: ignore[return-value]

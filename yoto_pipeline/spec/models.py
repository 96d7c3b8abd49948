"""Pydantic v2 models of the task DSL: one YAML file per bimanual task.

Field-level rules live here; rules that relate fields to each other (a substep naming a missing
object, a placement outside the valid area, ...) live in semantics.py so that every issue can be
reported with its own field path.
"""
from __future__ import annotations

import re
from typing import Annotated, Any, Literal, Union

from pydantic import (BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt, field_validator,
                      model_validator)

from .kinds import KINDS

Identifier = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=64)]
# "<method>_x<N>": a method trained on the first N geometric transforms of every rollout (the paper's
# Fig. 6 scale study; policy.factory.split_scale)
SCALED_METHOD = re.compile(r"^(?P<base>[a-z][a-z0-9_]*?)_x(?P<n>\d+)$")
Vec3 = tuple[float, float, float]
Range = tuple[float, float]
Arm = Literal["L", "R"]
ArmSet = Literal["L", "R", "LR"]
ObjectKind = Literal[tuple(sorted(KINDS))]  # type: ignore[valid-type]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _ordered(r: Range, what: str) -> Range:
    if r[0] > r[1]:
        raise ValueError(f"{what} range must be [low, high] with low <= high, got {list(r)}")
    return r


# --------------------------------------------------------------------------- objects

class Instance(Strict):
    """One physical object of a category, with the sizes the paper's appendix lists (cm)."""
    category: Identifier
    size_cm: list[PositiveFloat] = Field(min_length=2, max_length=3)
    mass_kg: PositiveFloat
    color: tuple[float, float, float] = Field(default=(0.6, 0.6, 0.6), description="RGB in [0, 1]")
    params: dict[str, float] = Field(default_factory=dict, description="kind-specific parameters")
    surface: Literal["plain", "printed"] = Field(
        "plain", description="'plain': one flat colour; 'printed': the colour with a fine random print "
                             "(a printed carton, a label), which stereo matching can lock on to")

    @field_validator("color")
    @classmethod
    def _color_in_unit_range(cls, color: tuple[float, float, float]) -> tuple[float, float, float]:
        if any(c < 0 or c > 1 for c in color):
            raise ValueError(f"color components must lie in [0, 1], got {list(color)}")
        return color


class SceneObject(Strict):
    name: Identifier
    kind: ObjectKind
    instances: list[Instance] = Field(min_length=1)
    held_out: list[str] = Field(default_factory=list,
                                description="categories kept out of training for OOD evaluation")
    teaching_instance: str | None = Field(None, description="category used in the teaching; default the first")


# --------------------------------------------------------------------------- placement

class Area(Strict):
    """Axis-aligned rectangle on the table, world frame (m)."""
    x: Range
    y: Range

    @field_validator("x", "y")
    @classmethod
    def _ordered(cls, r: Range, info) -> Range:
        return _ordered(r, info.field_name)

    def contains(self, xy: tuple[float, float], tol: float = 1e-9) -> bool:
        return (self.x[0] - tol <= xy[0] <= self.x[1] + tol) and (self.y[0] - tol <= xy[1] <= self.y[1] + tol)


class Pose2D(Strict):
    xy: tuple[float, float]
    yaw_deg: float = 0.0


class ObjectPlacement(Strict):
    teach: Pose2D = Field(description="where the object stands during the one teaching")
    grid: list[Pose2D] = Field(min_length=1, description="positions for the auto-rollouts")
    valid_area: Area


class Placement(Strict):
    objects: dict[str, ObjectPlacement]


# --------------------------------------------------------------------------- augmentation

class Augmentation(Strict):
    multiplier: int = Field(ge=0, description="geometric transforms per rollout (paper: 100)")
    translation_m: Area = Field(description="offset ranges applied to each moved object (m)")
    yaw_deg: Range = (0.0, 0.0)

    @field_validator("yaw_deg")
    @classmethod
    def _yaw(cls, r: Range) -> Range:
        return _ordered(r, "yaw_deg")


# --------------------------------------------------------------------------- success predicates

class JointPredicate(Strict):
    """An articulation's joint moved: metres for slides, degrees for hinges."""
    type: Literal["joint"]
    object: str
    joint: str
    min: float | None = None
    max: float | None = None
    relative: bool = Field(True, description="measured from the joint's initial value")

    @model_validator(mode="after")
    def _bounds(self) -> "JointPredicate":
        if self.min is None and self.max is None:
            raise ValueError("a joint predicate needs min, max or both")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"min {self.min} is above max {self.max}")
        return self


class InRegionPredicate(Strict):
    """The object's frame origin lies inside a box given in a reference frame (current pose)."""
    type: Literal["in_region"]
    object: str
    ref: str = "world"
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _box(self) -> "InRegionPredicate":
        if any(a > b for a, b in zip(self.min, self.max)):
            raise ValueError(f"region min {list(self.min)} must be <= max {list(self.max)} on every axis")
        return self


class LiftedPredicate(Strict):
    type: Literal["lifted"]
    object: str
    min_height_m: PositiveFloat


class NearPredicate(Strict):
    """Two frames within a distance (e.g. the mug brought close to the bottle)."""
    type: Literal["near"]
    object: str
    to: str
    max_distance_m: PositiveFloat
    axes: Literal["xyz", "xy"] = "xyz"


class ParticlesInPredicate(Strict):
    """Fraction of an object's particles that ended inside a container."""
    type: Literal["particles_in"]
    object: str
    container: str
    min_fraction: float = Field(gt=0, le=1)


class GraspedPredicate(Strict):
    """Both finger pads of the arm touch the object."""
    type: Literal["grasped"]
    object: str
    arm: Arm


class ContactPredicate(Strict):
    """Any part of the arm's gripper touches the object."""
    type: Literal["contact"]
    object: str
    arm: Arm


class StillPredicate(Strict):
    """The object stayed where the substep found it at the start of the task."""
    type: Literal["still"]
    object: str
    max_translation_m: PositiveFloat = 0.02
    max_rotation_deg: PositiveFloat = 10.0


class OrientationPredicate(Strict):
    """An axis of the object's frame points along a world direction within a tolerance."""
    type: Literal["orientation"]
    object: str
    axis: Vec3 = (0.0, 0.0, 1.0)
    target: Vec3 = (0.0, 0.0, 1.0)
    tolerance_deg: PositiveFloat = 20.0


class AllPredicate(Strict):
    type: Literal["all"]
    of: list["Predicate"] = Field(min_length=1)


class NotPredicate(Strict):
    type: Literal["not"]
    of: "Predicate"


Predicate = Annotated[
    Union[JointPredicate, InRegionPredicate, LiftedPredicate, NearPredicate, ParticlesInPredicate,
          GraspedPredicate, ContactPredicate, StillPredicate, OrientationPredicate, AllPredicate,
          NotPredicate],
    Field(discriminator="type"),
]
AllPredicate.model_rebuild()
NotPredicate.model_rebuild()


class Substep(Strict):
    name: Identifier
    arm: ArmSet
    object: str
    end_keyframe: PositiveInt = Field(description="1-based teaching keyframe that completes this substep")
    success: Predicate


# --------------------------------------------------------------------------- teaching

class HandKeypose(Strict):
    """A hand (= gripper TCP) pose relative to a frame of the initial scene.

    approach is the gripper's z axis (pointing from the wrist into the grasp), jaw the axis along
    which the fingers open; jaw is made orthogonal to approach. twist_deg rotates about approach.
    grip is the state the hand takes on arrival.
    """
    ref: str = "world"
    pos: Vec3
    approach: Vec3
    jaw: Vec3
    twist_deg: float = 0.0
    grip: Literal["open", "closed"]


class TeachingKeyframe(Strict):
    t: float = Field(ge=0, description="seconds into the demonstration at which the pose is reached")
    L: HandKeypose | None = None
    R: HandKeypose | None = None

    @model_validator(mode="after")
    def _some_hand(self) -> "TeachingKeyframe":
        if self.L is None and self.R is None:
            raise ValueError("a keyframe moves at least one hand: give L, R or both")
        return self

    @property
    def arms(self) -> str:
        return ("L" if self.L is not None else "") + ("R" if self.R is not None else "")


class Teaching(Strict):
    """What the teacher's hands do. Used only to render a synthetic demonstration (and the oracle);
    the pipeline recovers the motion from the video's pixels."""
    fps: int = Field(20, ge=15, le=30)
    hold_s: float = Field(0.6, ge=0, description="pause at each keyframe")
    keyframes: list[TeachingKeyframe] = Field(min_length=1)


class KeyframeExpectation(Strict):
    count: PositiveInt


class RecordedDemonstration(Strict):
    """A real binocular recording; paths are relative to the task file."""
    left_video: str
    right_video: str
    calibration: str


class Evaluation(Strict):
    trials_per_combination: PositiveInt = Field(
        description="trials per object instance, or per object pair when there are two objects")
    ood_trial_multiplier: PositiveInt = 4
    seed: int = 0


class TrainingProfile(Strict):
    epochs: PositiveInt
    batch_size: PositiveInt
    learning_rate: PositiveFloat = 1e-4
    augmentation_multiplier: int | None = Field(None, ge=0, description="overrides augmentation.multiplier")
    num_points: PositiveInt = 1024
    max_rollouts: PositiveInt | None = None
    eval_trials_per_combination: PositiveInt | None = None


class Training(Strict):
    seed: int = 0
    methods: list[Identifier] = Field(default_factory=lambda: ["bidp", "dp3", "equibot"], min_length=1)
    profiles: dict[Identifier, TrainingProfile]
    overrides: dict[Identifier, dict[str, Any]] = Field(
        default_factory=dict,
        description="per method, PolicyConfig fields (dotted: 'encoder.frame') set for this task; a method's "
                    "entry also applies to its scale variants (bidp to bidp_x5)")

    @model_validator(mode="after")
    def _overrides_name_methods(self) -> "Training":
        scaled = [SCALED_METHOD.match(m) for m in self.methods]
        bases = set(self.methods) | {m.group("base") for m in scaled if m}
        unknown = sorted(set(self.overrides) - bases)
        if unknown:
            raise ValueError(f"overrides name {unknown}, which training.methods does not list "
                             f"(methods: {self.methods})")
        return self

    @field_validator("profiles")
    @classmethod
    def _required_profiles(cls, profiles: dict[str, TrainingProfile]) -> dict[str, TrainingProfile]:
        missing = {"quick", "paper"} - set(profiles)
        if missing:
            raise ValueError(f"profiles must define {sorted(missing)} (quick and paper are required)")
        return profiles


class KeyposeCentring(Strict):
    """Where the replay of the injected motion passes with a keypose group moved by a few mm, the
    group is moved to the middle of that range (proliferate/centring.py)."""
    step_mm: PositiveFloat = Field(2.0, description="offsets tried, in multiples of this")
    max_mm: PositiveFloat = Field(8.0, description="largest offset tried either way along an axis")
    substeps: list[Identifier] | None = Field(None, description="the substeps whose keyposes are centred "
                                              "(default: every substep)")
    groups: list[Literal["substep", "keyframe"]] = Field(
        ["substep"], min_length=1,
        description="passes, in order: move an arm's keyposes of a substep together, or each keypose on its "
                    "own (finer: keyposes read off the video err independently; ~4x the replays)")
    repair: bool = Field(
        False, description="where the motion as read fails its replay, first nudge one keypose group of the "
                           "failing substep, else of the one before it, by the least offset (same groups and "
                           "offsets) that makes the replay pass, then centre; without it such a motion is "
                           "reported as it fails")

    @model_validator(mode="after")
    def _step_within_max(self) -> "KeyposeCentring":
        if self.step_mm > self.max_mm:
            raise ValueError(f"step_mm ({self.step_mm}) must not exceed max_mm ({self.max_mm})")
        return self


class Injection(Strict):
    centre_keyposes: KeyposeCentring | None = Field(
        None, description="centre each substep's keyposes in the offsets at which the replay passes")


class Schedule(Strict):
    cron: str = Field(description="five-field cron expression for retraining")
    timezone: str = "UTC"


class TaskSpec(Strict):
    name: Identifier
    description: str = ""
    workcell: str = Field("workcell.yaml", description="workcell file, relative to the task file")
    synchronous: bool
    objects: list[SceneObject] = Field(min_length=1)
    placement: Placement
    augmentation: Augmentation
    substeps: list[Substep] = Field(min_length=1)
    keyframes: KeyframeExpectation
    teaching: Teaching
    demonstration: RecordedDemonstration | None = None
    injection: Injection = Field(default_factory=Injection)
    evaluation: Evaluation
    training: Training
    schedule: Schedule

    def object(self, name: str) -> SceneObject:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

    @property
    def motion_mask(self) -> list[tuple[int, int]]:
        """(C^L_k, C^R_k) per keyframe: 1 where that arm moves, as the paper's Eq. 2 schedule."""
        return [(int(k.L is not None), int(k.R is not None)) for k in self.teaching.keyframes]

    @property
    def motion_mask_string(self) -> str:
        """The arms moving at each keyframe, space separated (pull drawer: 'R R L R L L L L L R')."""
        return " ".join(k.arms for k in self.teaching.keyframes)

    @property
    def rollout_partition_count(self) -> int:
        """Auto-rollouts: every grid position of every object combined with every instance of every
        object (paper Table II: 243, 162, 54, 45, 36)."""
        count = 1
        for obj in self.objects:
            place = self.placement.objects.get(obj.name)
            count *= len(obj.instances) * (len(place.grid) if place is not None else 0)
        return count

    @property
    def evaluation_trial_count(self) -> int:
        """Closed-loop trials: trials_per_combination for every combination of instances
        (paper Sec. V metrics: 54, 36, 30, 25, 20)."""
        count = self.evaluation.trials_per_combination
        for obj in self.objects:
            count *= len(obj.instances)
        return count

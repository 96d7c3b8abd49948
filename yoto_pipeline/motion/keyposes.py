"""Teaching keyframes -> world-frame TCP targets per arm, with gripper state.

A HandKeypose gives pos/approach/jaw in a frame of the INITIAL scene: "world", "<object>" (the
object's body frame, site "<object>/body") or "<object>/<frame>" (site of that name). The TCP
rotation has columns x = jaw x approach (normalized), y = jaw made orthogonal to approach, z =
approach, then turned by twist_deg about z. Later stages move the objects and re-derive the
keyposes from the objects' new poses (keyframes_from_object_poses).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from ..spec.kinds import KINDS
from ..spec.models import HandKeypose, TaskSpec
from ..world.robot import ARMS
from .errors import MotionError

Grip = Literal["open", "closed"]


@dataclass(frozen=True)
class ArmTarget:
    """Where one arm's TCP goes (4x4, world) and the gripper state it takes on arrival; object is
    the object the pose refers to (None for the world frame)."""
    pose: np.ndarray
    grip: Grip
    object: str | None = None
    ref: str = "world"


@dataclass(frozen=True)
class BimanualKeyframe:
    """One keyframe of a bimanual sequence: targets for the arms that move (the motion mask);
    an arm without a target holds its pose and gripper. settle False: a pass-through waypoint (a
    dense plan's), where the scene does not settle unless a gripper changes."""
    index: int
    targets: dict[str, ArmTarget]
    t: float | None = None
    settle: bool = True

    @property
    def arms(self) -> str:
        return "".join(a for a in ARMS if a in self.targets)

    @property
    def mask(self) -> tuple[int, int]:
        return tuple(int(a in self.targets) for a in ARMS)  # type: ignore[return-value]


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise MotionError(f"{what} is a zero vector", reason="invalid_keypose")
    return v / n


def keypose_rotation(approach, jaw, twist_deg: float = 0.0) -> np.ndarray:
    """TCP rotation (in the reference frame) from the HandKeypose convention."""
    z = _unit(approach, "approach")
    jaw = np.asarray(jaw, float)
    y = jaw - np.dot(jaw, z) * z
    if np.linalg.norm(y) < 1e-9:
        raise MotionError("jaw is parallel to approach", reason="invalid_keypose")
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z])
    if twist_deg:
        c, s = np.cos(np.radians(twist_deg)), np.sin(np.radians(twist_deg))
        R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R


def keypose_in_ref(pose: HandKeypose) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = keypose_rotation(pose.approach, pose.jaw, pose.twist_deg)
    T[:3, 3] = pose.pos
    return T


def frame_key(ref: str) -> str:
    """The frames-dict key of a HandKeypose ref: "world", "<object>/body" or "<object>/<frame>"."""
    if ref == "world" or "/" in ref:
        return ref
    return f"{ref}/body"


def ref_object(ref: str) -> str | None:
    return None if ref == "world" else ref.split("/", 1)[0]


def frame_names(spec: TaskSpec) -> list[str]:
    """Every frame "<object>/<frame>" the task's objects provide (spec.kinds)."""
    return [f"{o.name}/{f}" for o in spec.objects for f in KINDS[o.kind].frames]


def rigid_objects(scene) -> set[str]:
    """The objects whose frames all sit on one body: what moves one of their frames moves them all
    (a bottle, a mug; not a drawer's cabinet and tray, a box and its loose lid)."""
    bodies: dict[str, set[int]] = {}
    for name in frame_names(scene.task.spec):
        bodies.setdefault(name.split("/", 1)[0], set()).add(int(scene.model.site(name).bodyid[0]))
    return {o for o, b in bodies.items() if len(b) == 1}


def scene_frames(scene, data: mujoco.MjData | None = None) -> dict[str, np.ndarray]:
    """World poses (4x4) of every object frame site, in `data` or in a fresh initial state."""
    if data is None:
        data = scene.make_data()  # reset + mj_forward: the initial state
    out = {"world": np.eye(4)}
    for name in frame_names(scene.task.spec):
        try:
            site = data.site(name)
        except KeyError:
            raise MotionError(f"the scene has no site {name!r} (object builders must provide every frame "
                              f"of their kind)", reason="missing_frame") from None
        T = np.eye(4)
        T[:3, :3] = np.asarray(site.xmat).reshape(3, 3)
        T[:3, 3] = site.xpos
        out[name] = T
    return out


def keyframes_from_frames(spec: TaskSpec, frames: dict[str, np.ndarray]) -> list[BimanualKeyframe]:
    """The teaching keyframes as world TCP targets, given world poses of the reference frames."""
    out = []
    for k, kf in enumerate(spec.teaching.keyframes):
        targets = {}
        for arm in ARMS:
            pose: HandKeypose | None = getattr(kf, arm)
            if pose is None:
                continue
            key = frame_key(pose.ref)
            if key not in frames:
                raise MotionError(f"reference frame {pose.ref!r} is not among the given frames "
                                  f"{sorted(frames)}", keyframe=k, arm=arm, reason="missing_frame")
            try:
                T = np.asarray(frames[key], float) @ keypose_in_ref(pose)
            except MotionError as exc:
                raise MotionError(str(exc), keyframe=k, arm=arm, reason="invalid_keypose") from None
            targets[arm] = ArmTarget(T, pose.grip, ref_object(pose.ref), pose.ref)
        out.append(BimanualKeyframe(k, targets, kf.t))
    return out


def teaching_keyframes(scene) -> list[BimanualKeyframe]:
    """The task's teaching keyframes in the world of this scene's initial state."""
    return keyframes_from_frames(scene.task.spec, scene_frames(scene))


def object_local_frames(scene) -> dict[str, np.ndarray]:
    """Every object frame relative to its object's body frame, in the initial state (what moving an
    object rigidly carries along)."""
    frames = scene_frames(scene)
    out = {}
    for name, T in frames.items():
        if name == "world":
            continue
        body = frames[f"{name.split('/', 1)[0]}/body"]
        out[name] = np.linalg.inv(body) @ T
    return out


def keyframes_from_object_poses(spec: TaskSpec, object_poses: dict[str, np.ndarray],
                                local_frames: dict[str, np.ndarray]) -> list[BimanualKeyframe]:
    """Keyframes for objects placed at new body poses (4x4 world per object name); local_frames
    from object_local_frames() of a scene of the same instances."""
    frames = {"world": np.eye(4)}
    for name, T_local in local_frames.items():
        obj = name.split("/", 1)[0]
        if obj not in object_poses:
            raise MotionError(f"no pose given for object {obj!r}; given {sorted(object_poses)}",
                              reason="missing_frame")
        frames[name] = np.asarray(object_poses[obj], float) @ T_local
    return keyframes_from_frames(spec, frames)


def pose2d_matrix(xy, yaw_deg: float = 0.0) -> np.ndarray:
    """Object body pose on the table from a placement Pose2D's values."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = xy
    return T


def held_objects(keyframes: list[BimanualKeyframe]) -> list[dict[str, str | None]]:
    """Per keyframe, the object each arm holds once the keyframe is done: an arm that closes at a
    keyframe holds that keyframe's object until a keyframe of it opens."""
    holding: dict[str, str | None] = {a: None for a in ARMS}
    out = []
    for kf in keyframes:
        for arm, target in kf.targets.items():
            if target.grip == "closed":
                if holding[arm] is None:
                    holding[arm] = target.object
            else:
                holding[arm] = None
        out.append(dict(holding))
    return out


__all__ = ["ArmTarget", "BimanualKeyframe", "Grip", "keypose_rotation", "keypose_in_ref", "frame_key",
           "ref_object", "frame_names", "scene_frames", "keyframes_from_frames", "teaching_keyframes",
           "object_local_frames", "keyframes_from_object_poses", "pose2d_matrix", "held_objects", "rigid_objects"]

"""Read the world's state from MuJoCo data by the names the task DSL uses.

Frames: "world"; "<object>" (the object's body frame, i.e. its "<object>/body" site, or its root
body when it has none); "<object>/<frame>" (a site of kinds.py). Targets of contact queries:
"<object>" is every body of the object (its root, the bodies below it and its other top-level
bodies named "<object>/...", such as a loose lid) except its particles; "<object>/<frame>" is
the body that carries that frame's site and the bodies below it (e.g. "lid_box/lid" is the lid
alone, "drawer/handle" the drawer without the cabinet).

Joint values are metres for slides and degrees for hinges. Functions that need only names take a
MuJoCo model; those that need what the builders declared (particles, containers) take a Scene.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import mujoco
import numpy as np

if TYPE_CHECKING:
    from .objects.base import ContainerSpec
    from .scene import Scene

ARMS = ("L", "R")
SLIDE, HINGE = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)
PADS = ("pad_left", "pad_right")
GRIPPER_GEOMS = ("gripper_body", "finger_left_link", "finger_right_link") + PADS


class StateError(ValueError):
    """A state query names something the scene does not have (frame, joint, object, arm)."""


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, kind, name)


def _names(model: mujoco.MjModel, kind: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) or "" for i in range(count)]


def object_names(model: mujoco.MjModel) -> list[str]:
    """Objects of the scene: top-level bodies that carry a "<name>/body" site."""
    sites = set(_names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite))
    return [n for n in _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody) if f"{n}/body" in sites]


def frame_pose(model: mujoco.MjModel, data: mujoco.MjData, frame: str) -> np.ndarray:
    """4x4 pose in the world of "world", "<object>" or "<object>/<frame>"."""
    T = np.eye(4)
    if frame == "world":
        return T
    site = frame if "/" in frame else f"{frame}/body"
    sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid >= 0:
        T[:3, :3] = data.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = data.site_xpos[sid]
        return T
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
    if bid >= 0:
        T[:3, :3] = data.xmat[bid].reshape(3, 3)
        T[:3, 3] = data.xpos[bid]
        return T
    raise StateError(f"no frame {frame!r} in the scene: expected 'world', an object or a site "
                     f"'<object>/<frame>' of kinds.py")


def frame_position(model: mujoco.MjModel, data: mujoco.MjData, frame: str) -> np.ndarray:
    return frame_pose(model, data, frame)[:3, 3].copy()


def object_position(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    """World position of the object's root body (its body frame's origin)."""
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0:
        raise StateError(f"no object {name!r} in the scene; objects are {object_names(model)}")
    return data.xpos[bid].copy()


def joint_value(model: mujoco.MjModel, data: mujoco.MjData, joint: str) -> float:
    """Position of a slide (m) or hinge (degrees) joint such as "drawer/slide"."""
    jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if jid < 0:
        raise StateError(f"no joint {joint!r} in the scene; joints are named '<object>/<joint>' as kinds.py lists")
    kind = int(model.jnt_type[jid])
    q = float(data.qpos[model.jnt_qposadr[jid]])
    if kind == SLIDE:
        return q
    if kind == HINGE:
        return float(np.degrees(q))
    raise StateError(f"joint {joint!r} is a free or ball joint; only slide and hinge joints have a scalar value")


def joint_unit(model: mujoco.MjModel, joint: str) -> str:
    jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if jid < 0:
        raise StateError(f"no joint {joint!r} in the scene")
    return "m" if int(model.jnt_type[jid]) == SLIDE else "deg"


def _descendants(model: mujoco.MjModel, roots: Iterable[int]) -> set[int]:
    out = set(roots)
    for b in range(1, model.nbody):  # parents precede children in MuJoCo's body order
        if model.body_parentid[b] in out:
            out.add(b)
    return out


def target_body_ids(model: mujoco.MjModel, target: str, exclude: Iterable[str] = ()) -> set[int]:
    """Bodies of "<object>" or "<object>/<frame>" (see the module docstring), minus `exclude`."""
    names = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
    if "/" in target:
        sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, target)
        if sid < 0:
            raise StateError(f"no frame {target!r} in the scene")
        obj = target.split("/", 1)[0]
        roots = {int(model.site_bodyid[sid])}
    else:
        obj = target
        roots = {i for i, n in enumerate(names) if n == obj or n.startswith(obj + "/")}
        if not roots or _id(model, mujoco.mjtObj.mjOBJ_BODY, obj) < 0:
            raise StateError(f"no object {target!r} in the scene; objects are {object_names(model)}")
    found = _descendants(model, roots)
    skip = {_id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in exclude}
    return found - skip


def geoms_of_bodies(model: mujoco.MjModel, bodies: set[int]) -> np.ndarray:
    return np.flatnonzero(np.isin(model.geom_bodyid, list(bodies)))


def object_geom_ids(scene: "Scene", target: str) -> np.ndarray:
    """Collision geoms of an object or of the part that carries one of its frames, without its
    particles (a bottle's water does not make a grasp of the bottle)."""
    obj = target.split("/", 1)[0]
    particles = scene.objects[obj].particle_bodies if obj in scene.objects else []
    return geoms_of_bodies(scene.model, target_body_ids(scene.model, target, particles))


def gripper_geom_ids(model: mujoco.MjModel, arm: str, parts: Iterable[str] = GRIPPER_GEOMS) -> dict[str, int]:
    if arm not in ARMS:
        raise StateError(f"unknown arm {arm!r}; expected one of {list(ARMS)}")
    out = {}
    for part in parts:
        gid = _id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{arm}/{part}")
        if gid < 0:
            raise StateError(f"arm {arm}: the scene has no gripper geom {arm}/{part!s}")
        out[part] = gid
    return out


def _contact_pairs(data: mujoco.MjData) -> np.ndarray:
    return np.asarray(data.contact.geom[:data.ncon]).reshape(-1, 2)


def _joining(in_a: np.ndarray, in_b: np.ndarray) -> np.ndarray:
    """(ncon,) bool from two (ncon, 2) membership masks of the contact pairs: a contact joins A and B."""
    return (in_a[:, 0] & in_b[:, 1]) | (in_a[:, 1] & in_b[:, 0])


def _contacts_between(data: mujoco.MjData, geoms_a: Iterable[int], geoms_b: Iterable[int]) -> np.ndarray:
    """(ncon,) bool: which of data's contacts join a geom of geoms_a with one of geoms_b."""
    pairs = _contact_pairs(data)
    return _joining(np.isin(pairs, np.asarray(list(geoms_a), int)), np.isin(pairs, np.asarray(list(geoms_b), int)))


def touching(model: mujoco.MjModel, data: mujoco.MjData, geoms_a: dict[str, int],
             geoms_b: Iterable[int]) -> set[str]:
    """Names (keys of geoms_a) of the geoms of geoms_a in contact with any geom of geoms_b."""
    if data.ncon == 0:
        return set()
    pairs = _contact_pairs(data)
    in_b = np.isin(pairs, np.asarray(list(geoms_b), int))    # once for every geom of geoms_a
    return {name for name, gid in geoms_a.items() if _joining(pairs == gid, in_b).any()}


def pad_contacts(scene: "Scene", data: mujoco.MjData, arm: str, target: str) -> set[str]:
    """Which finger pads of arm A ("pad_left", "pad_right") touch the object (or part)."""
    return touching(scene.model, data, gripper_geom_ids(scene.model, arm, PADS), object_geom_ids(scene, target))


def gripper_contacts(scene: "Scene", data: mujoco.MjData, arm: str, target: str) -> set[str]:
    """Which geoms of arm A's gripper (body, finger links, pads) touch the object (or part)."""
    return touching(scene.model, data, gripper_geom_ids(scene.model, arm), object_geom_ids(scene, target))


def gripper_contact_force(scene: "Scene", data: mujoco.MjData, arm: str, target: str) -> float:
    """Total normal force (N) between arm A's gripper geoms and the object (or part)."""
    if data.ncon == 0:
        return 0.0
    hits = _contacts_between(data, gripper_geom_ids(scene.model, arm).values(), object_geom_ids(scene, target))
    wrench = np.zeros(6)
    total = 0.0
    for i in np.nonzero(hits)[0]:
        mujoco.mj_contactForce(scene.model, data, int(i), wrench)
        total += abs(float(wrench[0]))
    return total


def particle_positions(scene: "Scene", data: mujoco.MjData, obj: str) -> np.ndarray:
    """World positions (N x 3) of the particle bodies an object's builder declared."""
    if obj not in scene.objects:
        raise StateError(f"no object {obj!r} in the scene; objects are {sorted(scene.objects)}")
    names = scene.objects[obj].particle_bodies
    ids = [_id(scene.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
    if any(i < 0 for i in ids):
        missing = [n for n, i in zip(names, ids) if i < 0]
        raise StateError(f"object {obj!r} declares particle bodies missing from the model: {missing[:5]}")
    return data.xpos[ids].copy() if ids else np.zeros((0, 3))


def container_of(scene: "Scene", obj: str) -> "ContainerSpec":
    if obj not in scene.objects:
        raise StateError(f"no object {obj!r} in the scene; objects are {sorted(scene.objects)}")
    spec = scene.objects[obj].container
    if spec is None:
        raise StateError(f"object {obj!r} is not a container: its builder declares no interior "
                         f"(ObjectXml.container)")
    return spec


def container_frame(model: mujoco.MjModel, data: mujoco.MjData, spec: "ContainerSpec") -> np.ndarray:
    """4x4 world pose of a container's interior frame (origin on the interior's floor)."""
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, spec.body)
    if bid < 0:
        raise StateError(f"container body {spec.body!r} is not in the model")
    T_body = np.eye(4)
    T_body[:3, :3] = data.xmat[bid].reshape(3, 3)
    T_body[:3, 3] = data.xpos[bid]
    T_local = np.eye(4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(spec.quat, float))
    T_local[:3, :3] = R.reshape(3, 3)
    T_local[:3, 3] = spec.floor
    return T_body @ T_local


def points_in_container(model: mujoco.MjModel, data: mujoco.MjData, spec: "ContainerSpec",
                        points: np.ndarray) -> np.ndarray:
    """Boolean mask: which world points lie inside the container's interior (current pose)."""
    pts = np.atleast_2d(np.asarray(points, float))
    if pts.size == 0:
        return np.zeros(0, bool)
    T = container_frame(model, data, spec)
    local = (pts - T[:3, 3]) @ T[:3, :3]
    within_h = (local[:, 2] >= 0.0) & (local[:, 2] <= spec.height)
    if spec.shape == "cylinder":
        return within_h & (np.hypot(local[:, 0], local[:, 1]) <= spec.radius)
    return within_h & (np.abs(local[:, 0]) <= spec.half_xy[0]) & (np.abs(local[:, 1]) <= spec.half_xy[1])


def object_frames(model: mujoco.MjModel) -> list[str]:
    """Every site of every object ("<object>/<frame>")."""
    objs = set(object_names(model))
    return [n for n in _names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite) if n.split("/", 1)[0] in objs]


def object_joints(model: mujoco.MjModel) -> list[str]:
    """Every slide and hinge joint of every object ("<object>/<joint>")."""
    objs = set(object_names(model))
    out = []
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
        if name.split("/", 1)[0] in objs and int(model.jnt_type[j]) in (SLIDE, HINGE):
            out.append(name)
    return out

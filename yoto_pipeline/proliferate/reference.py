"""The task's own teaching as a Keyframes object: what a perfect perception would extract.

reference_keyframes(task) builds the teaching scene (teaching placement and instances), turns the
teaching keyframes into world TCP poses (motion.keyposes.teaching_keyframes) and lays them out as
the keyframes asset does: per keyframe both arms' poses in the world and the left-camera frame, the
grip after arriving, the motion mask; a holding arm repeats its last pose (its home TCP pose
before its first move), tied_object is the object the keypose's frame belongs to
(ArmTarget.object), held_object the object the hand carries into the keyframe.

Perception cannot know which frame of an object a keypose refers to; the teaching does. The exact
frames go into diagnostics["tied_frames"] ([{"L": frame, "R": frame}] per keyframe, "world" for
none) so that injection can anchor keypose edits on them (inject.anchor_frames falls back to the
nearest frame of the tied object for keyframes without them).

Used for development and tests of the later stages, and as their reference when the perception
is being improved.
"""
from __future__ import annotations

import numpy as np

from ..keyframes.model import ArmKeypose, Keyframe, Keyframes, matrix_tuple, vec_tuple
from ..motion.ik import arm_solvers
from ..motion.keyposes import frame_key, held_objects, teaching_keyframes
from ..spec.loader import LoadedTask
from ..world.camera import calibration
from ..world.robot import ARMS
from ..world.scene import build_scene

SOURCE = "reference"


def reference_keyframes(task: LoadedTask, instances: dict[str, str] | None = None) -> Keyframes:
    """The teaching as Keyframes (world poses at the teaching placement with the given instances,
    default the teaching instances)."""
    spec, cell = task.spec, task.workcell
    scene = build_scene(task, instances)
    kfs = teaching_keyframes(scene)
    held_after = held_objects(kfs)
    T_cw = np.linalg.inv(calibration(cell.camera).T_world_camera)
    solvers = arm_solvers(cell)
    pose = {a: solvers[a].fk(scene.home_q[a]) for a in ARMS}
    grip = {a: "open" for a in ARMS}
    tied: dict[str, str | None] = {a: None for a in ARMS}
    frame_of: dict[str, str] = {a: "world" for a in ARMS}
    fps = float(spec.teaching.fps)
    out: list[Keyframe] = []
    tied_frames: list[dict[str, str]] = []
    last_frame = -1
    for k, (kf, teach) in enumerate(zip(kfs, spec.teaching.keyframes)):
        held_in = held_after[k - 1] if k else {a: None for a in ARMS}
        poses = {}
        sources = ["pause"]
        for a in ARMS:
            target = kf.targets.get(a)
            if target is not None:
                if target.grip != grip[a]:
                    sources = ["pause", "grip"]
                pose[a], grip[a], tied[a] = target.pose, target.grip, target.object
                frame_of[a] = frame_key(target.ref)
            T = pose[a]
            Tc = T_cw @ T
            poses[a] = ArmKeypose(moved=target is not None, position=vec_tuple(T[:3, 3]),
                                  rotation=matrix_tuple(T[:3, :3]), position_camera=vec_tuple(Tc[:3, 3]),
                                  rotation_camera=matrix_tuple(Tc[:3, :3]), grip=grip[a], tied_object=tied[a],
                                  tied_distance_m=None, held_object=held_in[a])
        frame = max(int(round(teach.t * fps)), last_frame + 1)
        last_frame = frame
        out.append(Keyframe(index=k, frame=frame, time_s=round(frame / fps, 6), arms=kf.arms, sources=sources,
                            poses=poses))
        tied_frames.append(dict(frame_of))
    n_frames = last_frame + 1 + int(round(spec.teaching.hold_s * fps))
    return Keyframes(task=spec.name, synchronous=spec.synchronous, fps=fps, n_frames=n_frames, keyframes=out,
                     diagnostics={"source": SOURCE, "instances": {n: i.category for n, i in scene.instances.items()},
                                  "tied_frames": tied_frames})


__all__ = ["reference_keyframes", "SOURCE"]

"""Robot action injection (paper Sec. IV-B3): keyframes -> verified keyposes of the two arms.

inject(task, keyframes, out_dir) takes any Keyframes (extracted from the video, or the
reference of reference.py) and

1. maps every keypose from the left-camera frame into the world with the hand-eye transform
   T_world_camera (the workcell camera's calibration unless given) and from there into each arm's
   base frame (its mount); keyframes without camera poses use their world poses;
2. splits the sequence per arm by the motion mask (paper Eq. 2): in a strictly asynchronous task
   an arm executes only the keyframes where it moves and the holding keyposes are dropped
   (K = |A^L| + |A^R|); in a synchronous task both arms execute every keyframe;
3. anchors each keypose on a frame of the object it is tied to (anchor_frames): the frame a
   later rollout or augmentation moves the keypose with;
4. checks reachability: IK of every keypose each arm executes, chained from the previous
   solution; every unreachable keypose is reported (keyframe index, arm, reason) and the replay
   is not started;
5. raises a keypose whose gripper would touch the table until it clears it (a millimetre or so of
   perception error: motion.table_clearance), and replays the whole sequence in simulation (motion.executor: IK branches, ruckig, collision
   checks along every move, friction grasps) at the teaching placement, scoring every substep at
   its end keyframe CALVIN-style (world.predicates); an execution failure (collision, IK,
   trajectory) names its keyframe index, arm and reason, a failed substep its end keyframe;
   where the task file asks for it (injection.centre_keyposes) and the motion passes as read, it
   first moves each group of keyposes (one keypose, or an arm's keyposes of a substep) to the
   middle of the offsets at which the replay still passes (centring.py; the windows go into
   diagnostics["centring"]); a motion that fails as read is first nudged into passing where the
   task file asks for a repair (centre_keyposes.repair; the nudge goes into
   diagnostics["centring"]["repair"]);
6. writes injected_motion.json (InjectedMotion) and replay.mp4 into out_dir.

A failed injection writes its report and raises ProliferationError naming the first problem
(raise_on_failure=False returns the failed InjectedMotion instead).
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Callable, Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..artifacts import atomic_write_text
from ..keyframes.model import Keyframes
from ..motion.executor import BimanualExecutor, ExecutionResult
from ..motion.keyposes import ArmTarget, BimanualKeyframe, rigid_objects, scene_frames
from ..oracle import teaching_instances
from ..spec.loader import LoadedTask
from ..world.camera import calibration
from ..world.predicates import SubstepTracker, contact_goals, score_substeps
from ..world.render import SceneRenderer
from ..world.robot import ARMS, mount_transform
from ..world.scene import Scene, build_scene
from . import ProliferationError, read_report
from .centring import centre_keyposes, repair_keyposes, substep_of_keyframe

SCHEMA = "yoto.injected_motion/1"
REPORT_FILE = "injected_motion.json"
VIDEO_FILE = "replay.mp4"
WORLD = "world"
# An arm-camera disagreement above this between a keyframe's stored world pose and its camera pose
# mapped through T_world_camera means the keyframes were made with another calibration.
CALIBRATION_MISMATCH_M = 1e-3
# A carried object's keypose this much below the grasp's height counts as setting it down (anchor_frames).
GRASP_HEIGHT_TOL_M = 0.005
# A carried object's frame this near another object's frames is at work on it (carry_levers).
INTERACTION_M = 0.15

Mat4 = list[list[float]]


def mat(T: np.ndarray) -> Mat4:
    return [[float(round(v, 10)) for v in row] for row in np.asarray(T, float)]


def arr(T: Mat4) -> np.ndarray:
    return np.asarray(T, float)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class InjectedKeypose(_Model):
    """One arm at one keyframe, as injected."""
    keyframe: int
    arm: Literal["L", "R"]
    moved: bool = Field(description="motion mask: the arm moves into this keyframe")
    executed: bool = Field(description="the arm executes this keypose (Eq. 2 split)")
    grip: Literal["open", "closed"]
    tied_object: str | None
    held_object: str | None
    anchor: str = Field(description="frame the keypose moves with when objects move ('world': none)")
    working_frame: str | None = Field(None, description="frame of the carried object that must land where "
                                      "the teaching's did when the instance changes (inject.carry_levers)")
    grasp_keyframe: int | None = Field(None, description="keyframe where the arm grasped what it carries "
                                       "(with working_frame)")
    T_world: Mat4 = Field(description="TCP pose, world frame")
    T_base: Mat4 = Field(description="TCP pose in the arm's base frame")
    q: list[float] | None = Field(None, description="joint solution the replay commanded (rad)")
    jaw_flipped: bool = False
    tcp_position_error_mm: float | None = None
    tcp_rotation_error_deg: float | None = None

    @property
    def pose(self) -> np.ndarray:
        return arr(self.T_world)


class KeyposeIssue(_Model):
    """A problem of one keypose (or of a substep ending at a keyframe)."""
    stage: Literal["reach", "replay", "substep"]
    keyframe: int = Field(description="0-based keyframe index")
    arm: str
    reason: str
    detail: str

    def describe(self) -> str:
        return f"keyframe {self.keyframe}, arm {self.arm}: {self.reason} ({self.stage}): {self.detail}"


class SubstepReport(_Model):
    name: str
    end_keyframe: int = Field(description="1-based, as in the spec")
    passed: bool
    detail: str
    evaluated: bool = True


class InjectedMotion(_Model):
    """The injected_motion asset."""
    schema_: Literal["yoto.injected_motion/1"] = Field(SCHEMA, alias="schema")
    task: str
    synchronous: bool
    keyframe_count: int
    motion_mask: list[tuple[int, int]]
    split: dict[str, list[int]] = Field(description="per arm, the keyframes it executes (paper Eq. 2)")
    mixed_keyframes: list[int] = Field(default_factory=list,
                                       description="keyframes of an asynchronous task where both arms move")
    T_world_camera: Mat4
    T_world_base: dict[str, Mat4]
    instances: dict[str, str] = Field(description="instances of the scene the keyframes were taken in")
    placement: dict[str, tuple[float, float, float]] = Field(description="object -> (x, y, yaw_deg) of that scene")
    anchors: dict[str, Mat4] = Field(description="world pose of every anchor frame in that scene's initial state")
    home_tcp: dict[str, Mat4]
    keyposes: list[dict[str, InjectedKeypose]]
    issues: list[KeyposeIssue] = Field(default_factory=list)
    substeps: list[SubstepReport] = Field(default_factory=list)
    replay: dict = Field(default_factory=dict)
    passed: bool
    video: str | None = None
    diagnostics: dict = Field(default_factory=dict)
    timings: dict = Field(default_factory=dict, description="wall seconds (not saved: they vary)")

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    # ------------------------------------------------------------------ views
    @property
    def substeps_passed(self) -> int:
        return score_substeps([s.passed for s in self.substeps]).passed_count

    def summary(self) -> str:
        head = (f"{self.task}: {self.keyframe_count} keyframes, split L {len(self.split['L'])} / "
                f"R {len(self.split['R'])}, substeps {self.substeps_passed}/{len(self.substeps)}")
        return head + ("" if self.passed else f"; FAILED: {self.issues[0].describe()}" if self.issues else "; FAILED")

    def arm_trajectory(self, arm: str) -> list[InjectedKeypose]:
        """The paper's A^L or A^R: the keyposes the arm executes, in keyframe order (T_base in its
        base frame, q the joint solution)."""
        return [self.keyposes[k][arm] for k in self.split[arm]]

    def world_poses(self) -> np.ndarray:
        """(K, 2, 4, 4) TCP poses of both arms (L, R) at every keyframe."""
        return np.stack([np.stack([kp[a].pose for a in ARMS]) for kp in self.keyposes])

    def bimanual_keyframes(self, poses: np.ndarray | None = None) -> list[BimanualKeyframe]:
        """The executed sequence: per keyframe, targets for the arms of the Eq. 2 split (poses: an
        edited (K, 2, 4, 4) array, default the injected world poses)."""
        P = self.world_poses() if poses is None else np.asarray(poses, float)
        out = []
        for k, kp in enumerate(self.keyposes):
            targets = {}
            for i, a in enumerate(ARMS):
                if kp[a].executed:
                    targets[a] = ArmTarget(P[k, i].copy(), kp[a].grip, anchor_object(kp[a].anchor), kp[a].anchor)
            out.append(BimanualKeyframe(k, targets))
        return out

    # ------------------------------------------------------------------ persistence
    def save(self, out_dir: str | Path) -> Path:
        return atomic_write_text(Path(out_dir) / REPORT_FILE,
                                 self.model_dump_json(by_alias=True, indent=1, exclude={"timings"}))

    @classmethod
    def load(cls, path: str | Path) -> "InjectedMotion":
        data = read_report(path, REPORT_FILE, SCHEMA, "injected motion")
        return cls.model_validate(data)


# --------------------------------------------------------------------------- pieces

def anchor_object(frame: str) -> str | None:
    """The object an anchor frame belongs to (what the executor lets the fingers touch), None for the world."""
    return None if frame == WORLD else frame.split("/", 1)[0]


def split_by_mask(mask: list[tuple[int, int]], synchronous: bool) -> tuple[dict[str, list[int]], list[int]]:
    """Paper Eq. 2. Asynchronous: A^L = {k | C^L=1, C^R=0}, A^R = {k | C^L=0, C^R=1}; a keyframe
    where both move (which the paper does not consider) goes to both and is listed as mixed.
    Synchronous: both arms execute every keyframe."""
    K = len(mask)
    if synchronous:
        return {"L": list(range(K)), "R": list(range(K))}, []
    split = {a: [k for k, m in enumerate(mask) if m[i]] for i, a in enumerate(ARMS)}
    mixed = [k for k, m in enumerate(mask) if m[0] and m[1]]
    return split, mixed


def camera_to_world(keyframes: Keyframes, T_world_camera: np.ndarray) -> tuple[np.ndarray, float]:
    """(K, 2, 4, 4) world TCP poses from the keyframes' camera-frame poses through the hand-eye
    transform (world poses where a keypose has none), and the largest disagreement (m) with the
    keyframes' own world positions."""
    K = keyframes.count
    out = np.zeros((K, 2, 4, 4))
    worst = 0.0
    for k, kf in enumerate(keyframes.keyframes):
        for i, a in enumerate(ARMS):
            kp = kf.poses[a]
            if kp.position_camera is not None and kp.rotation_camera is not None:
                Tc = np.eye(4)
                Tc[:3, :3], Tc[:3, 3] = kp.rotation_camera, kp.position_camera
                T = T_world_camera @ Tc
                worst = max(worst, float(np.linalg.norm(T[:3, 3] - np.asarray(kp.position))))
            else:
                T = kp.pose
            # re-orthonormalize: 9-digit JSON rounding leaves rotations a few 1e-9 off
            u, _, vt = np.linalg.svd(T[:3, :3])
            T[:3, :3] = u @ vt
            out[k, i] = T
    return out, worst


def anchor_frames(keyframes: Keyframes, poses: np.ndarray, frames: dict[str, np.ndarray],
                  object_names: list[str], where: str = "", rigid: set[str] = frozenset(),
                  carries: list[dict] | None = None) -> list[dict[str, str]]:
    """Per keyframe and arm, the frame the keypose moves with when objects move or change instance.

    The keypose's tie is its tied_object, else the object it holds (a pose without either stays
    in the world). The frame is the one the keyframes name in diagnostics["tied_frames"] (the
    reference keyframes know it). Perception names objects, not frames; then:

    - an arm carrying the object it is tied to, at or above the height where it grasped it
      (lifting, holding out, pouring), keeps the frame it grasped it by: the carried object moves
      as the grasp does (a taller bottle is held out as high above its grasp as the teaching's);
    - otherwise (approaching, grasping, pressing, setting a carried object down lower than it was
      grasped) the frame of the tied object nearest to the TCP in the keyframes' scene: a grasp
      follows the part it closes on, a put-down the place on the table it returns to. A rigid
      object (of `rigid`, its frames on one body: motion.keyposes.rigid_objects) that the other arm
      carries at that keyframe has its frames where the carry took them (a mug brought to a bottle
      held up follows the bottle's body, not the mouth it stood nearer to on the table).
    carries: carried_motions(keyframes, poses), when the caller has it already.
    """
    given = keyframes.diagnostics.get("tied_frames") if isinstance(keyframes.diagnostics, dict) else None
    if given is not None and len(given) != keyframes.count:
        raise ProliferationError(f"{where}: diagnostics.tied_frames has {len(given)} entries for "
                                 f"{keyframes.count} keyframes", reason="invalid_keyframes")
    carries = carried_motions(keyframes, poses) if carries is None else carries
    out: list[dict[str, str]] = []
    for k, kf in enumerate(keyframes.keyframes):
        row = {}
        for i, a in enumerate(ARMS):
            kp = kf.poses[a]
            tie = kp.tied_object or kp.held_object
            if tie is not None and tie not in object_names:
                raise ProliferationError(f"{where}: tied to {tie!r}, which is not an object of the task "
                                         f"({object_names})", keyframe=k, arm=a, reason="unknown_object")
            p = poses[k, i, :3, 3]
            named = given[k].get(a) if given is not None else None
            carry = carries[k][a]          # (object, motion, grasp keyframe) of what the arm carries
            if tie is None:
                frame = WORLD
            elif named is not None and (named == WORLD or (named.split("/", 1)[0] == tie and named in frames)):
                frame = named
            elif (carry is not None and carry[0] == tie and kp.held_object == tie
                  and p[2] >= poses[carry[2], i, 2, 3] - GRASP_HEIGHT_TOL_M):
                frame = out[carry[2]][a]     # the frame it grasped it by
            else:
                other = ARMS[1 - i]
                c = carries[k][other]
                moved = c[1] if c is not None and c[0] == tie and tie in rigid else np.eye(4)
                cands = [f for f in frames if f.split("/", 1)[0] == tie]
                frame = min(cands, key=lambda f: (float(np.linalg.norm((moved @ frames[f])[:3, 3] - p)), f))
            row[a] = frame
        out.append(row)
    return out


def carried_motions(keyframes: Keyframes, poses: np.ndarray) -> list[dict[str, tuple[str, np.ndarray, int] | None]]:
    """Per keyframe and arm, (object, M, grasp keyframe) while the arm carries an object: the
    object it closed on at the grasp keyframe g (the keypose that closes with a tie and nothing
    held) and still holds, up to the keyframe that opens on it (the arm arrives carrying it);
    M = P_k . P_g^-1 carries that object's initial frames (world) to where the grasp has taken
    them at keyframe k. None when the arm carries nothing."""
    state: dict[str, tuple[str, int] | None] = {a: None for a in ARMS}
    out = []
    for k, kf in enumerate(keyframes.keyframes):
        row: dict[str, tuple[str, np.ndarray, int] | None] = {}
        for i, a in enumerate(ARMS):
            kp = kf.poses[a]
            tie = kp.tied_object or kp.held_object
            if kp.grip == "closed" and kp.held_object is None and tie is not None:
                state[a] = (tie, k)
            cur = state[a]
            if cur is not None and (k == cur[1] or kp.held_object == cur[0]):
                row[a] = (cur[0], poses[k, i] @ np.linalg.inv(poses[cur[1], i]), cur[1])
            else:
                row[a] = None
            if kp.grip == "open":
                state[a] = None
        out.append(row)
    return out


def carry_levers(keyframes: Keyframes, poses: np.ndarray, frames: dict[str, np.ndarray],
                 anchors: list[dict[str, str]], rigid: set[str],
                 carries: list[dict] | None = None) -> list[dict[str, tuple[str, int] | None]]:
    """Per keyframe and arm, (working frame, grasp keyframe) of a carried keypose at work on
    another object, else None.

    A carried keypose moves with the frame the object was grasped by (anchor_frames), which keeps
    the grasp's hold but not the object's reach: a bottle 2 cm shorter, grasped as high above its
    footprint, holds its mouth 2 cm nearer the hand, and pours beside the mug. Where the carried
    object's frame nearest to another object's frames (carried ones where their carry took them)
    is within INTERACTION_M of them, that frame is the working frame: in a rollout with another
    instance the keypose is shifted so that the working frame lands where the teaching's did
    (rollout.edit_keyposes). Only rigid objects (frames on one body: they move together), only
    keyposes that keep their grasp frame and close the gripper (a release sets the object down
    on its footprint, not its working end). carries: carried_motions(keyframes, poses), when the
    caller has it already."""
    carries = carried_motions(keyframes, poses) if carries is None else carries
    out = []
    for k, kf in enumerate(keyframes.keyframes):
        row: dict[str, tuple[str, int] | None] = {}
        for i, a in enumerate(ARMS):
            row[a] = None
            c = carries[k][a]
            kp = kf.poses[a]
            if c is None or k == c[2] or kp.grip != "closed" or c[0] not in rigid:
                continue
            obj, M, g = c
            if anchors[k][a] != anchors[g][a]:
                continue
            own = {f: (M @ T)[:3, 3] for f, T in frames.items() if f.split("/", 1)[0] == obj}
            oc = carries[k][ARMS[1 - i]]            # what the other arm carries, where it took it
            others = [((oc[1] @ T) if oc is not None and oc[0] == f.split("/", 1)[0] else T)[:3, 3]
                      for f, T in frames.items() if f != WORLD and f.split("/", 1)[0] != obj]
            if not own or not others:
                continue
            dist = {f: min(float(np.linalg.norm(p - q)) for q in others) for f, p in own.items()}
            work = min(dist, key=lambda f: (dist[f], f))
            if dist[work] <= INTERACTION_M and work != anchors[k][a]:
                row[a] = (work, g)
        out.append(row)
    return out


def reach_issues(executor: BimanualExecutor, poses: np.ndarray, split: dict[str, list[int]],
                 home: dict[str, np.ndarray]) -> tuple[list[KeyposeIssue], dict[str, dict[int, np.ndarray]]]:
    """IK of every executed keypose, per arm chained from the previous solution (home first); a
    keypose that no seed reaches is an issue (all of them are listed, not only the first)."""
    issues: list[KeyposeIssue] = []
    solved: dict[str, dict[int, np.ndarray]] = {a: {} for a in ARMS}
    for i, a in enumerate(ARMS):
        q = home[a]
        for k in split[a]:
            res, _, _ = executor.solve_target(k, a, poses[k, i], q)
            if not res.success:
                issues.append(KeyposeIssue(stage="reach", keyframe=k, arm=a, reason=f"ik_{res.reason}",
                                           detail=f"TCP at {np.round(poses[k, i, :3, 3], 3).tolist()} m: "
                                                  f"{res.describe()}"))
                continue
            q = res.q
            solved[a][k] = q
    return issues, solved


# --------------------------------------------------------------------------- video

class VideoRecorder:
    """Frames of the left camera at a reduced size, written as an H.264 mp4 (atomically)."""

    def __init__(self, scene: Scene, width: int = 320, height: int = 240):
        self.renderer = SceneRenderer(scene.model, min(width, scene.task.workcell.camera.width),
                                      min(height, scene.task.workcell.camera.height))
        self.frames: list[np.ndarray] = []

    def __call__(self, step: int, data: mujoco.MjData) -> None:
        self.frames.append(self.renderer.rgb(data, "left"))

    def write(self, path: Path, fps: float) -> Path | None:
        self.renderer.close()
        if not self.frames:
            return None
        import imageio_ffmpeg

        h, w = self.frames[0].shape[:2]
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".mp4")
        os.close(fd)
        try:
            gen = imageio_ffmpeg.write_frames(tmp, (w, h), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                              pix_fmt_out="yuv420p", macro_block_size=1, ffmpeg_log_level="error",
                                              output_params=["-crf", "28", "-preset", "veryfast", "-threads", "1",
                                                             "-fflags", "+bitexact", "-flags:v", "+bitexact",
                                                             "-map_metadata", "-1"])
            gen.send(None)
            for f in self.frames:
                gen.send(np.ascontiguousarray(f))
            gen.close()
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path


# --------------------------------------------------------------------------- scored execution

def execute_scored(task: LoadedTask, scene: Scene, keyframes: list[BimanualKeyframe], data: mujoco.MjData,
                   *, on_frame: Callable | None = None, frame_every: int = 0,
                   on_keyframe: Callable[[int, mujoco.MjData], None] | None = None,
                   executor: BimanualExecutor | None = None) -> tuple[ExecutionResult, list[SubstepReport]]:
    """Execute a keyframe sequence and score every substep at its end keyframe, CALVIN-style (the
    run stops at the first failed substep), as the oracle does. on_keyframe(k, data) is called
    after keyframe k settled, before scoring. A keyframe that ends a contact substep is a guarded
    move (BimanualExecutor.run's contact_goals)."""
    spec = task.spec
    tracker = SubstepTracker(scene, data)
    executor = executor or BimanualExecutor(scene)
    by_keyframe: dict[int, list[int]] = {}
    for i, sub in enumerate(spec.substeps):
        by_keyframe.setdefault(sub.end_keyframe - 1, []).append(i)
    outcomes: dict[int, SubstepReport] = {}

    def _on_keyframe(k: int, d: mujoco.MjData) -> bool:
        if on_keyframe is not None:
            on_keyframe(k, d)
        for i in by_keyframe.get(k, []):
            sub = spec.substeps[i]
            r = tracker.evaluate(sub, d)
            outcomes[i] = SubstepReport(name=sub.name, end_keyframe=sub.end_keyframe, passed=bool(r.passed),
                                        detail=str(r.detail))
            if not r.passed:
                return True
        return False

    result = executor.run(keyframes, data, on_keyframe=_on_keyframe, on_frame=on_frame, frame_every=frame_every,
                          contact_goals=contact_goals(spec.substeps))
    reason = "; ".join(str(f) for f in result.failures[:2]) or (
        "stopped after an earlier substep failed" if result.stopped_by_callback else "not reached")
    subs = [outcomes.get(i) or SubstepReport(name=s.name, end_keyframe=s.end_keyframe, passed=False,
                                             detail=f"not evaluated: {reason}", evaluated=False)
            for i, s in enumerate(spec.substeps)]
    return result, subs


def execution_issues(result: ExecutionResult, substeps: list[SubstepReport],
                     spec_substeps) -> list[KeyposeIssue]:
    """Issues of a replay: the executor's failures (keyframe, arm, reason), then the first failed
    substep (at its end keyframe, for the substep's arm)."""
    out = [KeyposeIssue(stage="replay", keyframe=f.keyframe, arm=f.arm, reason=f.reason, detail=f.detail)
           for f in result.failures]
    for s, sub in zip(substeps, spec_substeps):
        if s.evaluated and not s.passed:
            out.append(KeyposeIssue(stage="substep", keyframe=s.end_keyframe - 1, arm=sub.arm,
                                    reason="substep_failed", detail=s.detail))
            break
    return out


# --------------------------------------------------------------------------- the stage

def inject(task: LoadedTask, keyframes: Keyframes, out_dir: str | Path | None = None, *,
           T_world_camera: np.ndarray | None = None, instances: dict[str, str] | None = None,
           video: bool = True, raise_on_failure: bool = True) -> InjectedMotion:
    """Inject keyframes into the two arms and verify them by a simulated replay (module docstring).

    instances: the object instances of the scene the keyframes were taken in (default: the ones the
    keyframes' diagnostics name, else the teaching instances); the scene stands at the teaching
    placement. T_world_camera: the hand-eye transform (default: the workcell camera's)."""
    spec, cell = task.spec, task.workcell
    where = str(task.path)
    t_start = time.perf_counter()
    if keyframes.task != spec.name:
        raise ProliferationError(f"{where}: the keyframes are of task {keyframes.task!r}", task=spec.name,
                                 reason="invalid_keyframes")
    if keyframes.synchronous != spec.synchronous:
        raise ProliferationError(f"{where}: the keyframes say synchronous={keyframes.synchronous}, the task "
                                 f"file {spec.synchronous}", task=spec.name, reason="invalid_keyframes")
    if keyframes.count != spec.keyframes.count:
        raise ProliferationError(f"{where}: {keyframes.count} keyframes, but the task's substeps end at keyframes "
                                 f"of its {spec.keyframes.count}-keyframe teaching (keyframes.count); the "
                                 f"substeps cannot be scored", task=spec.name, reason="keyframe_count")
    diag_inst = keyframes.diagnostics.get("instances") if isinstance(keyframes.diagnostics, dict) else None
    chosen = {**teaching_instances(spec), **(diag_inst or {}), **(instances or {})}
    T_wc = calibration(cell.camera).T_world_camera if T_world_camera is None else np.asarray(T_world_camera, float)
    T_wb = {a: mount_transform(cell.arms[a]) for a in ARMS}

    poses, mismatch = camera_to_world(keyframes, T_wc)
    mask = [tuple(m) for m in keyframes.motion_mask]
    split, mixed = split_by_mask(mask, spec.synchronous)

    scene = build_scene(task, chosen)
    frames = scene_frames(scene)
    rigid = rigid_objects(scene)
    carries = carried_motions(keyframes, poses)
    anchors = anchor_frames(keyframes, poses, frames, [o.name for o in spec.objects], where, rigid, carries)
    levers = carry_levers(keyframes, poses, frames, anchors, rigid, carries)
    used = sorted({f for row in anchors for f in row.values() if f != WORLD}
                  | {lv[0] for row in levers for lv in row.values() if lv is not None})
    executor = BimanualExecutor(scene, virtual_floor=True)
    home_q = scene.home_q
    home_tcp = {a: executor.solvers[a].fk(home_q[a]) for a in ARMS}

    issues, _ = reach_issues(executor, poses, split, home_q)
    raised: list[list] = []
    substeps: list[SubstepReport] = []
    replay: dict = {}
    reports: dict[int, object] = {}
    video_name = None
    centring: dict | None = None
    centring_cfg = spec.injection.centre_keyposes
    if not issues and centring_cfg is not None:
        def first_issue(candidate: np.ndarray) -> KeyposeIssue | None:
            res, subs = execute_scored(task, scene, bimanual(candidate, keyframes, anchors, split),
                                       scene.make_data(), executor=BimanualExecutor(scene, virtual_floor=True))
            found = execution_issues(res, subs, spec.substeps)
            if found:
                return found[0]
            if all(x.passed for x in subs):
                return None
            return KeyposeIssue(stage="substep", keyframe=len(keyframes.keyframes) - 1, arm="LR",
                                reason="substep_failed", detail="not every substep was scored")

        def failure(candidate: np.ndarray) -> str | None:
            found = first_issue(candidate)
            return None if found is None else found.describe()[:200]

        t_centre = time.perf_counter()
        as_read = first_issue(poses)
        replays_before = 1
        repair: dict | None = None
        if as_read is not None and centring_cfg.repair:
            failing = substep_of_keyframe(spec.substeps, as_read.keyframe)
            repaired, shift, tried = repair_keyposes(poses, spec.substeps, split, anchors, frames, centring_cfg,
                                                     failure, failing)
            replays_before += tried
            repair = {"failure": as_read.describe()[:200], "substep": failing, "replays": tried,
                      "shift": None if shift is None else shift.model_dump()}
            if repaired is not None:
                poses, as_read = repaired, None
        if as_read is None:
            poses, windows, replays = centre_keyposes(poses, spec.substeps, split, anchors, frames, centring_cfg,
                                                      failure)
            centring = {"windows": [w.model_dump() for w in windows], "replays": replays + replays_before,
                        "wall_s": round(time.perf_counter() - t_centre, 3)}
        else:   # a motion that fails as read (and found no repair) is reported as it is
            centring = {"windows": [], "replays": replays_before, "wall_s": round(time.perf_counter() - t_centre, 3),
                        "skipped": "the motion as read fails its replay"}
        if repair is not None:
            centring["repair"] = repair
    if not issues:
        data = scene.make_data()
        recorder = VideoRecorder(scene) if video and out_dir is not None else None
        frame_every = max(1, int(round(0.2 / scene.model.opt.timestep)))
        result, substeps = execute_scored(task, scene, bimanual(poses, keyframes, anchors, split), data,
                                          on_frame=recorder, frame_every=frame_every if recorder else 0,
                                          executor=executor)
        raised = result.raised
        for k, a, _ in raised:   # the injected motion records (and rollouts carry) the raised keyposes
            poses[k, ARMS.index(a)] = result.executed[k].targets[a].pose
        issues = execution_issues(result, substeps, spec.substeps)
        reports = {r.index: r for r in result.keyframes}
        replay = {"keyframes_executed": len(result.keyframes), "completed": result.completed,
                  "sim_s": round(result.sim_time_s, 3), "sim_steps": int(result.sim_steps),
                  "methods": [r.method for r in result.keyframes]}
        if recorder is not None:
            if recorder.write(Path(out_dir) / VIDEO_FILE, fps=10.0) is not None:
                video_name = VIDEO_FILE
    passed = not issues and bool(substeps) and all(s.passed for s in substeps)

    rows = []
    for k, kf in enumerate(keyframes.keyframes):
        row = {}
        for i, a in enumerate(ARMS):
            kp = kf.poses[a]
            rep = reports.get(k)
            q = getattr(rep, "q_target", {}).get(a) if rep is not None else None
            ep = getattr(rep, "tcp_position_error_m", {}).get(a) if rep is not None else None
            er = getattr(rep, "tcp_rotation_error_deg", {}).get(a) if rep is not None else None
            row[a] = InjectedKeypose(
                keyframe=k, arm=a, moved=kp.moved, executed=k in split[a], grip=kp.grip,
                tied_object=kp.tied_object, held_object=kp.held_object, anchor=anchors[k][a],
                working_frame=levers[k][a][0] if levers[k][a] else None,
                grasp_keyframe=levers[k][a][1] if levers[k][a] else None,
                T_world=mat(poses[k, i]), T_base=mat(np.linalg.inv(T_wb[a]) @ poses[k, i]),
                q=None if q is None else [float(round(v, 10)) for v in q],
                jaw_flipped=bool(getattr(rep, "jaw_flipped", {}).get(a, False)) if rep is not None else False,
                tcp_position_error_mm=None if ep is None else round(float(ep) * 1e3, 4),
                tcp_rotation_error_deg=None if er is None else round(float(er), 4))
        rows.append(row)
    motion = InjectedMotion(
        task=spec.name, synchronous=spec.synchronous, keyframe_count=keyframes.count, motion_mask=mask,
        split=split, mixed_keyframes=mixed, T_world_camera=mat(T_wc), T_world_base={a: mat(T_wb[a]) for a in ARMS},
        instances=chosen, placement={n: (float(p.xy[0]), float(p.xy[1]), float(p.yaw_deg))
                                     for n, p in scene.poses.items()},
        anchors={f: mat(frames[f]) for f in used}, home_tcp={a: mat(home_tcp[a]) for a in ARMS},
        keyposes=rows, issues=issues, substeps=substeps, replay=replay, passed=passed, video=video_name,
        diagnostics={"keyframes_source": keyframes.diagnostics.get("source", "perception")
                     if isinstance(keyframes.diagnostics, dict) else "perception",
                     "camera_world_mismatch_m": round(mismatch, 6),
                     "calibration_consistent": mismatch <= CALIBRATION_MISMATCH_M,
                     "raised_above_table": raised,
                     **({"centring": centring} if centring is not None else {})},
        timings={"wall_s": round(time.perf_counter() - t_start, 3)})
    if out_dir is not None:
        motion.save(out_dir)
    if not passed and raise_on_failure:
        first = issues[0] if issues else None
        listed = "; ".join(i.describe() for i in issues[:6]) or "no substep was scored"
        raise ProliferationError(f"{where}: the injected motion fails ({len(issues)} issue(s)): {listed}",
                                 task=spec.name, keyframe=first.keyframe if first else None,
                                 arm=first.arm if first else None, reason=first.reason if first else "replay")
    return motion


def bimanual(poses: np.ndarray, keyframes: Keyframes, anchors: list[dict[str, str]],
             split: dict[str, list[int]]) -> list[BimanualKeyframe]:
    """The executed sequence: per keyframe, targets for the arms of the split."""
    out = []
    for k, kf in enumerate(keyframes.keyframes):
        targets = {}
        for i, a in enumerate(ARMS):
            if k in split[a]:
                frame = anchors[k][a]
                targets[a] = ArmTarget(poses[k, i].copy(), kf.poses[a].grip, anchor_object(frame), frame)
        out.append(BimanualKeyframe(k, targets, kf.time_s))
    return out


__all__ = ["InjectedKeypose", "InjectedMotion", "KeyposeIssue", "SubstepReport", "VideoRecorder", "anchor_frames",
           "anchor_object", "bimanual", "camera_to_world", "carried_motions", "carry_levers", "execute_scored",
           "execution_issues", "inject", "reach_issues", "split_by_mask", "REPORT_FILE", "VIDEO_FILE", "SCHEMA", "WORLD"]

"""Auto-rollout verification (paper Sec. IV-C1): one verified demonstration per (placement, instance).

run_rollout(task, injected, partition_key, out_dir) places the objects where the partition's grid
cells say, as the partition's instances, and

1. edits the injected keyposes: a keypose anchored on a frame f of an object (inject.anchor_frames)
   becomes T_f_new . T_f_src^-1 . T_eef_src, rotation included (T_f_src: that frame in the scene
   the keyframes were taken in, T_f_new: in this rollout's initial scene). For a rigid object and
   the same instance this is the paper's T_obj_new . T_obj_src^-1 . T_eef_src; for another
   instance of the category it also follows the frame to where that instance has it (a taller
   bottle's cap, a wider lid's skirt). World-anchored keyposes stay;
2. observes the initial scene as the binocular camera sees it: a rendered stereo pair through the
   video's perception code (perception.segmentation: SGBM, table plane, DBSCAN, assignment to the
   spec's objects at this rollout's placement) -> the object-only cloud; the whole stereo cloud
   (table, objects, arms) cropped to the table -> the scene cloud;
3. executes the edited sequence (the Eq. 2 split) and scores every substep CALVIN-style;
4. records both arms' 13-d proprioception at the start of every keyframe step, the keyposes as
   7-d actions (a holding arm repeats its previous keypose), the motion mask, the executed TCP
   trajectory (dense), per-substep success, and a short mp4 (a frame every 2 simulated seconds,
   played 4x).

One offscreen GL context per process renders every rollout of that process (the stereo pair and
the video frames, each model with its own MuJoCo render context): creating a context costs more
than the frames of a rollout's video.

Rotations are recorded in the keyposes' own jaw convention: the executor may turn a symmetric
jaw half a turn about the approach axis (motion.executor.FLIP_Z); the recorded TCP rotations are
turned back, so that the same grasp reads the same in every rollout.

A rollout that fails is kept as a report (success False, the failing substep, the executor's
failures with keyframe index, arm and reason); the dataset uses the successful ones only.
Files in out_dir: rollout.json (RolloutResult), rollout.npz (RolloutArrays), rollout.mp4.
"""
from __future__ import annotations

import dataclasses
import io
import os
import threading
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr

from ..artifacts import atomic_write_bytes, atomic_write_text, rollout_partition_keys
from ..dataset import layout
from ..dataset.pointcloud import voxel_downsample
from ..dataset.writer import poses_to_actions, poses_to_states
from ..motion.executor import FLIP_Z, BimanualExecutor
from ..motion.keyposes import scene_frames
from ..perception.errors import PerceptionError
from ..perception.segmentation import GeometricSegmenter, StereoPair, object_targets, stereo_cloud
from ..spec.loader import LoadedTask
from ..spec.models import Pose2D, TaskSpec
from ..world.camera import calibration
from ..world.render import CAMERAS, RenderError, SceneRenderer
from ..world.robot import ARMS
from ..world.scene import build_scene
from . import ProliferationError, read_report
from .inject import WORLD, InjectedMotion, KeyposeIssue, SubstepReport, VideoRecorder, execute_scored, execution_issues

SCHEMA = "yoto.rollout/1"
RESULT_FILE = "rollout.json"
ARRAYS_FILE = "rollout.npz"
VIDEO_FILE = "rollout.mp4"
DENSE_EVERY_S = 0.02      # executed-trajectory sampling
VIDEO_EVERY_S = 2.0       # one frame per 2 simulated seconds: a 320x240 frame costs ~6 ms (llvmpipe, no MSAA)
VIDEO_FPS = 2.0           # played back 4x
VIDEO_SIZE = (320, 240)
SCENE_VOXEL_M = 0.005
SCENE_LABEL_M = 0.008     # a scene point this close to an object's observed point belongs to it
SCENE_MIN_HEIGHT_M = 0.005


# --------------------------------------------------------------------------- partitions

def parse_partition(spec: TaskSpec, key: str) -> tuple[dict[str, int], dict[str, str]]:
    """'g<i>-<j>...__<category>-<category>...' -> (grid index per object, category per object)."""
    if key not in set(rollout_partition_keys(spec)):
        raise ProliferationError(f"{key!r} is not a rollout partition of the task (artifacts.rollout_partition_keys)",
                                 task=spec.name, partition=key, reason="invalid_partition")
    grid_part, cat_part = key.split("__", 1)
    names = [o.name for o in spec.objects]
    grid = [int(g) for g in grid_part[1:].split("-")]
    cats = cat_part.split("-")
    return dict(zip(names, grid)), dict(zip(names, cats))


def _halton(i: int, base: int) -> float:
    f, r = 1.0, 0.0
    while i > 0:
        f /= base
        r += f * (i % base)
        i //= base
    return r


def partition_order(spec: TaskSpec) -> list[str]:
    """Every partition key, ordered so that any prefix spreads over the placement grid and the
    instances alike (a Halton sequence over (grid combination, instance combination)): the first n
    keys are the rollouts to run when only n are wanted (profile max_rollouts)."""
    keys = rollout_partition_keys(spec)
    G = 1
    for o in spec.objects:
        G *= len(spec.placement.objects[o.name].grid)
    C = len(keys) // G
    order, seen = [], set()
    i = 0
    while len(order) < len(keys) and i < 64 * len(keys):
        g, c = int(_halton(i, 2) * G), int(_halton(i, 3) * C)
        idx = g * C + c
        if idx not in seen:
            seen.add(idx)
            order.append(keys[idx])
        i += 1
    order += [k for j, k in enumerate(keys) if j not in seen]
    return order


def select_partitions(spec: TaskSpec, n: int | None = None) -> list[str]:
    """The first n keys of partition_order (all of them for None)."""
    order = partition_order(spec)
    return order if n is None else order[:max(0, int(n))]


# --------------------------------------------------------------------------- results

class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RolloutFailure(_Model):
    substep: str | None
    keyframe: int | None
    arm: str | None
    reason: str
    detail: str


class RolloutResult(_Model):
    """One auto-rollout (the rollouts asset, one partition)."""
    schema_: str = Field(SCHEMA, alias="schema")
    task: str
    partition: str
    instances: dict[str, str]
    instance_index: dict[str, int]
    grid: dict[str, int]
    poses: dict[str, tuple[float, float, float]] = Field(description="object -> (x, y, yaw_deg) on the table")
    success: bool
    length: int = Field(description="substeps passed in a row (CALVIN)")
    substeps: list[SubstepReport]
    failure: RolloutFailure | None = None
    issues: list[KeyposeIssue] = Field(default_factory=list)
    keyframe_count: int
    synchronous: bool
    motion_mask: list[tuple[int, int]]
    anchors: list[dict[str, str]] = Field(description="per keyframe and arm, the frame its keypose moved with")
    observation: dict = Field(default_factory=dict)
    sim_s: float = 0.0
    video: str | None = None
    arrays: str | None = ARRAYS_FILE
    timings: dict = Field(default_factory=dict, description="wall seconds per phase (not saved: they vary)")
    _arrays: "RolloutArrays | None" = PrivateAttr(None)  # the recorded arrays, in the process that ran it

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def summary(self) -> str:
        tail = "" if self.failure is None else f"; failed at {self.failure.substep or self.failure.reason}: " \
                                               f"{self.failure.detail[:160]}"
        return f"{self.task} {self.partition}: {self.length}/{len(self.substeps)} substeps{tail}"

    def save(self, out_dir: str | Path) -> Path:
        text = self.model_dump_json(by_alias=True, indent=1, exclude={"timings"})
        return atomic_write_text(Path(out_dir) / RESULT_FILE, text)

    @classmethod
    def load(cls, path: str | Path) -> "RolloutResult":
        data = read_report(path, RESULT_FILE, SCHEMA, "rollout")
        return cls.model_validate(data)


@dataclass
class RolloutArrays:
    """The recorded arrays of one rollout (rollout.npz). K keyframes, n objects, H dense samples."""
    object_points: np.ndarray    # (N, 3) float32 world, the observed object-only cloud
    object_labels: np.ndarray    # (N,) int8 object index (spec order)
    scene_points: np.ndarray     # (M, 3) float32 world, the whole stereo cloud on the table
    scene_labels: np.ndarray     # (M,) int8 object index, -1 for table / arms / anything else
    keyposes: np.ndarray         # (K, 2, 4, 4) float64 the edited keyposes (own jaw convention)
    grip: np.ndarray             # (K, 2) uint8 1 closed
    action: np.ndarray           # (K, 14) float32 layout data/action (holding arm repeats)
    action_poses: np.ndarray     # (K, 2, 4, 4) float64 the poses behind action
    action_anchor: np.ndarray    # (K, 2) int16 object index each action moves with, -1 world
    state: np.ndarray            # (K, 26) float32 layout data/state
    state_poses: np.ndarray      # (K, 2, 4, 4) float64 TCP at the start of each step (own convention)
    state_opening: np.ndarray    # (K, 2) float64 gripper opening (m)
    state_anchor: np.ndarray     # (K, 2) int16 object index each state moves with, -1 world
    moved: np.ndarray            # (K, 2) uint8 motion mask
    dense_poses: np.ndarray      # (H, 2, 4, 4) float64 executed TCP trajectory
    dense_grip: np.ndarray       # (H, 2) uint8
    dense_segment: np.ndarray    # (H,) int16 the keyframe each sample moves toward
    dense_progress: np.ndarray   # (H,) float32 0..1 within that keyframe's step
    q: np.ndarray                # (K, 2, 6) float64 commanded joint goals (NaN: arm not executed)
    flipped: np.ndarray          # (K, 2) uint8 the executor's jaw half-turn at each keyframe
    substep_passed: np.ndarray   # (S,) uint8
    object_poses: np.ndarray     # (n, 4, 4) float64 initial body pose of every object

    def to_npz_bytes(self) -> bytes:
        return npz_bytes({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    @classmethod
    def load(cls, path: str | Path) -> "RolloutArrays":
        p = Path(path)
        file = p / ARRAYS_FILE if p.is_dir() else p
        try:
            with np.load(file, allow_pickle=False) as z:
                return cls(**{f.name: z[f.name] for f in dataclasses.fields(cls)})
        except (OSError, KeyError, ValueError) as exc:
            raise ProliferationError(f"{file}: not a readable rollout array file ({exc})", reason="io") from exc


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An .npz archive with fixed timestamps and member order (np.savez stamps the current time,
    so the same arrays would not give the same bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.lib.format.write_array(b, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            z.writestr(info, b.getvalue())
    return buf.getvalue()


# --------------------------------------------------------------------------- keypose editing

def frame_edits(injected: InjectedMotion, frames_new: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per anchor frame, the world transform T_f_new . T_f_src^-1 that carries its keyposes."""
    out = {WORLD: np.eye(4)}
    for f, T_src in injected.anchors.items():
        if f not in frames_new:
            raise ProliferationError(f"anchor frame {f!r} is not in the rollout scene", task=injected.task,
                                     reason="missing_frame")
        out[f] = frames_new[f] @ np.linalg.inv(np.asarray(T_src, float))
    return out


def edit_keyposes(injected: InjectedMotion, edits: dict[str, np.ndarray]) -> np.ndarray:
    """(K, 2, 4, 4): every keypose carried by its anchor's transform E_g = T_g_new . T_g_src^-1.

    A carried keypose with a working frame f (inject.carry_levers) is also shifted by the change
    of the lever from f to the grasp frame g between the instances: the object, carried as it was
    grasped (P_k . P_grasp^-1), is moved by E_f^-1 . E_g in its grasp-time pose, so that f lands
    at E_g . T_f(k) -- where the teaching's working end was, moved with the grasp frame:
    P_k' = E_g . P_k . P_grasp^-1 . E_f^-1 . E_g . P_grasp. With the teaching's instance (or any
    rigid move of it) E_f = E_g and this is E_g . P_k."""
    src = injected.world_poses()
    P = src.copy()
    for k, kp in enumerate(injected.keyposes):
        for i, a in enumerate(ARMS):
            E = edits[kp[a].anchor]
            if kp[a].working_frame is not None and kp[a].grasp_keyframe is not None:
                G = src[kp[a].grasp_keyframe, i]
                lever = np.linalg.inv(edits[kp[a].working_frame]) @ E
                P[k, i] = E @ src[k, i] @ np.linalg.inv(G) @ lever @ G
            else:
                P[k, i] = E @ src[k, i]
    return P


def holding_actions(injected: InjectedMotion, poses: np.ndarray,
                    object_index: dict[str, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(poses (K,2,4,4), closed (K,2), anchor object (K,2)) of the layout's actions: an arm's own
    keypose where it executes one, else a repeat of its previous action (its home TCP, open,
    before its first)."""
    K = injected.keyframe_count
    out = np.zeros((K, 2, 4, 4))
    closed = np.zeros((K, 2), np.uint8)
    anchor = np.full((K, 2), -1, np.int16)
    for i, a in enumerate(ARMS):
        T, g, o = np.asarray(injected.home_tcp[a], float), 0, -1
        for k, kp in enumerate(injected.keyposes):
            if kp[a].executed:
                T, g = poses[k, i], int(kp[a].grip == "closed")
                o = object_index[kp[a].anchor.split("/", 1)[0]] if kp[a].anchor != WORLD else -1
            out[k, i], closed[k, i], anchor[k, i] = T, g, o
    return out, closed, anchor


# --------------------------------------------------------------------------- rendering

_GL: dict[tuple[int, int], object] = {}   # (process, thread) -> its offscreen GL context


def _gl_context(width: int, height: int):
    """The process's offscreen GL context (created on first use, kept for the process's life; a
    forked child, or another thread, makes its own: a context is current in one thread only)."""
    key = (os.getpid(), threading.get_ident())
    ctx = _GL.get(key)
    if ctx is None:
        from mujoco import gl_context
        if gl_context.GLContext is None:
            raise RenderError(f"no offscreen GL backend (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}); set "
                              f"MUJOCO_GL=egl before anything imports mujoco")
        try:
            ctx = gl_context.GLContext(width, height)
        except Exception as exc:  # the message depends on the backend
            raise RenderError(f"cannot create an offscreen GL context with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
                              f"({exc}); install libegl1/libegl-mesa0 (scripts/install_system_deps.sh)") from exc
        _GL[key] = ctx
    ctx.make_current()
    return ctx


def warm_up_rendering(width: int = 640, height: int = 480) -> None:
    """Create the process's GL context now (a worker pool's initializer: the first context and
    shader compilation cost ~0.3 s)."""
    _gl_context(width, height)


class RolloutCamera:
    """Renders one scene's cameras at any size up to the model's offscreen buffer, in the process's
    shared GL context (what world.render.SceneRenderer does with one GL context per image size:
    the same scene update, render and readback, so the same pixels). close() frees the model's
    render context, not the GL context."""

    def __init__(self, scene):
        self.model = scene.model
        cam = scene.task.workcell.camera
        self.width, self.height = int(cam.width), int(cam.height)
        self.gl = _gl_context(self.width, self.height)
        self.ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        # the video's frames without multisampling: llvmpipe resolves 4x MSAA in software, 2.5x the
        # frame's cost (320x240: 16.5 -> 6.4 CPU ms); the stereo pair keeps the demo video's pixels
        samples = int(self.model.vis.quality.offsamples)
        self.model.vis.quality.offsamples = 0
        try:
            self.fast_ctx = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        finally:
            self.model.vis.quality.offsamples = samples
        self.scene = mujoco.MjvScene(self.model, maxgeom=10000)
        self.option = mujoco.MjvOption()
        self.option.sitegroup[:] = 0      # geoms only, as a real camera sees (SceneRenderer's option)
        self.cameras = {}
        for name, mj_name in CAMERAS.items():
            cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, mj_name)
            if cid < 0:
                raise RenderError(f"the model has no camera {mj_name!r}; build it with world.scene.build_scene")
            c = mujoco.MjvCamera()
            c.type = mujoco.mjtCamera.mjCAMERA_FIXED
            c.fixedcamid = cid
            self.cameras[name] = self.cameras[mj_name] = c

    def rgb(self, data: mujoco.MjData, camera: str = "left", width: int | None = None,
            height: int | None = None, antialias: bool = True) -> np.ndarray:
        """The camera's image; antialias=False renders without the model's multisampling (a video
        frame: faster, jaggier edges)."""
        w, h = int(width or self.width), int(height or self.height)
        if w > self.model.vis.global_.offwidth or h > self.model.vis.global_.offheight:
            raise RenderError(f"image size {w}x{h} exceeds the model's offscreen buffer")
        if self.ctx is None:
            raise RenderError("render after close")
        ctx = self.ctx if antialias else self.fast_ctx
        self.gl.make_current()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, ctx)   # its own framebuffer
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.cameras[camera],
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        rect = mujoco.MjrRect(0, 0, w, h)
        mujoco.mjr_render(rect, self.scene, ctx)
        out = np.empty((h, w, 3), np.uint8)
        mujoco.mjr_readPixels(out, None, rect, ctx)
        return np.flipud(out).copy()

    def close(self) -> None:
        if self.ctx is not None:
            self.gl.make_current()
            self.ctx.free()
            self.fast_ctx.free()
            self.ctx = self.fast_ctx = None


class _Video(VideoRecorder):
    """inject.VideoRecorder's frames and mp4, rendered by a RolloutCamera."""

    def __init__(self, camera: RolloutCamera, width: int, height: int):
        self.camera, self.size = camera, (min(width, camera.width), min(height, camera.height))
        self.renderer = _NoRenderer()
        self.frames: list[np.ndarray] = []

    def __call__(self, step: int, data: mujoco.MjData) -> None:
        self.frames.append(self.camera.rgb(data, "left", *self.size, antialias=False))


class _NoRenderer:
    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- observation

def rollout_targets(task: LoadedTask, instances: dict[str, str], poses: dict[str, Pose2D]):
    """The segmentation targets at this rollout's placement and instances (task facts)."""
    return [dataclasses.replace(t, xy=(float(poses[t.name].xy[0]), float(poses[t.name].xy[1])),
                                yaw_deg=float(poses[t.name].yaw_deg))
            for t in object_targets(task, instances)]


def observe_initial(task: LoadedTask, scene, data: mujoco.MjData, instances: dict[str, str],
                    poses: dict[str, Pose2D], renderer: "SceneRenderer | RolloutCamera | None" = None):
    """(object points, object labels, scene points, scene labels, diagnostics) of the initial
    state as the binocular camera sees it."""
    from scipy.spatial import cKDTree

    cell = task.workcell
    own = renderer is None
    renderer = renderer or SceneRenderer.for_scene(scene)
    try:
        left, right = renderer.rgb(data, "left"), renderer.rgb(data, "right")
    finally:
        if own:
            renderer.close()
    pair = StereoPair(left, right, calibration(cell.camera), 0, f"rollout {scene.task.name}")
    segmenter = GeometricSegmenter()
    stereo = stereo_cloud(pair, segmenter.params.stereo)
    seg = segmenter.segment(pair, rollout_targets(task, instances, poses), cloud=stereo)
    names = [o.name for o in task.spec.objects]
    pts = [np.asarray(seg.objects[n], np.float32) for n in names]
    labels = np.concatenate([np.full(len(p), i, np.int8) for i, p in enumerate(pts)])
    obj_pts = np.concatenate(pts)
    cloud = stereo[0]
    tx, ty = cell.table.size_m
    keep = (np.abs(cloud[:, 0]) <= tx / 2) & (np.abs(cloud[:, 1]) <= ty / 2) & (cloud[:, 2] > -0.01) & (
        cloud[:, 2] < 0.7)
    cloud = cloud[keep]
    cloud = cloud[voxel_downsample(cloud, SCENE_VOXEL_M)].astype(np.float32)
    dist, idx = cKDTree(obj_pts).query(cloud, k=1)
    scene_labels = np.where((dist <= SCENE_LABEL_M) & (cloud[:, 2] > SCENE_MIN_HEIGHT_M), labels[idx], -1)
    diag = {"object_points": {n: int(len(p)) for n, p in zip(names, pts)}, "scene_points": int(len(cloud)),
            "segmentation": {k: v for k, v in seg.diagnostics.items() if not isinstance(v, list)}}
    return obj_pts, labels, cloud, scene_labels.astype(np.int8), diag


# --------------------------------------------------------------------------- recording

class _Recorder:
    """Per physics frame callback: the executed TCP trajectory, video frames; per keyframe: the
    state after it settled."""

    def __init__(self, scene, video: VideoRecorder | None, video_every: int):
        m = scene.model
        self.tcp = {a: m.site(f"{a}/tcp").id for a in ARMS}
        self._tcp_sites = [self.tcp[a] for a in ARMS]
        self._eye2 = np.tile(np.eye(4), (2, 1, 1))
        self.fingers = {a: [m.jnt_qposadr[m.joint(f"{a}/finger_{s}").id] for s in ("left", "right")] for a in ARMS}
        self.grip_act = scene.gripper_actuator
        self.half_open = 0.5 * scene.task.workcell.robot.gripper.max_opening_m
        self.video, self.video_every = video, video_every
        self.segment = 0
        self.t: list[float] = []
        self.poses: list[np.ndarray] = []
        self.grips: list[tuple[int, int]] = []
        self.segments: list[int] = []
        self.states: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.segment_end: dict[int, float] = {}

    def tcp_poses(self, d: mujoco.MjData) -> np.ndarray:
        T = self._eye2.copy()
        for i, site in enumerate(self._tcp_sites):
            T[i, :3, :3] = d.site_xmat[site].reshape(3, 3)
            T[i, :3, 3] = d.site_xpos[site]
        return T

    def openings(self, d: mujoco.MjData) -> np.ndarray:
        return np.array([float(d.qpos[self.fingers[a]].sum()) for a in ARMS])

    def on_frame(self, step: int, d: mujoco.MjData) -> None:
        self.t.append(float(d.time))
        self.poses.append(self.tcp_poses(d))
        self.grips.append(tuple(int(d.ctrl[self.grip_act[a]] < self.half_open) for a in ARMS))
        self.segments.append(self.segment)
        if self.video is not None and step % self.video_every == 0:
            self.video(step, d)

    def on_keyframe(self, k: int, d: mujoco.MjData) -> None:
        self.states[k] = (self.tcp_poses(d), self.openings(d))
        self.segment_end[k] = float(d.time)
        self.segment = k + 1


def resample_dense(rec: _Recorder, flips: np.ndarray, H: int) -> tuple[np.ndarray, ...]:
    """The executed trajectory at H evenly spaced times (nearest recorded sample), rotations in
    the keyposes' jaw convention; the keyframe each sample moves toward and its progress."""
    if not rec.t:
        return (np.tile(np.eye(4), (H, 2, 1, 1)), np.zeros((H, 2), np.uint8), np.zeros(H, np.int16),
                np.zeros(H, np.float32))
    t = np.asarray(rec.t)
    pick = np.clip(np.searchsorted(t, np.linspace(t[0], t[-1], H)), 0, len(t) - 1)
    poses = np.stack([rec.poses[j] for j in pick])
    grips = np.asarray([rec.grips[j] for j in pick], np.uint8)
    seg = np.asarray([rec.segments[j] for j in pick], np.int16)
    K = flips.shape[0]
    starts = {k: (rec.segment_end.get(k - 1, t[0]) if k else t[0]) for k in range(K + 1)}
    prog = np.zeros(H, np.float32)
    for h, j in enumerate(pick):
        k = int(seg[h])
        t0, t1 = starts.get(k, t[0]), rec.segment_end.get(k, t[-1])
        prog[h] = float(np.clip((t[j] - t0) / max(t1 - t0, 1e-9), 0.0, 1.0))
        kk = min(k, K - 1)
        for i in range(2):
            if flips[kk, i]:
                poses[h, i] = poses[h, i] @ FLIP_Z
    return poses, grips, np.minimum(seg, K - 1).astype(np.int16), prog


def flip_states(injected: InjectedMotion, reports: dict) -> np.ndarray:
    """(K, 2): the jaw half-turn each arm has after keyframe k (kept while it holds its pose)."""
    K = injected.keyframe_count
    out = np.zeros((K, 2), np.uint8)
    cur = [0, 0]
    for k in range(K):
        rep = reports.get(k)
        for i, a in enumerate(ARMS):
            if rep is not None and a in rep.jaw_flipped:
                cur[i] = int(bool(rep.jaw_flipped[a]))
            out[k, i] = cur[i]
    return out


# --------------------------------------------------------------------------- the stage

def run_rollout(task: LoadedTask, injected: InjectedMotion, partition_key: str,
                out_dir: str | Path | None = None, *, video: bool = True) -> RolloutResult:
    """One auto-rollout of a partition (module docstring). Writes rollout.json / .npz / .mp4 into
    out_dir when given."""
    spec = task.spec
    grid, instances = parse_partition(spec, partition_key)
    poses = {n: spec.placement.objects[n].grid[grid[n]] for n in grid}
    return execute_rollout(task, injected, instances, poses, out_dir, partition=partition_key, grid=grid,
                           video=video)


def execute_rollout(task: LoadedTask, injected: InjectedMotion, instances: dict[str, str],
                    poses: dict[str, Pose2D], out_dir: str | Path | None = None, *, partition: str = "custom",
                    grid: dict[str, int] | None = None, video: bool = True) -> RolloutResult:
    """A rollout with the objects as the given instances at the given table poses (run_rollout's
    body; also what re-executes an augmented placement)."""
    spec = task.spec
    partition_key = partition
    if injected.task != spec.name:
        raise ProliferationError(f"the injected motion is of task {injected.task!r}", task=spec.name,
                                 partition=partition_key, reason="invalid_input")
    if not injected.passed:
        raise ProliferationError(f"the injected motion did not pass its replay ({injected.summary()}); "
                                 f"rollouts start from a verified motion", task=spec.name, partition=partition_key,
                                 reason="unverified_motion")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    names = [o.name for o in spec.objects]
    object_index = {n: i for i, n in enumerate(names)}
    grid = grid or {n: -1 for n in names}
    inst_index = {o.name: [i.category for i in o.instances].index(instances[o.name]) for o in spec.objects}
    scene = build_scene(task, instances, poses)
    data = scene.make_data()
    frames_new = scene_frames(scene, data)
    edits = frame_edits(injected, frames_new)
    keyposes = edit_keyposes(injected, edits)
    timings["build_s"] = time.perf_counter() - t0

    tc = time.perf_counter()
    camera = RolloutCamera(scene)
    timings["camera_s"] = time.perf_counter() - tc
    try:
        return _execute(task, injected, instances, poses, out_dir, partition_key, grid, video, spec, timings, t0,
                        names, object_index, inst_index, scene, data, frames_new, keyposes, camera)
    finally:
        camera.close()


def _execute(task, injected, instances, poses, out_dir, partition_key, grid, video, spec, timings, t0, names,
             object_index, inst_index, scene, data, frames_new, keyposes, camera) -> RolloutResult:
    t1 = time.perf_counter()
    observation: dict = {}
    obs = None
    failure: RolloutFailure | None = None
    try:
        obs = observe_initial(task, scene, data, instances, poses, renderer=camera)
        observation = obs[4]
    except PerceptionError as exc:
        failure = RolloutFailure(substep=None, keyframe=None, arm=None, reason="observation", detail=str(exc))
    timings["observe_s"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    dt = float(scene.model.opt.timestep)
    dense_every = max(1, int(round(DENSE_EVERY_S / dt)))
    video_every = max(dense_every, int(round(VIDEO_EVERY_S / dt / dense_every)) * dense_every)
    recorder_video = _Video(camera, *VIDEO_SIZE) if video and out_dir is not None else None
    rec = _Recorder(scene, recorder_video, video_every)
    state0 = (rec.tcp_poses(data), rec.openings(data))
    executor = BimanualExecutor(scene, virtual_floor=True)
    result, substeps = execute_scored(task, scene, injected.bimanual_keyframes(keyposes), data,
                                      on_frame=rec.on_frame, frame_every=dense_every, on_keyframe=rec.on_keyframe,
                                      executor=executor)
    for k, a, _ in result.raised:   # the arrays record what was executed
        keyposes[k, ARMS.index(a)] = result.executed[k].targets[a].pose
    timings["execute_s"] = time.perf_counter() - t2
    issues = execution_issues(result, substeps, spec.substeps)
    length = 0
    for s in substeps:
        if not s.passed:
            break
        length += 1
    success = failure is None and result.completed and length == len(substeps)
    if failure is None and not success:
        first_sub = next((s for s in substeps if not s.passed), None)
        first = issues[0] if issues else None
        failure = RolloutFailure(substep=first_sub.name if first_sub else None,
                                 keyframe=first.keyframe if first else (first_sub.end_keyframe - 1 if first_sub else None),
                                 arm=first.arm if first else None, reason=first.reason if first else "substep_failed",
                                 detail=first.detail if first else (first_sub.detail if first_sub else "incomplete"))

    # ---- arrays
    K = injected.keyframe_count
    reports = {r.index: r for r in result.keyframes}
    flips = flip_states(injected, reports)
    act_poses, act_closed, act_anchor = holding_actions(injected, keyposes, object_index)
    state_poses = np.full((K, 2, 4, 4), np.nan)
    state_open = np.full((K, 2), np.nan)
    state_anchor = np.full((K, 2), -1, np.int16)
    for k in range(K):
        src = state0 if k == 0 else rec.states.get(k - 1)
        if src is None:
            continue
        Tk, ok = src[0].copy(), src[1]
        if k:
            for i in range(2):
                if flips[k - 1, i]:
                    Tk[i] = Tk[i] @ FLIP_Z
                state_anchor[k, i] = act_anchor[k - 1, i]
        state_poses[k], state_open[k] = Tk, ok
    action = np.concatenate([poses_to_actions(act_poses[:, i], act_closed[:, i]) for i in range(2)], axis=1)
    state = np.concatenate([poses_to_states(state_poses[:, i], state_open[:, i]) for i in range(2)], axis=1)
    d_poses, d_grip, d_seg, d_prog = resample_dense(rec, flips, layout.DENSE_HORIZON)
    q = np.full((K, 2, 6), np.nan)
    for k, r in reports.items():
        for i, a in enumerate(ARMS):
            if a in r.q_target:
                q[k, i] = r.q_target[a]
    grip = np.array([[int(kp[a].grip == "closed") for a in ARMS] for kp in injected.keyposes], np.uint8)
    obj_poses = np.stack([frames_new[f"{n}/body"] for n in names])
    empty3 = np.zeros((0, 3), np.float32)
    arrays = RolloutArrays(
        object_points=obs[0] if obs else empty3, object_labels=obs[1] if obs else np.zeros(0, np.int8),
        scene_points=obs[2] if obs else empty3, scene_labels=obs[3] if obs else np.zeros(0, np.int8),
        keyposes=keyposes, grip=grip, action=action.astype(np.float32), action_poses=act_poses,
        action_anchor=act_anchor, state=state.astype(np.float32), state_poses=state_poses,
        state_opening=state_open, state_anchor=state_anchor,
        moved=np.asarray(injected.motion_mask, np.uint8).reshape(K, 2), dense_poses=d_poses, dense_grip=d_grip,
        dense_segment=d_seg, dense_progress=d_prog, q=q, flipped=flips,
        substep_passed=np.array([int(s.passed) for s in substeps], np.uint8), object_poses=obj_poses)

    video_name = None
    if out_dir is not None:
        out = Path(out_dir)
        t3 = time.perf_counter()
        atomic_write_bytes(out / ARRAYS_FILE, arrays.to_npz_bytes())
        if recorder_video is not None and recorder_video.write(out / VIDEO_FILE, VIDEO_FPS) is not None:
            video_name = VIDEO_FILE
        timings["write_s"] = time.perf_counter() - t3
    timings["total_s"] = time.perf_counter() - t0
    res = RolloutResult(
        task=spec.name, partition=partition_key, instances=instances, instance_index=inst_index, grid=grid,
        poses={n: (float(p.xy[0]), float(p.xy[1]), float(p.yaw_deg)) for n, p in poses.items()},
        success=success, length=length, substeps=substeps, failure=failure, issues=issues, keyframe_count=K,
        synchronous=spec.synchronous, motion_mask=[tuple(m) for m in injected.motion_mask],
        anchors=[{a: kp[a].anchor for a in ARMS} for kp in injected.keyposes], observation=observation,
        sim_s=round(result.sim_time_s, 4), video=video_name, arrays=ARRAYS_FILE if out_dir is not None else None,
        timings={k: round(v, 4) for k, v in timings.items()})
    if out_dir is not None:
        res.save(out_dir)
    res._arrays = arrays  # in-process callers need not read the file back
    return res


def rollout_arrays(result: RolloutResult, out_dir: str | Path | None = None) -> RolloutArrays:
    """The arrays of a rollout: from its folder when given, else from this process's run."""
    if out_dir is not None:
        return RolloutArrays.load(out_dir)
    if result._arrays is not None:
        return result._arrays
    raise ProliferationError(f"no arrays for rollout {result.partition}: give its folder", task=result.task,
                             partition=result.partition, reason="io")


__all__ = ["RolloutArrays", "RolloutFailure", "RolloutResult", "edit_keyposes", "frame_edits", "holding_actions",
           "execute_rollout", "npz_bytes", "observe_initial", "parse_partition", "partition_order", "rollout_arrays", "run_rollout",
           "select_partitions", "ARRAYS_FILE", "RESULT_FILE", "VIDEO_FILE"]


def rollout_folders(folder: str | Path) -> list[Path]:
    """The partition folders under a rollouts asset folder that hold a recorded rollout, in key order."""
    root = Path(folder)
    return sorted(p for p in root.iterdir() if (p / RESULT_FILE).is_file()) if root.is_dir() else []

"""Render a synthetic human demonstration of a task's teaching script.

The task's workcell without the robot arms (removed from a copy of the scene's MJCF), two gloved
hands (hand_model.py; mocap bodies, visual only) following the teaching keyframes
(timeline.py), the objects responding to them (interaction.py), filmed by the workcell's
binocular camera at its size and frame rate and written as left.mp4 / right.mp4 (libx264 4:4:4,
CRF 10, one thread, bit-exact flags: the same spec gives the same bytes), calibration.json
(world.camera.calibration of the workcell camera) and groundtruth.json (ISSUE3 contract; extra
fields: per-marker visibility, the part a hand holds or pushes, object joint values, poses of
loose parts such as a lid or a cap). Everything is written into a temporary sibling of the output
folder that is renamed into place at the end; an interrupted render leaves nothing (and the
previous folder, if any, intact). The frame rate is the workcell camera's (the contract's 20 fps)
unless fps= is given; the teaching's own fps field is not used.

Marker visibility in the left view: the marker centre projects inside the image and at least 3 of
7 rays from the left camera (to the marker's centre and to six points at 0.7 radius on its
silhouette disk) meet that marker first (mj_multiRay over the rendered geom groups: the geometric
form of a depth-buffer test over the marker's pixels). A hand is visible_left when at least
VISIBLE_MIN_MARKERS of its six markers are.
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import json  # noqa: E402
import shutil  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ..motion.errors import MotionError  # noqa: E402
from ..motion.keyposes import teaching_keyframes  # noqa: E402
from ..spec.loader import LoadedTask  # noqa: E402
from ..world.camera import calibration as camera_calibration  # noqa: E402
from ..world.render import SceneRenderer  # noqa: E402
from ..world.robot import ARMS  # noqa: E402
from ..world.scene import Scene, SceneBuildError, build_scene  # noqa: E402
from ..world.state import frame_pose, joint_value, object_joints  # noqa: E402
from . import glove  # noqa: E402
from .errors import DemoError  # noqa: E402
from .hand_model import (CLOSED_EMPTY, HANDS, OPEN, HandGeometry, HandShape, grasp_shape, hand_assets,  # noqa: E402
                         hand_mjcf)
from .ingest import CALIBRATION_FILE, GROUNDTRUTH_FILE, RawVideo, commit_folder, load_raw_video, temp_sibling  # noqa: E402
from .interaction import ObjectWorld  # noqa: E402
from .timeline import HandTimeline  # noqa: E402

CRF = 10
PIX_FMT = "yuv444p"
SETTLE_S = 0.3
VISIBLE_MIN_MARKERS = 4
VISIBLE_RAYS = 3          # of 7 rays per marker
DISK_FRACTION = 0.7
RENDER_GEOM_GROUPS = np.array([1, 1, 1, 0, 0, 0], np.uint8)   # the groups the SceneRenderer draws
Progress = Callable[[int, int], None]


def ffmpeg_params() -> list[str]:
    return ["-crf", str(CRF), "-preset", "medium", "-threads", "1", "-x264-params", "threads=1",
            "-fflags", "+bitexact", "-flags:v", "+bitexact", "-map_metadata", "-1", "-movflags", "+faststart"]


def open_writer(path: Path, width: int, height: int, fps: float):
    gen = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                      pix_fmt_out=PIX_FMT, quality=None, bitrate=None, macro_block_size=1,
                                      ffmpeg_log_level="error", output_params=ffmpeg_params())
    gen.send(None)
    return gen


# --------------------------------------------------------------------------- the demo model

def probe_half_sizes(gripper) -> tuple[float, float, float]:
    """Half sizes of one robot finger (x: width, y: thickness along the jaw, z: length)."""
    return gripper.finger_width_m / 2, gripper.finger_thickness_m / 2, gripper.finger_length_m / 2


def demo_model_xml(scene: Scene) -> str:
    """The scene's MJCF without the robot arms, plus the two gloved hands."""
    root = ET.fromstring(scene.xml)
    prefixes = tuple(f"{a}/" for a in ARMS)
    world = root.find("worldbody")
    if world is None:
        raise DemoError(f"{scene.task.path}: the scene has no worldbody")
    for child in list(world):
        if child.tag == "body" and child.get("name", "").startswith(prefixes):
            world.remove(child)
    for section in ("tendon", "equality", "contact", "actuator", "sensor"):
        el = root.find(section)
        if el is None:
            continue
        for child in list(el):
            if any(str(v).startswith(prefixes) for v in child.attrib.values()):
                el.remove(child)
    # the demonstration carries objects by writing their poses, which sleeping trees (the workcell's
    # physics.sleep) do not follow: nothing sleeps here
    for flag in root.iter("flag"):
        flag.set("sleep", "disable")
    probe = probe_half_sizes(scene.task.workcell.robot.gripper)
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    for hand in HANDS:
        for material in hand_assets(hand):
            asset.append(ET.fromstring(material))
        world.append(ET.fromstring(hand_mjcf(hand, probe)))
    return ET.tostring(root, encoding="unicode")


@dataclass
class ShapeAnimation:
    start: float
    shape_from: HandShape
    shape_to: HandShape
    open_from: float
    open_to: float
    ramp: float

    def at(self, t: float) -> tuple[HandShape, float]:
        s = 1.0 if self.ramp <= 0 else min(max((t - self.start) / self.ramp, 0.0), 1.0)
        s = s * s * (3 - 2 * s)
        return self.shape_from.lerp(self.shape_to, s), self.open_from + s * (self.open_to - self.open_from)


def _round(a, nd: int = 6):
    return np.round(np.asarray(a, float), nd).tolist()


# --------------------------------------------------------------------------- simulation

class DemoSimulation:
    """The demonstration scene of a task and its frame-by-frame evolution (no rendering): iterate
    frames() to advance it; after each yield `data` holds frame f's state and record(f) gives
    its ground truth."""

    def __init__(self, task: LoadedTask, *, fps: float | None = None, keyframes: int | None = None):
        self.task = task
        cam = task.workcell.camera
        self.fps = float(fps or cam.fps)
        if not self.fps > 0:
            raise DemoError(f"{task.path}: fps must be positive, got {fps}")
        try:
            self.scene = build_scene(task)
            kfs = teaching_keyframes(self.scene)
        except (SceneBuildError, MotionError) as exc:
            raise DemoError(f"{task.path}: cannot set up the demonstration: {exc}", file=str(task.path)) from exc
        if keyframes is not None:
            if keyframes < 1:
                raise DemoError(f"{task.path}: keyframes={keyframes}: render at least one keyframe")
            kfs = kfs[:keyframes]
        self.keyframes = kfs
        try:
            self.timeline = HandTimeline(kfs, task.spec.teaching.hold_s, self.fps)
        except ValueError as exc:
            raise DemoError(f"{task.path}: teaching: {exc}", file=str(task.path), field="teaching") from None
        try:
            self.model = mujoco.MjModel.from_xml_string(demo_model_xml(self.scene))
        except ValueError as exc:
            raise DemoError(f"{task.path}: the demonstration scene does not compile: {exc}",
                            file=str(task.path)) from None
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetData(self.model, self.data)
        g = task.workcell.robot.gripper
        self.gripper = g
        self.geoms = {h: HandGeometry(self.model, h, probe_half_sizes(g), g.tcp_depth_m, np.asarray(cam.position))
                      for h in HANDS}
        self.anim = {h: ShapeAnimation(0.0, OPEN, OPEN, g.max_opening_m, g.max_opening_m, 0.0) for h in HANDS}
        self.ramp = float(np.clip(0.7 * task.spec.teaching.hold_s, 0.2, 0.4))
        self.world = ObjectWorld(self.model, self.data, self.scene, self.geoms, self.fps)
        self.calibration = camera_calibration(cam)
        self.cam_left = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam_left")
        particles = {n for o in self.scene.objects.values() for n in o.particle_bodies}
        self.joint_names = [j for j in object_joints(self.model)
                            if mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY,
                                                 int(self.model.jnt_bodyid[self.model.joint(j).id])) not in particles]
        self.object_names = [o.name for o in task.spec.objects]

    @property
    def n_frames(self) -> int:
        return self.timeline.n_frames

    def _pose_hands(self, t: float) -> dict[str, np.ndarray]:
        poses = {h: self.timeline.pose(h, t) for h in HANDS}
        for h in HANDS:
            self.geoms[h].set_shape(*self.anim[h].at(t), poses[h])
        return poses

    def _grip_event(self, e, t: float) -> None:
        m, d, g = self.model, self.data, self.gripper
        shape_now, open_now = self.anim[e.hand].at(t)
        T = self.world.tcp_pose(d, e.hand)
        if e.grip == "closed":
            self.geoms[e.hand].set_shape(shape_now, 0.0, T)   # contact is tested with the closed fingers
            mujoco.mj_kinematics(m, d)
            unit = self.world.grasp(e.hand, self.keyframes[e.keyframe].targets[e.hand].ref)
            to = grasp_shape(*self.world.grasp_extent(e.hand, unit)) if unit is not None else CLOSED_EMPTY
            self.anim[e.hand] = ShapeAnimation(t, shape_now, to, open_now, 0.0, self.ramp)
        else:
            self.world.release(e.hand)
            self.anim[e.hand] = ShapeAnimation(t, shape_now, OPEN, open_now, g.max_opening_m, self.ramp)
        self.geoms[e.hand].set_shape(*self.anim[e.hand].at(t), T)

    def frames(self):
        """Advance frame by frame; yields the frame index with self.data at that frame."""
        m, d = self.model, self.data
        poses = self._pose_hands(0.0)
        for h in HANDS:
            self.geoms[h].set_pose(d, poses[h])
        mujoco.mj_forward(m, d)
        self.world.settle(SETTLE_S)
        for f in range(self.n_frames):
            t = self.timeline.time(f)
            if f > 0:
                self.world.advance(self._pose_hands(t))
            for e in self.timeline.events_at(f):
                self._grip_event(e, t)
            self.world.update_squeezes({h: self.timeline.grip(h, f) == "closed" for h in HANDS})
            mujoco.mj_forward(m, d)
            yield f

    def record(self, f: int) -> dict:
        return _frame_record(self.model, self.data, self.world, self.geoms, self.timeline, f,
                             self.timeline.time(f), self.calibration, self.cam_left, self.object_names,
                             self.joint_names)

    def groundtruth(self, frames: list[dict]) -> dict:
        cam = self.task.workcell.camera
        tl = self.timeline
        return {
            "task": self.task.name,
            "spec_hash": self.task.spec_hash,
            "fps": self.fps,
            "n_frames": len(frames),
            "image_size": [cam.width, cam.height],
            "markers": list(glove.MARKERS),
            "hand_to_tcp": [list(r) for r in glove.HAND_TO_TCP],
            "frames": frames,
            "keyframes": [{"index": k, "frame": fr, "t": tl.keyframe_times[k], "arms": self.keyframes[k].arms}
                          for k, fr in enumerate(tl.keyframe_frames)],
        }


# --------------------------------------------------------------------------- render

def render_synthetic_demo(task: LoadedTask, out_dir: str | Path, *, fps: float | None = None,
                          progress: Progress | None = None, keyframes: int | None = None) -> RawVideo:
    """Render the task's teaching as a binocular video of two gloved hands into out_dir (replaced
    atomically). fps defaults to the workcell camera's; keyframes limits the clip to the first N
    teaching keyframes (short clips for tests). Returns the validated RawVideo."""
    out = Path(out_dir)
    cam = task.workcell.camera
    sim = DemoSimulation(task, fps=fps, keyframes=keyframes)
    n = sim.n_frames
    frames_gt: list[dict] = []
    tmp = temp_sibling(out)
    writers = []
    renderer = None
    try:
        writers = [open_writer(tmp / f"{s}.mp4", cam.width, cam.height, sim.fps) for s in ("left", "right")]
        renderer = SceneRenderer(sim.model, cam.width, cam.height)
        for f in sim.frames():
            frames_gt.append(sim.record(f))
            for w, which in zip(writers, ("left", "right")):
                w.send(np.ascontiguousarray(renderer.rgb(sim.data, which)))
            if progress is not None:
                progress(f + 1, n)
        for w in writers:
            w.close()
        writers = []
        (tmp / GROUNDTRUTH_FILE).write_text(json.dumps(sim.groundtruth(frames_gt), separators=(",", ":")))
        (tmp / CALIBRATION_FILE).write_text(sim.calibration.to_json())
        commit_folder(tmp, out)
    except BaseException:
        for w in writers:
            try:
                w.close()
            except Exception:
                pass
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if renderer is not None:
            renderer.close()
    return load_raw_video(out)


def marker_visibility(model, data, cam_pos: np.ndarray, calib, markers: dict[str, np.ndarray],
                      marker_geoms: dict[str, int]) -> dict[str, bool]:
    """Per marker: its centre projects inside the left image and at least VISIBLE_RAYS of the rays
    from the camera to its centre and to six points of its silhouette disk meet it first."""
    T_cw = calib.T_world_camera
    names = list(markers)
    pts = np.array([markers[n] for n in names])
    pc = (pts - T_cw[:3, 3]) @ T_cw[:3, :3]
    uvw = pc @ calib.K_left.T
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    in_image = (pc[:, 2] > 0.01) & (u >= 0) & (u <= calib.width - 1) & (v >= 0) & (v <= calib.height - 1)
    rays = []
    for p in pts:
        view = p - cam_pos
        view /= np.linalg.norm(view)
        a = np.cross(view, [0.0, 0.0, 1.0])
        a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.array([1.0, 0.0, 0.0])
        b = np.cross(view, a)
        targets = [p] + [p + DISK_FRACTION * glove.MARKER_RADIUS_M * (np.cos(th) * a + np.sin(th) * b)
                         for th in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
        for q in targets:
            d = q - cam_pos
            rays.append(d / np.linalg.norm(d))
    vec = np.ascontiguousarray(np.array(rays).ravel())
    n = len(rays)
    geomid = np.zeros(n, np.int32)
    dist = np.zeros(n)
    mujoco.mj_multiRay(model, data, np.ascontiguousarray(cam_pos, dtype=float), vec, RENDER_GEOM_GROUPS, 1, -1,
                       geomid, dist, None, n, 10.0)
    hits = geomid.reshape(len(names), 7)
    return {nm: bool(in_image[i] and np.sum(hits[i] == marker_geoms[nm]) >= VISIBLE_RAYS)
            for i, nm in enumerate(names)}


def _frame_record(model, data, world: ObjectWorld, geoms: dict[str, HandGeometry], timeline: HandTimeline,
                  f: int, t: float, calib, cam_left: int, objects: list[str], joints: list[str]) -> dict:
    cam_pos = data.cam_xpos[cam_left].copy()
    hands = {}
    for h in HANDS:
        T = world.tcp_pose(data, h)
        markers = geoms[h].markers_world(T)
        visible = marker_visibility(model, data, cam_pos, calib, markers, geoms[h].marker_geoms)
        unit = world.holding(h)
        hands[h] = {
            "markers": {mk: _round(p) for mk, p in markers.items()},
            "center": _round(T[:3, 3]),
            "rotation": _round(T[:3, :3]),
            "grip": timeline.grip(h, f),
            "holding": world.units[unit].obj if unit is not None else None,
            "visible_left": sum(visible.values()) >= VISIBLE_MIN_MARKERS,
            "markers_visible_left": visible,
            "holding_part": world.units[unit].name if unit is not None else None,
            "pushing": world.units[world.pushing[h]].name if h in world.pushing else None,
        }
    return {
        "t": round(t, 6),
        "hands": hands,
        "objects": {o: _round(frame_pose(model, data, o)) for o in objects},
        "parts": {u.name: _round(world.body_pose(data, u.body)) for u in world.units.values()
                  if u.kind == "free" and u.name != u.obj},
        "joints": {j: round(joint_value(model, data, j), 6) for j in joints},
    }


def make_raw_video(task: LoadedTask, out_dir: str | Path, *, fps: float | None = None,
                   progress: Progress | None = None) -> RawVideo:
    """The raw_video asset: the recorded demonstration the YAML names (validated and copied), or
    else a synthetic one rendered from its teaching."""
    from .ingest import ingest_recorded
    if task.spec.demonstration is not None:
        return ingest_recorded(task, out_dir)
    return render_synthetic_demo(task, out_dir, fps=fps, progress=progress)

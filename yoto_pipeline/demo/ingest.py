"""The raw_video asset: a binocular recording (left and right videos, calibration JSON), synthetic
or recorded, validated and readable frame by frame.

Folder layout (ISSUE3 contract): left.mp4, right.mp4 (same frame count and rate, the size of the
calibration's image_size), calibration.json (StereoCalibration.to_json() format) and, for
synthetic demonstrations only, groundtruth.json (never read by the pipeline's stages). A recorded
demonstration in another container keeps its extension (left.mkv, ...).

Validation decodes every frame of both streams: a file that does not open is "unreadable", one
whose decodable frames stop before the count its container declares is "truncated" (the message
gives both counts and the first missing frame; mp4/mov declare exact counts, other containers get
1% slack since their counts are estimates), and the two streams must agree in frame count and
rate. read_frame decodes from the start of the stream (exact for any codec); read sequences with
iter_frames. Every problem raises DemoError naming the file and what is wrong.
"""
from __future__ import annotations

import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # broken files are reported by DemoError, quietly

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from ..artifacts import publish_dir, temp_sibling  # noqa: E402
from ..spec.loader import LoadedTask  # noqa: E402
from ..world.camera import StereoCalibration  # noqa: E402
from .errors import DemoError  # noqa: E402

CALIBRATION_FILE = "calibration.json"
GROUNDTRUTH_FILE = "groundtruth.json"
VIDEO_SUFFIXES = (".mp4", ".mkv", ".avi", ".mov")
EXACT_COUNT_SUFFIXES = (".mp4", ".mov")
STREAMS = ("left", "right")
FPS_TOLERANCE = 1e-3
CALIBRATION_FIELDS = ("image_size", "K_left", "K_right", "dist_left", "dist_right", "R_right_left",
                      "t_right_left", "T_world_camera")
DIST_LENGTHS = (4, 5, 8, 12, 14)   # OpenCV distortion models


# --------------------------------------------------------------------------- calibration

def _matrix(data: dict, key: str, shape: tuple[int, ...], file: str) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise DemoError(f"{file}: field {key!r} must be a numeric array of shape {list(shape)}",
                        file=file, field=key) from None
    if value.shape != shape:
        raise DemoError(f"{file}: field {key!r} has shape {list(value.shape)}, expected {list(shape)}",
                        file=file, field=key)
    if not np.all(np.isfinite(value)):
        raise DemoError(f"{file}: field {key!r} has non-finite values", file=file, field=key)
    return value


def _rotation_ok(R: np.ndarray, tol: float = 1e-3) -> bool:
    return bool(np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def calibration_from_dict(data: dict, file: str) -> StereoCalibration:
    """A StereoCalibration from the to_json() mapping; DemoError naming the missing/bad field."""
    if not isinstance(data, dict):
        raise DemoError(f"{file}: expected a JSON object with fields {list(CALIBRATION_FIELDS)}", file=file)
    missing = [k for k in CALIBRATION_FIELDS if k not in data]
    if missing:
        raise DemoError(f"{file}: calibration is incomplete: missing field(s) {missing} "
                        f"(expected {list(CALIBRATION_FIELDS)})", file=file, field=missing[0])
    size = data["image_size"]
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
        raise DemoError(f"{file}: field 'image_size' must be [width, height] in positive integers, got {size!r}",
                        file=file, field="image_size")
    K = {}
    for key in ("K_left", "K_right"):
        K[key] = _matrix(data, key, (3, 3), file)
        k = K[key]
        if not (k[0, 0] > 0 and k[1, 1] > 0 and np.allclose(k[2], [0, 0, 1]) and abs(k[1, 0]) < 1e-9):
            raise DemoError(f"{file}: field {key!r} is not a pinhole intrinsic matrix "
                            f"[[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0", file=file, field=key)
    dist = {}
    for key in ("dist_left", "dist_right"):
        try:
            value = np.asarray(data[key], dtype=float).ravel()
        except (TypeError, ValueError):
            raise DemoError(f"{file}: field {key!r} must be a list of numbers", file=file, field=key) from None
        if value.size not in DIST_LENGTHS or not np.all(np.isfinite(value)):
            raise DemoError(f"{file}: field {key!r} has {value.size} coefficients; OpenCV distortion takes "
                            f"{list(DIST_LENGTHS)}", file=file, field=key)
        dist[key] = value
    R = _matrix(data, "R_right_left", (3, 3), file)
    if not _rotation_ok(R):
        raise DemoError(f"{file}: field 'R_right_left' is not a rotation matrix", file=file, field="R_right_left")
    t = _matrix(data, "t_right_left", (3,), file)
    if np.linalg.norm(t) < 1e-4:
        raise DemoError(f"{file}: field 't_right_left' is (almost) zero: a stereo rig needs a baseline",
                        file=file, field="t_right_left")
    T = _matrix(data, "T_world_camera", (4, 4), file)
    if not (np.allclose(T[3], [0, 0, 0, 1]) and _rotation_ok(T[:3, :3])):
        raise DemoError(f"{file}: field 'T_world_camera' is not a rigid transform (rotation + translation, "
                        f"last row [0, 0, 0, 1])", file=file, field="T_world_camera")
    return StereoCalibration(int(size[0]), int(size[1]), K["K_left"], K["K_right"], dist["dist_left"],
                             dist["dist_right"], R, t, T)


def load_calibration(path: str | Path) -> StereoCalibration:
    file = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise DemoError(f"{file}: cannot read the calibration ({exc.strerror or exc})", file=file) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DemoError(f"{file}: not valid JSON (line {exc.lineno}: {exc.msg})", file=file) from None
    return calibration_from_dict(data, file)


# --------------------------------------------------------------------------- video streams

@dataclass(frozen=True)
class StreamInfo:
    path: Path
    fps: float
    width: int
    height: int
    n_frames: int          # decoded frames
    declared: int          # frames the container declares (-1 if it does not say)


def _open(path: Path, label: str) -> cv2.VideoCapture:
    file = str(path)
    if not path.is_file():
        raise DemoError(f"{file}: {label} video not found", file=file)
    if path.stat().st_size == 0:
        raise DemoError(f"{file}: {label} video is unreadable: the file is empty", file=file)
    cap = cv2.VideoCapture(file)
    if not cap.isOpened():
        cap.release()
        raise DemoError(f"{file}: {label} video is unreadable: no decodable video stream (not a video, an "
                        f"unsupported codec, or truncated before its index)", file=file)
    return cap


def probe_stream(path: str | Path, label: str = "the") -> StreamInfo:
    """Open a video and decode every frame (without conversion) to count them."""
    p = Path(path)
    cap = _open(p, label)
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        width, height = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        declared_f = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        declared = int(round(declared_f)) if declared_f and declared_f > 0 else -1
        n = 0
        while cap.grab():
            n += 1
    finally:
        cap.release()
    file = str(p)
    if n == 0:
        raise DemoError(f"{file}: {label} video is unreadable: no frame decodes (frame 0 fails)", file=file, frame=0)
    if not (fps > 0 and math.isfinite(fps)):
        raise DemoError(f"{file}: {label} video declares no valid frame rate ({fps})", file=file)
    # mp4/mov index every frame; other containers' counts are estimates from duration x rate
    slack = 0 if p.suffix.lower() in EXACT_COUNT_SUFFIXES else max(1, int(0.01 * declared))
    if declared > 0 and n < declared - slack:
        raise DemoError(f"{file}: {label} video is truncated: its container declares {declared} frames but only "
                        f"frames 0-{n - 1} decode ({declared - n} missing from frame {n})", file=file, frame=n)
    return StreamInfo(p, fps, width, height, n, declared)


def check_pair(left: StreamInfo, right: StreamInfo, calibration: StereoCalibration, calibration_file: str) -> None:
    if left.n_frames != right.n_frames:
        raise DemoError(f"{left.path} and {right.path}: left/right frame counts differ: left has {left.n_frames} "
                        f"frames, right {right.n_frames} (frames {min(left.n_frames, right.n_frames)}-"
                        f"{max(left.n_frames, right.n_frames) - 1} exist in one stream only)",
                        file=str(left.path if left.n_frames > right.n_frames else right.path),
                        frame=min(left.n_frames, right.n_frames))
    if abs(left.fps - right.fps) > FPS_TOLERANCE * max(left.fps, right.fps):
        raise DemoError(f"{left.path} and {right.path}: left/right frame rates differ: left {left.fps:g} fps, "
                        f"right {right.fps:g} fps", file=str(right.path))
    for s in (left, right):
        if (s.width, s.height) != (calibration.width, calibration.height):
            raise DemoError(f"{s.path}: frame size {s.width}x{s.height} does not match the calibration's "
                            f"image_size {calibration.width}x{calibration.height} ({calibration_file})",
                            file=str(s.path), field="image_size")


# --------------------------------------------------------------------------- RawVideo

@dataclass(frozen=True)
class RawVideo:
    """A validated binocular recording. Frames are RGB uint8 (height, width, 3)."""
    folder: Path
    left_path: Path
    right_path: Path
    calibration: StereoCalibration
    fps: float
    n_frames: int
    width: int
    height: int

    def path(self, which: str) -> Path:
        if which == "left":
            return self.left_path
        if which == "right":
            return self.right_path
        raise DemoError(f"unknown stream {which!r}; expected 'left' or 'right'")

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps

    def iter_frames(self, which: str = "left", start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Frames start..stop-1 (default: all) of one stream, in order."""
        path = self.path(which)
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        cap = _open(path, which)
        try:
            for i in range(start):
                if not cap.grab():
                    raise DemoError(f"{path}: frame {i} does not decode", file=str(path), frame=i)
            for i in range(start, stop):
                ok, frame = cap.read()
                if not ok:
                    raise DemoError(f"{path}: frame {i} does not decode", file=str(path), frame=i)
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        finally:
            cap.release()

    def read_frame(self, which: str, index: int) -> np.ndarray:
        """One frame of one stream (decoded from the start: exact for any codec)."""
        if not 0 <= index < self.n_frames:
            raise DemoError(f"{self.path(which)}: frame {index} is out of range 0-{self.n_frames - 1}",
                            file=str(self.path(which)), frame=index)
        return next(self.iter_frames(which, index, index + 1))

    @property
    def groundtruth_path(self) -> Path | None:
        p = self.folder / GROUNDTRUTH_FILE
        return p if p.is_file() else None

    def load_groundtruth(self) -> dict | None:
        """The synthetic ground truth (tests and benchmarks only; the pipeline never reads it)."""
        p = self.groundtruth_path
        return json.loads(p.read_text()) if p is not None else None


def _find_stream(folder: Path, which: str) -> Path:
    for suffix in VIDEO_SUFFIXES:
        p = folder / f"{which}{suffix}"
        if p.is_file():
            return p
    raise DemoError(f"{folder}: no {which} video ({', '.join(which + s for s in VIDEO_SUFFIXES)})",
                    file=str(folder / f"{which}.mp4"))


def validate_recording(left: Path, right: Path, calibration_file: Path, folder: Path) -> RawVideo:
    calib = load_calibration(calibration_file)
    info_l = probe_stream(left, "left")
    info_r = probe_stream(right, "right")
    check_pair(info_l, info_r, calib, str(calibration_file))
    return RawVideo(folder, left, right, calib, info_l.fps, info_l.n_frames, info_l.width, info_l.height)


def load_raw_video(folder: str | Path) -> RawVideo:
    """Validate and open a raw_video folder (see the module docstring)."""
    f = Path(folder)
    if not f.is_dir():
        raise DemoError(f"{f}: raw video folder not found", file=str(f))
    calib = f / CALIBRATION_FILE
    if not calib.is_file():
        raise DemoError(f"{calib}: calibration file not found", file=str(calib))
    return validate_recording(_find_stream(f, "left"), _find_stream(f, "right"), calib, f)


# --------------------------------------------------------------------------- atomic folders

# temp_sibling and commit_folder: the shared atomic-folder pair of artifacts.py
commit_folder = publish_dir


# --------------------------------------------------------------------------- recorded demonstrations

def recorded_paths(task: LoadedTask) -> tuple[Path, Path, Path]:
    demo = task.spec.demonstration
    if demo is None:
        raise DemoError(f"{task.path}: the task names no recorded demonstration (field 'demonstration')",
                        file=str(task.path), field="demonstration")
    base = task.path.parent
    out = []
    for field_name, rel in (("left_video", demo.left_video), ("right_video", demo.right_video),
                            ("calibration", demo.calibration)):
        p = (base / rel).resolve()
        if not p.is_file():
            raise DemoError(f"{task.path}: demonstration.{field_name}: file not found: {p}",
                            file=str(p), field=f"demonstration.{field_name}")
        out.append(p)
    return out[0], out[1], out[2]


def ingest_recorded(task: LoadedTask, out_dir: str | Path | None = None) -> RawVideo:
    """Validate the recorded demonstration the task YAML names. With out_dir, copy it there in the
    raw_video layout (atomically: a temporary sibling renamed into place); without, reference the
    original files (RawVideo.folder is then the left video's folder)."""
    left, right, calib_file = recorded_paths(task)
    raw = validate_recording(left, right, calib_file, left.parent)
    if out_dir is None:
        return raw
    out = Path(out_dir)
    tmp = temp_sibling(out)
    try:
        shutil.copyfile(left, tmp / f"left{left.suffix.lower()}")
        shutil.copyfile(right, tmp / f"right{right.suffix.lower()}")
        (tmp / CALIBRATION_FILE).write_text(raw.calibration.to_json())
        commit_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return load_raw_video(out)

"""Object observation: the task's objects as world point clouds, from one stereo frame of the video.

observe_objects(raw, task) reads the first frame (or another) of a raw_video, segments it with a
pluggable backend (segmentation.py; default the geometric one: StereoSGBM -> cloud -> table-plane
RANSAC -> DBSCAN -> assignment by the spec's sizes and placements) and returns an
ObjectObservation: per object its points, colours, centroid, extent and box centre, plus the scene
cloud without the table, the table plane and the camera pose. save()/load() keep it as one .npz
file (arrays plus a JSON header), written atomically.
"""
from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..artifacts import atomic_write_bytes
from ..spec.loader import LoadedTask
from .errors import PerceptionError
from .segmentation import SegmentationBackend, StereoPair, make_segmenter, object_targets

FORMAT = "yoto.object_observation/1"


@dataclass(frozen=True)
class ObservedObject:
    """One object's observed surface: world points (N, 3) and RGB colours (N, 3) in [0, 1].

    centroid: mean of the points (of the visible surface, so biased toward the camera);
    extent: robust axis-aligned size (2nd..98th percentile per world axis);
    center: the middle of that box in x and y, half the top height above the table in z, the better
    estimate of the object's geometric centre when only the camera-facing faces are seen."""
    name: str
    points: np.ndarray
    colors: np.ndarray

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.percentile(self.points, 2, axis=0), np.percentile(self.points, 98, axis=0)

    @property
    def extent(self) -> np.ndarray:
        lo, hi = self.bounds
        return hi - lo

    @property
    def center(self) -> np.ndarray:
        lo, hi = self.bounds
        c = (lo + hi) / 2
        c[2] = hi[2] / 2
        return c

    def distance_to(self, point: np.ndarray) -> float:
        """Distance (m) from a world point to the nearest observed point of the object."""
        return float(np.sqrt(((self.points - np.asarray(point, float)) ** 2).sum(axis=1).min()))


@dataclass
class ObjectObservation:
    task: str
    frame: int
    backend: str
    objects: dict[str, ObservedObject]
    scene_points: np.ndarray
    scene_colors: np.ndarray
    table_plane: np.ndarray
    T_world_camera: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> ObservedObject:
        try:
            return self.objects[name]
        except KeyError:
            raise PerceptionError(f"object observation of task {self.task!r} has no object {name!r}; "
                                  f"it has {sorted(self.objects)}") from None

    @property
    def names(self) -> list[str]:
        return list(self.objects)

    def summary(self) -> dict[str, Any]:
        """Small JSON-able description (for asset metadata)."""
        return {"task": self.task, "frame": self.frame, "backend": self.backend,
                "table_plane": [round(float(v), 6) for v in self.table_plane],
                "scene_points": int(len(self.scene_points)),
                "objects": {n: {"points": int(len(o.points)),
                                "centroid": [round(float(v), 4) for v in o.centroid],
                                "center": [round(float(v), 4) for v in o.center],
                                "extent": [round(float(v), 4) for v in o.extent]}
                            for n, o in self.objects.items()}}

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        header = {"format": FORMAT, "task": self.task, "frame": self.frame, "backend": self.backend,
                  "objects": list(self.objects), "diagnostics": self.diagnostics}
        arrays = {"scene_points": self.scene_points.astype(np.float32),
                  "scene_colors": self.scene_colors.astype(np.float32),
                  "table_plane": self.table_plane.astype(np.float64),
                  "T_world_camera": self.T_world_camera.astype(np.float64),
                  "header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
        for i, (name, obj) in enumerate(self.objects.items()):
            arrays[f"points_{i}"] = obj.points.astype(np.float32)
            arrays[f"colors_{i}"] = obj.colors.astype(np.float32)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "ObjectObservation":
        file = Path(path)
        try:
            with np.load(file, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise PerceptionError(f"{file}: not a readable object observation ({exc})") from exc
        try:
            header = json.loads(bytes(data["header"]).decode())
        except (KeyError, ValueError) as exc:
            raise PerceptionError(f"{file}: object observation header missing or corrupt") from exc
        if header.get("format") != FORMAT:
            raise PerceptionError(f"{file}: format {header.get('format')!r}, expected {FORMAT!r}")
        try:
            objects = {name: ObservedObject(name, data[f"points_{i}"].astype(float), data[f"colors_{i}"].astype(float))
                       for i, name in enumerate(header["objects"])}
            return cls(header["task"], int(header["frame"]), header["backend"], objects,
                       data["scene_points"].astype(float), data["scene_colors"].astype(float),
                       data["table_plane"], data["T_world_camera"], header.get("diagnostics", {}))
        except KeyError as exc:
            raise PerceptionError(f"{file}: object observation lacks array {exc.args[0]!r}") from None


def observe_pair(pair: StereoPair, task: LoadedTask,
                 backend: str | SegmentationBackend = "geometric") -> ObjectObservation:
    """Observe the task's objects in one stereo pair."""
    seg_backend = make_segmenter(backend)
    targets = object_targets(task)
    seg = seg_backend.segment(pair, targets)
    missing = [t.name for t in targets if t.name not in seg.objects]
    if missing:
        raise PerceptionError(f"{pair.where()}: backend {seg_backend.name!r} returned no points for {missing}")
    objects = {}
    for t in targets:
        pts = np.asarray(seg.objects[t.name], float)
        cols = np.asarray(seg.colors.get(t.name, np.zeros_like(pts)), float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or cols.shape != pts.shape:
            raise PerceptionError(f"{pair.where()}: backend {seg_backend.name!r} gave object {t.name!r} points "
                                  f"{pts.shape} and colours {cols.shape}; expected equal (N>0, 3)")
        objects[t.name] = ObservedObject(t.name, pts, cols)
    return ObjectObservation(task.name, pair.frame, seg_backend.name, objects, np.asarray(seg.scene, float),
                             np.asarray(seg.scene_colors, float), np.asarray(seg.table_plane, float),
                             np.asarray(pair.calibration.T_world_camera, float), dict(seg.diagnostics))


def observe_objects(raw, task: LoadedTask, frame: int = 0,
                    backend: str | SegmentationBackend = "geometric") -> ObjectObservation:
    """The task's objects as seen in one frame (default the first) of a raw video.

    raw: a yoto_pipeline.demo.ingest.RawVideo (uses .read_frame(which, index), .calibration, .n_frames
    and .folder)."""
    n = int(getattr(raw, "n_frames", frame + 1))
    if not 0 <= frame < n:
        raise PerceptionError(f"{getattr(raw, 'folder', 'raw video')}: frame {frame} is outside 0..{n - 1}")
    pair = StereoPair(raw.read_frame("left", frame), raw.read_frame("right", frame), raw.calibration, frame,
                      str(getattr(raw, "folder", "")))
    return observe_pair(pair, task, backend)

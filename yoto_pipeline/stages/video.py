"""The video stages as the orchestrator calls them: raw_video -> hand_tracks -> keyframes.

Each function reads its inputs from the run layout (runs/<task>/<asset>/), writes its outputs there
atomically and returns a typed summary for the asset's metadata. The ground-truth sidecar of a
synthetic demonstration is copied along with the video but never read here.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..artifacts import RunLayout, atomic_write_json
from ..demo.ingest import RawVideo, ingest_recorded, load_raw_video
from ..demo.synthetic import render_synthetic_demo
from ..keyframes import check_keyframes, extract_keyframes
from ..keyframes.check import KeyframeCheck
from ..keyframes.figures import keyframes_figure
from ..keyframes.model import Keyframes
from ..perception.objects import ObjectObservation, observe_objects
from ..perception.tracks import HandTracks, track_hands
from ..spec.loader import LoadedTask

RAW_VIDEO = "raw_video"
HAND_TRACKS = "hand_tracks"
KEYFRAMES = "keyframes"
TRACKS_STORE = "hand_tracks.zarr"
OBJECTS_FILE = "objects.npz"
KEYFRAMES_FILE = "keyframes.json"
FIGURE_FILE = "keyframes_fig5.png"
CHECK_FILE = "check.json"


@dataclass(frozen=True)
class RawVideoSummary:
    folder: Path
    source: str                 # "synthetic" or "recorded"
    n_frames: int
    fps: float
    width: int
    height: int
    wall_s: float


@dataclass(frozen=True)
class HandTracksSummary:
    store: Path
    objects_file: Path
    n_frames: int
    per_hand: dict[str, dict[str, int]]
    dropouts: list[tuple[str, int, int]]
    objects: dict[str, Any]
    frame_pairs_per_s: float


@dataclass(frozen=True)
class KeyframesSummary:
    file: Path
    figure: Path
    figure_png: bytes = field(repr=False)
    keyframes: Keyframes = field(repr=False)
    check: KeyframeCheck = field(repr=False)


def raw_video(task: LoadedTask, layout: RunLayout, progress=None) -> RawVideoSummary:
    """Ingest the recorded demonstration the YAML names, else render the synthetic one."""
    out = layout.task_dir / RAW_VIDEO
    t0 = time.perf_counter()
    if task.spec.demonstration is not None:
        raw, source = ingest_recorded(task, out), "recorded"
    else:
        raw, source = render_synthetic_demo(task, out, progress=progress), "synthetic"
    cal = raw.calibration
    return RawVideoSummary(out, source, int(raw.n_frames), float(raw.fps), int(cal.width), int(cal.height),
                           time.perf_counter() - t0)


def load_video(layout: RunLayout) -> RawVideo:
    return load_raw_video(layout.task_dir / RAW_VIDEO)


def hand_tracks(task: LoadedTask, layout: RunLayout, backend: str = "glove", progress=None) -> HandTracksSummary:
    """Observe the objects in the first frame, track both hands, save both."""
    raw = load_video(layout)
    folder = layout.asset_dir(HAND_TRACKS)
    objects = observe_objects(raw, task)
    objects_file = objects.save(folder / OBJECTS_FILE)
    t0 = time.perf_counter()
    tracks = track_hands(raw, backend, objects, progress=progress)
    rate = raw.n_frames / max(time.perf_counter() - t0, 1e-9)
    store = tracks.save(folder / TRACKS_STORE)
    per_hand = {h: {"detected": int(tr.detected.sum()), "tracked": int(tr.tracked.sum()),
                    "interpolated": int(tr.interpolated.sum()), "closed": int(tr.grip.sum())}
                for h, tr in tracks.hands.items()}
    return HandTracksSummary(store, objects_file, tracks.n_frames, per_hand, list(tracks.dropouts),
                             objects.summary(), rate)


def keyframes(task: LoadedTask, layout: RunLayout) -> KeyframesSummary:
    """Extract the keyframes and the motion mask, check them against the YAML, draw Fig. 5."""
    folder = layout.asset_dir(KEYFRAMES)
    tracks_dir = layout.task_dir / HAND_TRACKS
    tracks = HandTracks.load(tracks_dir / TRACKS_STORE)
    objects = ObjectObservation.load(tracks_dir / OBJECTS_FILE)
    kf = extract_keyframes(tracks, task, objects)
    check = check_keyframes(kf, task)
    file = kf.save(folder / KEYFRAMES_FILE)
    atomic_write_json(folder / CHECK_FILE, {"passed": check.passed, "count_ok": check.count_ok,
                                            "mask_ok": check.mask_ok, "problems": check.problems,
                                            "expected_count": check.expected_count,
                                            "derived_count": check.derived_count})
    calibration = load_video(layout).calibration
    png = keyframes_figure(tracks, kf, folder / FIGURE_FILE, calibration=calibration,
                           title=f"{task.name}: hand trajectories and keyframes")
    return KeyframesSummary(file, folder / FIGURE_FILE, png, kf, check)


def load_keyframes(layout: RunLayout) -> Keyframes:
    return Keyframes.load(layout.task_dir / KEYFRAMES / KEYFRAMES_FILE)

"""The paper's Fig. 5 for one task: the hands' trajectories (a) as raw monocular 3D estimates,
(b) projected onto the image plane, (c) stereo-lifted in 3D with the keyframes marked.

Rendered with matplotlib's Agg canvas (no display, no pyplot state); returns PNG bytes and
optionally writes them atomically.
"""
from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..artifacts import atomic_write_bytes
from .model import Keyframes

COLORS = {"L": "#d62728", "R": "#1f77b4"}
FINGERTIPS = slice(1, 6)  # glove.MARKERS order: wrist, then the five fingertips


def _image_track(track: Any, calibration: Any = None) -> np.ndarray:
    """(T, 2) left-image position of the hand: the mean of its detected fingertips, else the
    stereo centre projected through the calibration when one is given."""
    kp = np.asarray(track.keypoints_2d, float)
    with np.errstate(invalid="ignore"):
        tips = kp[:, FINGERTIPS]
        seen = np.isfinite(tips).all(axis=2)
        uv = np.where(seen.sum(axis=1, keepdims=True) > 0,
                      np.nansum(np.where(seen[..., None], tips, 0.0), axis=1) / np.maximum(seen.sum(axis=1), 1)[:, None],
                      np.nan)
    if calibration is not None:
        c = np.asarray(track.center_3d, float)
        T = np.asarray(calibration.T_world_camera, float)
        p = (c - T[:3, 3]) @ T[:3, :3]
        with np.errstate(invalid="ignore", divide="ignore"):
            proj = (p @ np.asarray(calibration.K_left, float).T)
            proj = proj[:, :2] / proj[:, 2:3]
        missing = ~np.isfinite(uv).all(axis=1)
        uv[missing] = proj[missing]
    return uv


def keyframes_figure(tracks: Any, keyframes: Keyframes, path: str | Path | None = None,
                     calibration: Any = None, title: str | None = None, dpi: int = 110) -> bytes:
    """PNG of the three views; tracks: perception.tracks.HandTracks."""
    fig = Figure(figsize=(16, 5.2), dpi=dpi)
    FigureCanvasAgg(fig)
    ax_a = fig.add_subplot(1, 3, 1, projection="3d")
    ax_b = fig.add_subplot(1, 3, 2)
    ax_c = fig.add_subplot(1, 3, 3, projection="3d")
    hands = [h for h in ("L", "R") if h in tracks.hands]
    for h in hands:
        tr = tracks.hands[h]
        mono = np.asarray(tr.center_mono_3d, float)
        ax_a.plot(mono[:, 0], mono[:, 1], mono[:, 2], color=COLORS[h], lw=0.8, label=f"{h} hand")
        uv = _image_track(tr, calibration)
        ax_b.plot(uv[:, 0], uv[:, 1], color=COLORS[h], lw=0.9, label=f"{h} hand")
        c = np.asarray(tr.center_3d, float)
        ax_c.plot(c[:, 0], c[:, 1], c[:, 2], color=COLORS[h], lw=0.6, alpha=0.45)
        moved = [(kf.index, kf.poses[h].position, kf.frame) for kf in keyframes.keyframes if kf.poses[h].moved]
        if moved:
            pts = np.array([p for _, p, _ in moved])
            ax_c.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=COLORS[h], lw=1.6, marker="o", ms=5,
                      label=f"{h} keyposes")
            for k, p, _ in moved:
                ax_c.text(p[0], p[1], p[2], f" {k + 1}", color=COLORS[h], fontsize=7)
            frames = [f for *_, f in moved]
            ax_b.scatter(uv[frames, 0], uv[frames, 1], color=COLORS[h], s=22, zorder=3, edgecolors="k", linewidths=0.5)
    width = getattr(calibration, "width", None)
    height = getattr(calibration, "height", None)
    if width and height:
        ax_b.set_xlim(0, width)
        ax_b.set_ylim(height, 0)
    else:
        ax_b.invert_yaxis()
    ax_b.set_aspect("equal", adjustable="box")
    ax_a.set_title("(a) raw monocular 3D hand centres")
    ax_b.set_title("(b) projected onto the left image (px)")
    ax_c.set_title(f"(c) stereo-lifted, {keyframes.count} keyframes")
    for ax in (ax_a, ax_c):
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
    ax_b.set_xlabel("u")
    ax_b.set_ylabel("v")
    for ax in (ax_a, ax_b, ax_c):
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(title or f"{keyframes.task}: motion mask {keyframes.motion_mask_string}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    data = buf.getvalue()
    if path is not None:
        atomic_write_bytes(path, data)
    return data

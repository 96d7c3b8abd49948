"""The mediapipe backend: real bare hands with MediaPipe Tasks' HandLandmarker.

An optional extra (`pip install 'yoto-pipeline[mediapipe]'`): mediapipe pulls a non-headless
OpenCV and ships no model, so it is not a default dependency. The hand model is a separate file
(hand_landmarker.task, from the MediaPipe model page); give its path as model_path or in the
environment variable YOTO_HAND_LANDMARKER_MODEL.

Of the 21 MediaPipe landmarks the tracker uses the wrist (0) and the five fingertips (4, 8, 12, 16,
20), in glove.MARKERS order. Handedness comes from the model's classification ("Left"/"Right");
some mediapipe versions report it mirrored (as for a selfie camera), which swap_handedness
corrects. Bare hands have no markers of known size and no colours to match in the right image, so
the tracker lifts these keypoints with local StereoSGBM (match_right returns None) and the
monocular estimate uses the apparent hand length.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .backends import HandDetection
from .errors import PerceptionError
from .stereo import StereoRig

MODEL_ENV = "YOTO_HAND_LANDMARKER_MODEL"
LANDMARKS = (0, 4, 8, 12, 16, 20)  # wrist, thumb/index/middle/ring/pinky tips (MediaPipe hand model)
INSTALL_HINT = ("the mediapipe backend needs the optional extra: pip install 'yoto-pipeline[mediapipe]' "
                "(or pip install mediapipe)")


def mediapipe_available() -> bool:
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        return False
    return True


def detections_from_result(result: Any, width: int, height: int, swap_handedness: bool = False,
                           frame: int | None = None) -> dict[str, HandDetection]:
    """HandDetections from a HandLandmarkerResult (.hand_landmarks: per hand 21 normalized
    landmarks with x, y in [0, 1]; .handedness: per hand a list of categories with category_name
    "Left"/"Right" and score). Two hands given the same label: the more confident keeps it, the
    other takes the other hand with the complementary score."""
    hands_lm = list(getattr(result, "hand_landmarks", None) or [])
    hands_cls = list(getattr(result, "handedness", None) or [])
    if len(hands_lm) != len(hands_cls):
        raise PerceptionError(f"mediapipe returned {len(hands_lm)} landmark sets but {len(hands_cls)} handedness "
                              f"lists", frame=frame)
    found = []
    for lms, cls in zip(hands_lm, hands_cls):
        if len(lms) < 21 or not cls:
            raise PerceptionError(f"mediapipe hand with {len(lms)} landmarks and {len(cls)} handedness categories; "
                                  f"expected 21 and at least 1", frame=frame)
        top = max(cls, key=lambda c: float(c.score))
        name = str(top.category_name).strip().lower()
        if name not in ("left", "right"):
            raise PerceptionError(f"mediapipe handedness {top.category_name!r} is neither Left nor Right", frame=frame)
        hand = "L" if name == "left" else "R"
        if swap_handedness:
            hand = "R" if hand == "L" else "L"
        kp = np.array([[float(lms[i].x) * width, float(lms[i].y) * height] for i in LANDMARKS])
        found.append([hand, float(np.clip(top.score, 0.0, 1.0)), kp])
    found.sort(key=lambda h: -h[1])
    out: dict[str, HandDetection] = {}
    for hand, score, kp in found:
        if hand in out:
            hand, score = ("R" if hand == "L" else "L"), 1.0 - score
            if hand in out:
                continue  # a third hand: not ours
        inside = (kp[:, 0] >= -0.5) & (kp[:, 0] <= width - 0.5) & (kp[:, 1] >= -0.5) & (kp[:, 1] <= height - 0.5)
        kp = np.where(inside[:, None], kp, np.nan)
        conf = np.where(inside, score, 0.0)
        if inside.sum() >= 2:
            out[hand] = HandDetection(hand, kp, conf, score, None)
    return out


class MediaPipeBackend:
    """Bare-hand keypoints from MediaPipe's HandLandmarker in video mode (tracking between frames)."""

    name = "mediapipe"
    marker_radius_m = None

    def __init__(self, model_path: str | os.PathLike | None = None, num_hands: int = 2,
                 min_detection_confidence: float = 0.5, min_presence_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, swap_handedness: bool = False):
        try:
            import mediapipe as mp
        except ImportError as exc:
            raise PerceptionError(INSTALL_HINT, source="backend mediapipe") from exc
        path = model_path or os.environ.get(MODEL_ENV)
        if not path:
            raise PerceptionError(f"no hand model: pass model_path or set {MODEL_ENV} to the hand_landmarker.task "
                                  f"file", source="backend mediapipe")
        path = Path(path).expanduser()
        if not path.is_file():
            raise PerceptionError("hand model file not found (download hand_landmarker.task from the MediaPipe "
                                  "hand landmarker model page)", source=str(path))
        self._mp = mp
        self.model_path = path
        self.swap_handedness = bool(swap_handedness)
        self._options = mp.tasks.vision.HandLandmarkerOptions(
            base_options=mp.tasks.BaseOptions(model_asset_path=str(path)),
            running_mode=mp.tasks.vision.RunningMode.VIDEO,
            num_hands=int(num_hands),
            min_hand_detection_confidence=float(min_detection_confidence),
            min_hand_presence_confidence=float(min_presence_confidence),
            min_tracking_confidence=float(min_tracking_confidence))
        self._landmarker = None
        self._last_ms = -1

    def _create(self) -> None:
        if self._landmarker is not None:
            self._landmarker.close()
        try:
            self._landmarker = self._mp.tasks.vision.HandLandmarker.create_from_options(self._options)
        except Exception as exc:  # mediapipe raises RuntimeError/ValueError for a bad model file
            raise PerceptionError(f"mediapipe cannot load the hand model: {exc}", source=str(self.model_path)) from exc
        self._last_ms = -1

    def reset(self) -> None:
        self._create()  # video mode needs increasing timestamps: a new video starts a new task

    def detect(self, image: np.ndarray, frame: int, time_s: float = 0.0) -> dict[str, HandDetection]:
        if self._landmarker is None:
            self._create()
        img = np.ascontiguousarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise PerceptionError(f"left image must be RGB uint8 (H, W, 3), got {img.dtype} {img.shape}", frame=frame)
        ms = max(int(round(time_s * 1000.0)), self._last_ms + 1)
        self._last_ms = ms
        mp_image = self._mp.Image(image_format=self._mp.ImageFormat.SRGB, data=img)
        try:
            result = self._landmarker.detect_for_video(mp_image, ms)
        except Exception as exc:
            raise PerceptionError(f"mediapipe hand landmarker failed: {exc}", frame=frame) from exc
        return detections_from_result(result, img.shape[1], img.shape[0], self.swap_handedness, frame)

    def match_right(self, image: np.ndarray, detection: HandDetection, rig: StereoRig,
                    frame: int) -> HandDetection | None:
        return None  # bare hands: the tracker lifts keypoints with local StereoSGBM

    def close(self) -> None:
        if self._landmarker is not None:
            self._landmarker.close()
            self._landmarker = None


__all__ = ["MediaPipeBackend", "detections_from_result", "mediapipe_available", "LANDMARKS", "MODEL_ENV"]

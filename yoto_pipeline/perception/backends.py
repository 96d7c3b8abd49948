"""Hand keypoint detector backends: the protocol the tracker calls, the detection record, and the
registry that maps a backend name ("glove", "mediapipe", or one a user registers) to a factory.

A backend looks at the LEFT image only (the paper keeps both hands visible to the left camera and
"awakens" the right view only where 3D is needed). It returns, per hand it found, the six keypoints
of glove.MARKERS (wrist and five fingertips) in left-image pixels, a confidence per keypoint and a
chirality score. A backend that can find its keypoints again in the right image (the glove: same
colours on the epipolar band) implements match_right; for one that cannot, the tracker measures
depth at the keypoints by local StereoSGBM instead (stereo.StereoRig.keypoint_depths).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Protocol, runtime_checkable

import numpy as np

from ..demo import glove
from .errors import PerceptionError

if TYPE_CHECKING:  # pragma: no cover
    from .stereo import StereoRig

HANDS = ("L", "R")
KEYPOINTS = glove.MARKERS          # wrist, thumb, index, middle, ring, pinky tip
N_KEYPOINTS = len(KEYPOINTS)
FINGERTIP_IDX = tuple(range(1, N_KEYPOINTS))
WRIST, INDEX_TIP, RING_TIP = KEYPOINTS.index("wrist"), KEYPOINTS.index("index_tip"), KEYPOINTS.index("ring_tip")


@dataclass
class HandDetection:
    """One hand in one left image.

    keypoints: (6, 2) pixel (x = column, y = row) in the left image, glove.MARKERS order, NaN where
    not seen; confidence: (6,) in [0, 1], 0 where not seen; chirality_score: the backend's
    confidence that this is hand `hand`; radius_px: (6,) apparent radius of round markers of known
    physical size (the glove; from the blob's extent, which an occluding edge does not shorten; NaN
    where not seen), None for bare hands; area_px: (6,) their visible area (px^2), None if unknown.
    The tracker lifts a marker only where both views show it alike (radius and area).
    """
    hand: str
    keypoints: np.ndarray
    confidence: np.ndarray
    chirality_score: float = 1.0
    radius_px: np.ndarray | None = None
    area_px: np.ndarray | None = None

    @property
    def seen(self) -> np.ndarray:
        return np.isfinite(self.keypoints).all(axis=1)


@runtime_checkable
class HandBackend(Protocol):
    """What the tracker needs from a detector. Backends may keep state between frames (tracking);
    the tracker calls reset() before a video and detect() once per frame in frame order."""

    name: str
    marker_radius_m: float | None  # physical radius of round keypoint markers, None for bare hands

    def reset(self) -> None: ...

    def detect(self, image: np.ndarray, frame: int, time_s: float) -> dict[str, HandDetection]: ...

    def match_right(self, image: np.ndarray, detection: HandDetection, rig: "StereoRig",
                    frame: int) -> HandDetection | None:
        """The detection's keypoints found again in the right image (a HandDetection in right-image
        pixels, NaN where not matched), or None when this backend cannot match in the right image
        (the tracker then measures depth at the keypoints by local SGBM)."""
        ...


def check_detection(det: Any, frame: int, width: int, height: int) -> HandDetection:
    """Validate what a backend returned for one hand; PerceptionError names frame and hand."""
    hand = getattr(det, "hand", None)
    if hand not in HANDS:
        raise PerceptionError(f"backend returned a detection for hand {hand!r}; expected one of {HANDS}",
                              frame=frame)
    kp = np.asarray(det.keypoints, float)
    conf = np.asarray(det.confidence, float)
    if kp.shape != (N_KEYPOINTS, 2):
        raise PerceptionError(f"keypoints have shape {kp.shape}; expected ({N_KEYPOINTS}, 2)", frame=frame, hand=hand)
    if conf.shape != (N_KEYPOINTS,):
        raise PerceptionError(f"confidence has shape {conf.shape}; expected ({N_KEYPOINTS},)", frame=frame, hand=hand)
    partial = np.isfinite(kp).sum(axis=1) == 1
    if partial.any():
        raise PerceptionError(f"keypoint {KEYPOINTS[int(np.argmax(partial))]} has one NaN coordinate",
                              frame=frame, hand=hand)
    if np.any(~np.isfinite(conf)) or np.any((conf < 0) | (conf > 1)):
        raise PerceptionError(f"confidence outside [0, 1]: {conf.round(3).tolist()}", frame=frame, hand=hand)
    seen = np.isfinite(kp).all(axis=1)
    outside = seen & ((kp[:, 0] < -0.5) | (kp[:, 0] > width - 0.5) | (kp[:, 1] < -0.5) | (kp[:, 1] > height - 0.5))
    if outside.any():
        name = KEYPOINTS[int(np.argmax(outside))]
        raise PerceptionError(f"keypoint {name} at {kp[outside][0].round(1).tolist()} lies outside the "
                              f"{width}x{height} image", frame=frame, hand=hand)
    score = float(getattr(det, "chirality_score", 1.0))
    if not 0.0 <= score <= 1.0:
        raise PerceptionError(f"chirality score {score} outside [0, 1]", frame=frame, hand=hand)
    extra = {}
    for name in ("radius_px", "area_px"):
        value = getattr(det, name, None)
        if value is not None:
            value = np.asarray(value, float)
            if value.shape != (N_KEYPOINTS,):
                raise PerceptionError(f"{name} has shape {value.shape}; expected ({N_KEYPOINTS},)",
                                      frame=frame, hand=hand)
            value = np.where(seen, value, np.nan)
        extra[name] = value
    conf = np.where(seen, conf, 0.0)
    return HandDetection(hand, np.where(seen[:, None], kp, np.nan), conf, score, **extra)


# --------------------------------------------------------------------------- registry

# name -> factory, or "module:attribute" resolved on first use (keeps optional extras unimported)
_REGISTRY: dict[str, Callable[..., HandBackend] | str] = {
    "glove": "yoto_pipeline.perception.glove_backend:GloveBackend",
    "mediapipe": "yoto_pipeline.perception.mediapipe_backend:MediaPipeBackend",
}


def register_backend(name: str, factory: Callable[..., HandBackend] | str) -> None:
    """Make a backend available by name to track_hands (factory(**options) -> HandBackend)."""
    if not name or not isinstance(name, str):
        raise PerceptionError(f"backend name must be a non-empty string, got {name!r}")
    _REGISTRY[name] = factory


def available_backends() -> list[str]:
    return sorted(_REGISTRY)


def make_backend(name: str | HandBackend, **options: Any) -> HandBackend:
    """A backend instance: pass-through for an instance, else the registered factory(**options)."""
    if not isinstance(name, str):
        if not isinstance(name, HandBackend):
            raise PerceptionError(f"{type(name).__name__} is not a hand backend (needs name, marker_radius_m, "
                                  f"reset, detect, match_right)")
        return name
    factory = _REGISTRY.get(name)
    if factory is None:
        raise PerceptionError(f"unknown hand backend {name!r}; available: {available_backends()}", source="backend")
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    backend = factory(**options)
    if not isinstance(backend, HandBackend):
        raise PerceptionError(f"factory of backend {name!r} returned {type(backend).__name__}, not a hand backend",
                              source="backend")
    return backend

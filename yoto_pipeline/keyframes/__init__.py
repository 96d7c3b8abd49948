"""Keyframes: automatic extraction from hand tracks (pauses, grip changes, densification of
synchronous tasks), the motion mask, the asset check against the task file, the Fig. 5 picture."""
from .check import KeyframeCheck, check_keyframes
from .errors import KeyframeError
from .extract import ExtractionConfig, extract_keyframes
from .model import ArmKeypose, Keyframe, Keyframes

__all__ = ["ArmKeypose", "ExtractionConfig", "Keyframe", "KeyframeCheck", "KeyframeError", "Keyframes",
           "check_keyframes", "extract_keyframes"]

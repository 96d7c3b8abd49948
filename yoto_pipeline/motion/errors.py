"""The motion layer's one exception type: it says which keyframe and which arm, and why."""
from __future__ import annotations


class MotionError(RuntimeError):
    """IK, trajectory, collision or execution failure of the motion layer.

    keyframe is the 0-based index into the keyframe sequence (None when the failure is not tied to
    one), arm is "L", "R", "LR" or None.
    """

    def __init__(self, message: str, *, keyframe: int | None = None, arm: str | None = None,
                 reason: str = "error"):
        self.keyframe = keyframe
        self.arm = arm
        self.reason = reason
        where = []
        if keyframe is not None:
            where.append(f"keyframe {keyframe}")
        if arm is not None:
            where.append(f"arm {arm}")
        prefix = f"[{', '.join(where)}] " if where else ""
        super().__init__(f"{prefix}{reason}: {message}")

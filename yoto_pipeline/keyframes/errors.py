"""The keyframes layer's one exception type."""
from __future__ import annotations


class KeyframeError(RuntimeError):
    """Keyframes could not be extracted, read or checked. The message says where: the hand or arm,
    the frame or keyframe index, and the file for I/O problems; the parts are kept as attributes."""

    def __init__(self, message: str, *, hand: str | None = None, frame: int | None = None,
                 keyframe: int | None = None, source: str | None = None):
        self.hand = hand
        self.frame = frame
        self.keyframe = keyframe
        self.source = source
        where = []
        if source is not None:
            where.append(str(source))
        if keyframe is not None:
            where.append(f"keyframe {keyframe}")
        if frame is not None:
            where.append(f"frame {frame}")
        if hand is not None:
            where.append(f"hand {hand}")
        super().__init__((f"[{', '.join(where)}] " if where else "") + message)

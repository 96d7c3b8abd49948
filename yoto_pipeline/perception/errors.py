"""The perception layer's one exception type: it says which frame and which hand, and why."""
from __future__ import annotations


class PerceptionError(RuntimeError):
    """Hand tracking, stereo or object-observation failure of the perception layer.

    frame is the 0-based video frame index (None when the failure is not tied to one), hand is
    "L", "R" or None, source names the file or setting involved (None when there is none).
    """

    def __init__(self, message: str, *, frame: int | None = None, hand: str | None = None,
                 source: str | None = None):
        self.message = message
        self.frame = frame
        self.hand = hand
        self.source = source
        where = []
        if source is not None:
            where.append(str(source))
        if frame is not None:
            where.append(f"frame {frame}")
        if hand is not None:
            where.append(f"hand {hand}")
        prefix = f"[{', '.join(where)}] " if where else ""
        super().__init__(f"{prefix}{message}")

    def __reduce__(self):
        # pickled whole, with its parts (a worker process hands its errors to the parent)
        return _rebuild, (type(self), self.message, self.frame, self.hand, self.source)


def _rebuild(cls: type, message: str, frame: int | None, hand: str | None, source: str | None) -> PerceptionError:
    return cls(message, frame=frame, hand=hand, source=source)

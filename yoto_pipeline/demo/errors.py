"""The demonstration layer's one exception type."""
from __future__ import annotations


class DemoError(RuntimeError):
    """A demonstration cannot be rendered, ingested or read back.

    The message says where: the file (and, for videos, the stream and frame range; for the
    calibration, the field), or the task file and keyframe for rendering problems. The parts are
    also kept as attributes for programmatic use.
    """

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None,
                 frame: int | None = None):
        super().__init__(message)
        self.file = file
        self.field = field
        self.frame = frame

    def __reduce__(self):
        # pickled whole, with its parts (a worker process hands its errors to the parent)
        return _rebuild, (type(self), str(self), self.file, self.field, self.frame)


def _rebuild(cls: type, message: str, file: str | None, field: str | None, frame: int | None) -> DemoError:
    return cls(message, file=file, field=field, frame=frame)

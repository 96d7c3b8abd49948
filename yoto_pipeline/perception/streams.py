"""An iterator that runs ahead of its consumer on a thread of its own (prefetched).

Why: video decoding (OpenCV/FFmpeg) releases the GIL and does not depend on the tracking, so on a
two-core machine it runs beside the tracker instead of before each frame. The consumer sees the
iterator's own items in its own order, and the iterator's exception at the position it occurred.
"""
from __future__ import annotations

import queue
import threading
from collections.abc import Iterator


def prefetched(items: Iterator, depth: int) -> Iterator:
    """The items of an iterator, produced on a background thread up to `depth` ahead of the consumer.
    A consumer that stops early stops the thread at its next item."""
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    done = object()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                q.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((None, item)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put((exc, None))
            return
        put((None, done))

    thread = threading.Thread(target=produce, name="frame-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            exc, item = q.get()
            if exc is not None:
                raise exc
            if item is done:
                return
            yield item
    finally:
        stop.set()
        thread.join(timeout=5.0)

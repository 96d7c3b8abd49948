"""Iterators that run ahead of their consumer: on a thread of their own (prefetched) or in a child
process (in_child_process).

Why: the hand tracker's first half (decoding, marker detection, stereo lifting) depends only on the
frames, its second half (the glove fits, contact) on the first; on a two-core machine the halves
run side by side. A thread suits work that releases the GIL (video decoding); Python-heavy work
needs a process. Either way the consumer sees the iterator's own items in its own order, and the
iterator's exception at the position it occurred.
"""
from __future__ import annotations

import os
import pickle
import queue
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator

from .errors import PerceptionError

_ITEM, _DONE, _ERROR = "item", "done", "error"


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


def in_child_process(target: Callable[..., Iterator], args: tuple, depth: int) -> Iterator:
    """The items of the generator target(*args), run in a child Python process up to `depth` items
    ahead (a fresh interpreter with this one's sys.path: nothing of this process is inherited or
    re-run, unlike multiprocessing's spawn, which re-runs the parent's main script). target and args
    must pickle (target a module-level function); items travel pickled over a pipe. The child's
    exception is raised here; a child that dies without one (killed) raises PerceptionError; a
    consumer that stops early ends the child."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    child = subprocess.Popen([sys.executable, "-c", "from yoto_pipeline.perception.streams import _child_main; "
                              "_child_main()"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
    try:
        pickle.dump((target, args, depth), child.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        child.stdin.close()
        while True:
            try:
                kind, payload = pickle.load(child.stdout)
            except (EOFError, pickle.UnpicklingError):
                code = child.wait()
                raise PerceptionError(f"the child process of {getattr(target, '__name__', target)} ended "
                                      f"(exit code {code}) before its last item") from None
            if kind == _ITEM:
                yield payload
            elif kind == _DONE:
                return
            else:
                raise pickle.loads(payload)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
        child.stdout.close()


def _child_main() -> None:
    """The child's side: read (target, args, depth), write its items; a thread pickles and writes
    them while the generator computes the next ones. The protocol owns the original stdout; anything
    the libraries print goes to stderr."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    target, args, depth = pickle.load(sys.stdin.buffer)
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))

    def write() -> None:
        while True:
            entry = q.get()
            try:
                pickle.dump(entry, out, protocol=pickle.HIGHEST_PROTOCOL)
                out.flush()
            except (BrokenPipeError, OSError):   # the parent stopped reading: it ends us
                os._exit(0)
            if entry[0] != _ITEM:
                return

    writer = threading.Thread(target=write, name="stream-writer", daemon=True)
    writer.start()
    try:
        for item in target(*args):
            q.put((_ITEM, item))
        q.put((_DONE, None))
    except BaseException as exc:  # noqa: BLE001 - every failure goes to the parent, which raises it
        q.put((_ERROR, _picklable(exc)))
    writer.join()
    out.close()
def _picklable(exc: BaseException) -> bytes:
    """The exception pickled, or, where it does not survive pickling, a PerceptionError with its text."""
    try:
        blob = pickle.dumps(exc)
        pickle.loads(blob)
        return blob
    except Exception:  # noqa: BLE001
        return pickle.dumps(PerceptionError(f"{type(exc).__name__}: {exc}"))

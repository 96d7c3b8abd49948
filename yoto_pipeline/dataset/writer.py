"""Writer of the training zarr stores, in exactly the layout of dataset/layout.py.

    with DatasetWriter(path, n_episodes=E, keyframes=K, num_points=P, n_objects=n, attrs=attrs) as w:
        w.add(EpisodeBatch(...))      # any number of batches, E episodes in all
    info = w.info                     # dataset_version, bytes, ...

The store is built in a temporary sibling folder (".<name>.partial-<pid>-<uid>") and published
with renames when the last episode is in: the previous store is moved aside, the new one renamed
into place, the old one deleted. An exception inside the with-block (or a killed process) leaves
the previous store untouched; the next writer of the same path removes partial folders whose
process is gone and, if a crash fell exactly between the two renames, first puts the previous
store back.

The store's files -- group and array metadata, chunks -- are written here, byte for byte what
zarr-python writes for the same arrays (the tests compare), without zarr's per-call asynchronous
machinery, which takes several times the encoding itself. Arrays have their final shapes from the
start and are written chunk-aligned (batches are buffered until whole chunks of data/* and meta/*
are filled), so no chunk is read back and rewritten. Blosc-LZ4
with byte shuffle: fast enough for thousands of episodes per second, and deterministic (same
episodes, same bytes). dataset_version is the sha256 of every array's bytes in key order.

The layout's encoders live here too: pose -> 7-d action, pose -> 13-d proprioception.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numcodecs
import numpy as np

from ..artifacts import publish_dir, temp_sibling
from . import layout

GRAVITY = np.array([0.0, 0.0, -1.0])
COMPRESSOR = numcodecs.Blosc(cname="lz4", clevel=5, shuffle=numcodecs.Blosc.SHUFFLE)


class DatasetWriteError(RuntimeError):
    """A store cannot be written; the message names the store path and the array or attribute."""


# --------------------------------------------------------------------------- encoders

def matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors (axis * angle, angle in [0, pi]).
    Vectorized Shepperd quaternion extraction (the largest of w, x, y, z is computed first, so it
    is stable near half turns); ~5x faster than scipy's checked conversion on large batches."""
    R = np.asarray(R, float)
    lead = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    which = np.argmax(np.stack([tr, m00, m11, m22], axis=-1), axis=-1)
    q = np.empty((R.shape[0], 4))
    # each matrix through the branch of its largest component only (the same arithmetic per matrix
    # as computing all four and picking one)
    sel = which == 0
    if sel.any():
        r = R[sel]
        s = np.sqrt(np.maximum(1.0 + tr[sel], 1e-300)) * 2
        q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                           (r[:, 1, 0] - r[:, 0, 1]) / s], axis=-1)
    sel = which == 1
    if sel.any():
        r = R[sel]
        s = np.sqrt(np.maximum(1.0 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2], 1e-300)) * 2
        q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, 0.25 * s, (r[:, 0, 1] + r[:, 1, 0]) / s,
                           (r[:, 0, 2] + r[:, 2, 0]) / s], axis=-1)
    sel = which == 2
    if sel.any():
        r = R[sel]
        s = np.sqrt(np.maximum(1.0 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2], 1e-300)) * 2
        q[sel] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s, 0.25 * s,
                           (r[:, 1, 2] + r[:, 2, 1]) / s], axis=-1)
    sel = which == 3
    if sel.any():
        r = R[sel]
        s = np.sqrt(np.maximum(1.0 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2], 1e-300)) * 2
        q[sel] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                           (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s], axis=-1)
    q = q.reshape(*lead, 4)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)                      # w >= 0: angle in [0, pi]
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, q[..., :1])
    scale = np.where(n > 1e-12, angle / np.maximum(n, 1e-300), 2.0)   # small angles: rotvec ~ 2 v
    return v * scale


def poses_to_actions(T: np.ndarray, grip_closed: np.ndarray) -> np.ndarray:
    """(..., 4, 4) TCP poses and (...) closed flags -> (..., 7) [pos 3, rotvec 3, grip 1 closed / 0 open]."""
    T = np.asarray(T, float)
    lead = T.shape[:-2]
    rv = matrix_to_rotvec(T[..., :3, :3])
    g = np.asarray(grip_closed, float).reshape(*lead, 1)
    return np.concatenate([T[..., :3, 3], rv, g], axis=-1)


def poses_to_states(T: np.ndarray, opening_m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) TCP poses and (...) gripper openings (m) -> (..., 13) proprioception:
    [pos 3, R[:, 0] 3, R[:, 1] 3, gravity direction in the TCP frame 3 (R^T (0, 0, -1)), opening 1]."""
    T = np.asarray(T, float)
    R = T[..., :3, :3]
    g = np.einsum("...ji,j->...i", R, GRAVITY)
    o = np.asarray(opening_m, float)[..., None]
    return np.concatenate([T[..., :3, 3], R[..., :, 0], R[..., :, 1], g, o], axis=-1)


# --------------------------------------------------------------------------- episodes

@dataclass
class EpisodeBatch:
    """e episodes of K steps: the per-step arrays as (e, K, ...), the per-episode ones as (e, ...)."""
    action: np.ndarray             # (e, K, 14)
    state: np.ndarray              # (e, K, 26)
    moved: np.ndarray              # (e, K, 2)
    point_cloud: np.ndarray        # (e, P, 3)
    point_object: np.ndarray       # (e, P)
    scene_point_cloud: np.ndarray  # (e, P, 3)
    dense_action: np.ndarray       # (e, H, 14)
    source_rollout: np.ndarray     # (e,)
    object_transform: np.ndarray   # (e, n, 3)
    instance: np.ndarray           # (e, n)

    def __len__(self) -> int:
        return int(np.asarray(self.action).shape[0])


STEP_FIELDS = ("action", "state", "moved")
META_FIELDS = ("point_cloud", "point_object", "scene_point_cloud", "dense_action", "source_rollout",
               "object_transform", "instance")
META_DTYPES = {"episode_ends": "int64", "point_cloud": "float32", "point_object": "int8",
               "scene_point_cloud": "float32", "dense_action": "float32", "source_rollout": "int32",
               "object_transform": "float32", "instance": "int16"}


@dataclass(frozen=True)
class DatasetInfo:
    path: Path
    episodes: int
    steps: int
    bytes: int
    dataset_version: str

    @property
    def bytes_per_episode(self) -> float:
        return self.bytes / self.episodes if self.episodes else 0.0


def store_bytes(path: str | Path) -> int:
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


# --------------------------------------------------------------------------- atomic publication

def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover_and_clean(target: Path) -> None:
    """Before writing `target`: put a previous store back that a crash left moved aside (target
    missing, a ".<name>.old-*" sibling present), and remove partial and old siblings of
    processes that no longer run."""
    parent = target.parent
    if not parent.exists():
        return
    olds = sorted(parent.glob(f".{target.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if not target.exists() and olds:
        olds[-1].rename(target)
        olds = olds[:-1]
    for p in list(parent.glob(f".{target.name}.partial-*")) + olds:
        try:
            pid = int(p.name.rsplit("-", 2)[-2])
        except (ValueError, IndexError):
            continue
        if pid == os.getpid() or not _pid_alive(pid):
            shutil.rmtree(p, ignore_errors=True)


# --------------------------------------------------------------------------- zarr format 2, written directly

def _write_json(path: Path, obj) -> None:
    """A zarr format-2 metadata file as zarr-python writes it (2-space indented JSON)."""
    path.write_text(json.dumps(obj, indent=2))


def _write_group(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / ".zgroup", {"zarr_format": 2})
    _write_json(folder / ".zattrs", {})


def _array_metadata(shape: tuple, chunks: tuple, dtype: str) -> dict:
    """.zarray of a C-order array with the writer's compressor and fill value 0 -- the file zarr's
    create_array writes (tests/test_dataset_writer.py compares them byte for byte)."""
    dt = np.dtype(dtype)
    return {"shape": list(shape), "chunks": list(chunks), "dtype": dt.str,
            "fill_value": 0.0 if dt.kind == "f" else 0, "order": "C", "filters": None,
            "dimension_separator": ".", "compressor": COMPRESSOR.get_config(), "zarr_format": 2}


# --------------------------------------------------------------------------- the writer

class DatasetWriter:
    """Streams episodes into a new zarr store (format 2) and publishes it atomically."""

    def __init__(self, path: str | os.PathLike, *, n_episodes: int, keyframes: int, num_points: int,
                 n_objects: int, attrs: dict, dense_horizon: int = layout.DENSE_HORIZON):
        self.path = Path(path)
        missing = [k for k in layout.ATTRS if k not in attrs and k != "dataset_version"]
        if missing:
            raise DatasetWriteError(f"{self.path}: root attributes {missing} are missing (layout.ATTRS)")
        if n_episodes <= 0:
            raise DatasetWriteError(f"{self.path}: a store needs at least one episode, got {n_episodes}")
        self.E, self.K, self.P, self.n, self.H = int(n_episodes), int(keyframes), int(num_points), int(n_objects), \
            int(dense_horizon)
        self.attrs = dict(attrs)
        self.tmp: Path | None = None
        self.written = 0
        self.info: DatasetInfo | None = None
        self._buffers: dict[str, list[np.ndarray]] = {}
        self._flushed: dict[str, int] = {}
        self._hash: dict[str, "hashlib._Hash"] = {}

    # -- shapes of every array
    def _shapes(self) -> dict[str, tuple[tuple[int, ...], tuple[int, ...], str]]:
        T, E, P, n, H = self.E * self.K, self.E, self.P, self.n, self.H
        ce, cs = layout.CHUNK_EPISODES, layout.CHUNK_STEPS
        out = {}
        for key, (dtype, tail) in layout.DATA_KEYS.items():
            out[f"data/{key}"] = ((T, *tail), (cs, *tail), dtype)
        meta_tail = {"episode_ends": (), "point_cloud": (P, 3), "point_object": (P,), "scene_point_cloud": (P, 3),
                     "dense_action": (H, layout.ACTION_DIM), "source_rollout": (), "object_transform": (n, 3),
                     "instance": (n,)}
        assert set(meta_tail) == set(layout.META_KEYS)
        for key in layout.META_KEYS:
            tail = meta_tail[key]
            out[f"meta/{key}"] = ((E, *tail), (ce, *tail), META_DTYPES[key])
        return out

    def __enter__(self) -> "DatasetWriter":
        recover_and_clean(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temp_sibling(self.path)
        self._specs = self._shapes()
        _write_group(self.tmp)
        for name, (shape, chunks, dtype) in self._specs.items():
            folder = self.tmp / name
            if not (folder.parent / ".zgroup").exists():
                _write_group(folder.parent)
            folder.mkdir()
            _write_json(folder / ".zarray", _array_metadata(shape, chunks, dtype))
            _write_json(folder / ".zattrs", {})
            self._buffers[name] = []
            self._flushed[name] = 0
            self._hash[name] = hashlib.sha256()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
            return
        self.commit()

    def abort(self) -> None:
        if self.tmp is not None and self.tmp.exists():
            shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp = None

    # -- writing
    def _check(self, name: str, value: np.ndarray, shape: tuple, dtype: str) -> np.ndarray:
        v = np.asarray(value)
        if v.shape != shape:
            raise DatasetWriteError(f"{self.path}: batch array {name} has shape {v.shape}, expected {shape}")
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            raise DatasetWriteError(f"{self.path}: batch array {name} holds NaN or infinite values")
        return np.ascontiguousarray(v.astype(dtype, copy=False))

    def add(self, batch: EpisodeBatch) -> None:
        if self.tmp is None:
            raise DatasetWriteError(f"{self.path}: add() outside the with-block")
        e = len(batch)
        if self.written + e > self.E:
            raise DatasetWriteError(f"{self.path}: {self.written + e} episodes given for a store of {self.E}")
        K, P, n, H = self.K, self.P, self.n, self.H
        d = layout.DATA_KEYS
        steps = {
            "data/action": self._check("action", batch.action, (e, K, layout.ACTION_DIM), d["action"][0]),
            "data/state": self._check("state", batch.state, (e, K, layout.STATE_DIM), d["state"][0]),
            "data/moved": self._check("moved", batch.moved, (e, K, 2), d["moved"][0]),
        }
        steps["data/keyframe"] = np.tile(np.arange(K, dtype=np.int16), (e, 1))
        meta = {
            "meta/point_cloud": self._check("point_cloud", batch.point_cloud, (e, P, 3), "float32"),
            "meta/point_object": self._check("point_object", batch.point_object, (e, P), "int8"),
            "meta/scene_point_cloud": self._check("scene_point_cloud", batch.scene_point_cloud, (e, P, 3), "float32"),
            "meta/dense_action": self._check("dense_action", batch.dense_action, (e, H, layout.ACTION_DIM), "float32"),
            "meta/source_rollout": self._check("source_rollout", batch.source_rollout, (e,), "int32"),
            "meta/object_transform": self._check("object_transform", batch.object_transform, (e, n, 3), "float32"),
            "meta/instance": self._check("instance", batch.instance, (e, n), "int16"),
        }
        meta["meta/episode_ends"] = (K * (self.written + 1 + np.arange(e))).astype(np.int64)
        for name, v in steps.items():
            self._push(name, v.reshape(e * K, *v.shape[2:]), layout.CHUNK_STEPS)
        for name, v in meta.items():
            self._push(name, v, layout.CHUNK_EPISODES)
        self.written += e

    def _push(self, name: str, rows: np.ndarray, chunk: int, final: bool = False) -> None:
        buf = self._buffers[name]
        if len(rows):
            buf.append(rows)
            self._hash[name].update(rows.tobytes())
        have = sum(len(b) for b in buf)
        n_write = have if final else (have // chunk) * chunk
        if n_write == 0:
            return
        block = np.concatenate(buf) if len(buf) > 1 else buf[0]
        start = self._flushed[name]
        self._write_chunks(name, start, block[:n_write])
        self._flushed[name] = start + n_write
        self._buffers[name] = [block[n_write:]] if n_write < len(block) else []

    def _write_chunks(self, name: str, start: int, rows: np.ndarray) -> None:
        """Rows [start, start + len(rows)) of an array, start chunk-aligned, as zarr format-2 chunk
        files: each chunk (the last one padded with the fill value 0 to the full chunk shape)
        Blosc-encoded into `<dir>/<i>.0...`, and chunks that hold only the fill value left out --
        byte for byte what zarr writes (tests/test_dataset_writer.py compares), without zarr's
        per-chunk asynchronous machinery (about 4x the time of the encoding itself)."""
        shape, chunks, dtype = self._specs[name]
        c = chunks[0]
        folder = self.tmp / name
        tail = ".0" * (len(shape) - 1)
        for lo in range(0, len(rows), c):
            part = rows[lo:lo + c]
            if not part.any():
                continue  # zarr's write_empty_chunks=False: an all-fill chunk is not stored
            if len(part) < c:
                full = np.zeros((c, *part.shape[1:]), dtype)
                full[:len(part)] = part
                part = full
            key = f"{(start + lo) // c}{tail}"
            (folder / key).write_bytes(COMPRESSOR.encode(np.ascontiguousarray(part, dtype)))

    def commit(self) -> DatasetInfo:
        if self.tmp is None:
            raise DatasetWriteError(f"{self.path}: commit() without an open store")
        if self.written != self.E:
            self.abort()
            raise DatasetWriteError(f"{self.path}: {self.written} episodes written, the store was sized for {self.E}")
        for name in self._specs:
            self._push(name, np.zeros((0,)), 1, final=True)
        version = hashlib.sha256()
        for name in sorted(self._hash):
            version.update(name.encode() + self._hash[name].digest())
        attrs = {**self.attrs, "schema": layout.SCHEMA, "dataset_version": version.hexdigest()[:16]}
        _write_json(self.tmp / ".zattrs", attrs)
        tmp = self.tmp
        publish_dir(tmp, self.path)
        self.tmp = None
        self.info = DatasetInfo(self.path, self.E, self.E * self.K, store_bytes(self.path), attrs["dataset_version"])
        return self.info


def write_dataset(path: str | os.PathLike, batches, *, n_episodes: int, keyframes: int, num_points: int,
                  n_objects: int, attrs: dict) -> DatasetInfo:
    """Write an iterable of EpisodeBatch as one store (atomically)."""
    with DatasetWriter(path, n_episodes=n_episodes, keyframes=keyframes, num_points=num_points,
                       n_objects=n_objects, attrs=attrs) as w:
        for b in batches:
            w.add(b)
    assert w.info is not None
    return w.info


__all__ = ["COMPRESSOR", "DatasetInfo", "DatasetWriteError", "DatasetWriter", "EpisodeBatch", "matrix_to_rotvec",
           "poses_to_actions",
           "poses_to_states", "publish_dir", "recover_and_clean", "store_bytes", "write_dataset"]

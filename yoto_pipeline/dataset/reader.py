"""Read a training store (layout.py) with validation, and serve it to the policies as a torch Dataset.

open_store() checks the schema, the attributes, every key's dtype and shape and the step/episode
structure before any training starts, and says which store and key are wrong. The arrays are
loaded into memory once when they fit (MEMORY_FRACTION of the machine's RAM, the common case:
24,300 episodes x 1024 points is 300 MB per cloud kind); otherwise episodes are read from the zarr
chunks on demand.

PolicyDataset gives, per episode: the observation cloud (object-only or whole scene, subsampled
to the policy's point count by farthest-point sampling), the proprioception at step 0 and the
action sequence in the chosen ActionLayout, as torch tensors; batch() gathers many episodes at
once without a DataLoader.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import torch
import zarr

from ..policy.actions import ActionLayout
from ..policy.sampling import subsample
from . import layout as L
from . import remote

Observation = Literal["object", "scene"]
MEMORY_FRACTION = 0.25
CLOUD_KEYS: dict[str, str] = {"object": "point_cloud", "scene": "scene_point_cloud"}


class DatasetError(ValueError):
    """A store that does not follow yoto_pipeline/dataset/layout.py; the message names store and key."""


@dataclass(frozen=True)
class StoreInfo:
    """The validated root attributes and sizes of one store."""
    path: Path | str               # a local folder or an fsspec URL (dataset/remote.py)
    task: str
    synchronous: bool
    objects: tuple[str, ...]
    instances: dict[str, tuple[str, ...]]
    motion_mask: tuple[tuple[int, int], ...]
    keyframe_count: int
    num_points: int
    dense_horizon: int
    augmented: bool
    multiplier: int
    spec_hash: str
    dataset_version: str
    num_episodes: int
    num_steps: int
    # (K, 2) object index each action moves with (-1 the world); None in stores written before it
    action_anchor: tuple[tuple[int, int], ...] | None = None

    def action_layout(self, kind: str, arrangement: str) -> ActionLayout:
        return ActionLayout(kind=kind, arrangement=arrangement, motion_mask=self.motion_mask,  # type: ignore[arg-type]
                            synchronous=self.synchronous, dense_horizon=self.dense_horizon)


def resolve_store(dataset_dir: str | os.PathLike, augmented: bool) -> Path | str:
    """The store to read: dataset_dir itself when it is a zarr store, else the augmented or plain store
    inside the augmented_dataset asset folder (layout.AUGMENTED_STORE / PLAIN_STORE). dataset_dir may
    be an fsspec URL: a store, or a task folder under the datasets URL (its LATEST.json decides)."""
    name = L.AUGMENTED_STORE if augmented else L.PLAIN_STORE
    if remote.is_url(dataset_dir):
        url = str(dataset_dir)
        try:
            if remote.has_group(url):
                return url
            published = remote.latest(url)
        except remote.RemoteDatasetError as exc:
            raise DatasetError(str(exc)) from None
        if name not in published.stores:
            raise DatasetError(f"{url}/{remote.LATEST}: version {published.dataset_version} has no {name}")
        return published.stores[name]
    base = Path(dataset_dir)
    if (base / ".zgroup").exists():
        return base
    path = base / name
    if not (path / ".zgroup").exists():
        raise DatasetError(f"{path}: no zarr store here (wanted the {'augmented' if augmented else 'plain'} "
                           f"store of {base}); materialize augmented_dataset first")
    return path


def _memory_budget() -> int:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") * MEMORY_FRACTION)
    except (ValueError, OSError, AttributeError):
        return 2 << 30


class DatasetStore:
    """One validated store; arrays in memory (in_memory) or read per episode from zarr."""

    def __init__(self, path: Path | str, group: zarr.Group, info: StoreInfo, in_memory: bool):
        self.path = path
        self.info = info
        self.in_memory = in_memory
        self._group = group
        self._cache: dict[str, np.ndarray] = {}
        # the step arrays are small (T x 14): always in memory
        for key in L.DATA_KEYS:
            self._cache[f"data/{key}"] = np.asarray(group[f"data/{key}"][:])
        for key in ("episode_ends", "source_rollout", "object_transform", "instance", "point_object"):
            self._cache[f"meta/{key}"] = np.asarray(group[f"meta/{key}"][:])
        self.episode_starts = np.concatenate([[0], self._cache["meta/episode_ends"][:-1]]).astype(np.int64)

    # ------------------------------------------------------------------ raw access
    def array(self, key: str) -> np.ndarray:
        """A whole array as numpy (loaded once, then cached when the store is in memory)."""
        if key in self._cache:
            return self._cache[key]
        arr = np.asarray(self._group[key][:])
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise DatasetError(f"{self.path}: {key} holds a non-finite value at index {tuple(bad)}")
        if self.in_memory:
            self._cache[key] = arr
        return arr

    def rows(self, key: str, episodes: np.ndarray) -> np.ndarray:
        """Episode rows of a meta/ array, from memory or from the zarr chunks."""
        if self.in_memory or key in self._cache:
            return self.array(key)[episodes]
        arr = np.asarray(self._group[key].get_orthogonal_selection((np.asarray(episodes),)))
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise DatasetError(f"{self.path}: {key} holds a non-finite value in episodes {list(episodes)}")
        return arr

    # ------------------------------------------------------------------ per-episode views
    def keyposes(self, episodes: np.ndarray | None = None) -> np.ndarray:
        """(n, K, 2, 7) paired keyposes of the episodes."""
        ep = self._episodes(episodes)
        K = self.info.keyframe_count
        steps = self.episode_starts[ep][:, None] + np.arange(K)[None, :]
        return self._cache["data/action"][steps].reshape(len(ep), K, 2, L.ARM_ACTION_DIM)

    def initial_state(self, episodes: np.ndarray | None = None) -> np.ndarray:
        """(n, 26) proprioception at step 0 of the episodes."""
        ep = self._episodes(episodes)
        return self._cache["data/state"][self.episode_starts[ep]]

    def dense_actions(self, episodes: np.ndarray | None = None) -> np.ndarray:
        """(n, H, 2, 7) dense paired actions."""
        ep = self._episodes(episodes)
        arr = self.rows("meta/dense_action", ep)
        return arr.reshape(len(ep), self.info.dense_horizon, 2, L.ARM_ACTION_DIM)

    def clouds(self, observation: Observation, episodes: np.ndarray | None = None) -> np.ndarray:
        """(n, P, 3) object-only or whole-scene clouds."""
        if observation not in CLOUD_KEYS:
            raise DatasetError(f"observation must be one of {sorted(CLOUD_KEYS)}, got {observation!r}")
        return self.rows(f"meta/{CLOUD_KEYS[observation]}", self._episodes(episodes))

    def categories(self, episode: int) -> tuple[str, ...]:
        """Instance category of each object (attrs objects order) in an episode."""
        idx = self._cache["meta/instance"][episode]
        return tuple(self.info.instances[o][int(i)] for o, i in zip(self.info.objects, idx))

    def episodes_without(self, held_out: dict[str, Sequence[str]]) -> np.ndarray:
        """Indices of the episodes that use none of the held-out categories ({object: [category]})."""
        keep = np.ones(self.info.num_episodes, dtype=bool)
        inst = self._cache["meta/instance"]
        for j, obj in enumerate(self.info.objects):
            banned = [i for i, c in enumerate(self.info.instances[obj]) if c in set(held_out.get(obj, ()))]
            if banned:
                keep &= ~np.isin(inst[:, j], banned)
        return np.nonzero(keep)[0]

    def _episodes(self, episodes: np.ndarray | None) -> np.ndarray:
        if episodes is None:
            return np.arange(self.info.num_episodes)
        ep = np.asarray(episodes, dtype=np.int64)
        if ep.size and (ep.min() < 0 or ep.max() >= self.info.num_episodes):
            raise DatasetError(f"{self.path}: episode index out of range 0..{self.info.num_episodes - 1}")
        return ep


# ---------------------------------------------------------------------- open + validate

def _fail(path: Path | str, key: str, why: str) -> DatasetError:
    return DatasetError(f"{path}: {key}: {why}")


def _check_array(path: Path | str, group: zarr.Group, key: str, dtype: str, shape: tuple) -> zarr.Array:
    """shape: expected full shape with None for a free axis."""
    try:
        arr = group[key]
    except KeyError:
        raise _fail(path, key, "missing (see yoto_pipeline/dataset/layout.py)") from None
    if not isinstance(arr, zarr.Array):
        raise _fail(path, key, "is a group, expected an array")
    if np.dtype(arr.dtype) != np.dtype(dtype):
        raise _fail(path, key, f"dtype {arr.dtype}, expected {dtype}")
    if len(arr.shape) != len(shape) or any(w is not None and w != s for w, s in zip(shape, arr.shape)):
        want = "(" + ", ".join("*" if w is None else str(w) for w in shape) + ")"
        raise _fail(path, key, f"shape {tuple(arr.shape)}, expected {want}")
    return arr


def _attr(path: Path | str, attrs: dict, name: str, kind: type | tuple[type, ...]):
    if name not in attrs:
        raise _fail(path, f"attrs[{name!r}]", f"missing ({L.ATTRS.get(name, '')})")
    value = attrs[name]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise _fail(path, f"attrs[{name!r}]", f"expected {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def read_info(path: str | os.PathLike) -> tuple[zarr.Group, StoreInfo]:
    """Open a store read-only (a local folder or an fsspec URL) and validate everything except the big
    per-episode arrays' values."""
    url = remote.is_url(path)
    path = str(path) if url else Path(path)
    try:
        present = remote.has_group(path) if url else (path / ".zgroup").exists()
    except (OSError, remote.RemoteDatasetError) as exc:
        raise DatasetError(f"{path}: cannot be reached: {exc}") from exc
    if not present:
        raise DatasetError(f"{path}: not a zarr format-{L.ZARR_FORMAT} store (no .zgroup)")
    try:
        group = remote.open_group(path) if url else zarr.open_group(str(path), mode="r", zarr_format=L.ZARR_FORMAT)
    except Exception as exc:  # zarr raises many types for a broken store
        raise DatasetError(f"{path}: cannot be opened as a zarr group: {exc}") from exc
    attrs = dict(group.attrs)
    schema = attrs.get("schema")
    if schema != L.SCHEMA:
        raise _fail(path, "attrs['schema']", f"{schema!r}, expected {L.SCHEMA!r}")
    task = _attr(path, attrs, "task", str)
    synchronous = _attr(path, attrs, "synchronous", bool)
    objects = tuple(_attr(path, attrs, "objects", list))
    instances_raw = _attr(path, attrs, "instances", dict)
    mask_raw = _attr(path, attrs, "motion_mask", list)
    K = _attr(path, attrs, "keyframe_count", int)
    P = _attr(path, attrs, "num_points", int)
    H = _attr(path, attrs, "dense_horizon", int)
    augmented = _attr(path, attrs, "augmented", bool)
    multiplier = _attr(path, attrs, "multiplier", int)
    spec_hash = _attr(path, attrs, "spec_hash", str)
    version = _attr(path, attrs, "dataset_version", str)
    if not version:
        raise _fail(path, "attrs['dataset_version']", "empty")
    if set(instances_raw) != set(objects) or any(not isinstance(v, list) or not v for v in instances_raw.values()):
        raise _fail(path, "attrs['instances']", f"must map every object {list(objects)} to a non-empty "
                                                  f"list of categories, got {instances_raw!r}")
    if len(mask_raw) != K or any(not isinstance(m, list) or len(m) != 2 or any(v not in (0, 1) for v in m)
                                 for m in mask_raw):
        raise _fail(path, "attrs['motion_mask']", f"expected {K} pairs [C^L, C^R] in {{0, 1}}, got {mask_raw!r}")
    mask = tuple((int(a), int(b)) for a, b in mask_raw)

    ends = _check_array(path, group, "meta/episode_ends", "int64", (None,))
    E = int(ends.shape[0])
    if E == 0:
        raise _fail(path, "meta/episode_ends", "the store holds no episode")
    T = None
    for key, (dtype, tail) in L.DATA_KEYS.items():
        arr = _check_array(path, group, f"data/{key}", dtype, (T,) + tail)
        T = int(arr.shape[0])
    n_obj = len(objects)
    _check_array(path, group, "meta/point_cloud", "float32", (E, P, 3))
    _check_array(path, group, "meta/point_object", "int8", (E, P))
    _check_array(path, group, "meta/scene_point_cloud", "float32", (E, None, 3))
    _check_array(path, group, "meta/dense_action", "float32", (E, H, L.ACTION_DIM))
    _check_array(path, group, "meta/source_rollout", "int32", (E,))
    _check_array(path, group, "meta/object_transform", "float32", (E, n_obj, 3))
    _check_array(path, group, "meta/instance", "int16", (E, n_obj))

    # step / episode structure: every episode is the task's K keyframes in order, with the task's mask
    ends_v = np.asarray(ends[:])
    if np.any(np.diff(np.concatenate([[0], ends_v])) != K) or int(ends_v[-1]) != T:
        lens = np.diff(np.concatenate([[0], ends_v]))
        bad = int(np.argmax(lens != K)) if np.any(lens != K) else E - 1
        raise _fail(path, "meta/episode_ends", f"episode {bad} has {int(lens[bad])} steps and the steps end at "
                                               f"{int(ends_v[-1])} of {T}; every episode must hold K={K} keyframes")
    kf = np.asarray(group["data/keyframe"][:]).reshape(E, K)
    if np.any(kf != np.arange(K)[None]):
        e = int(np.argmax(np.any(kf != np.arange(K)[None], axis=1)))
        raise _fail(path, "data/keyframe", f"episode {e} has keyframes {kf[e].tolist()}, expected 0..{K - 1}")
    moved = np.asarray(group["data/moved"][:]).reshape(E, K, 2)
    if np.any(moved != np.asarray(mask, dtype=np.uint8)[None]):
        e, k = (int(v) for v in np.argwhere(np.any(moved != np.asarray(mask)[None], axis=2))[0])
        raise _fail(path, "data/moved", f"episode {e} keyframe {k} has mask {moved[e, k].tolist()}, "
                                        f"but attrs['motion_mask'] says {list(mask[k])}")
    for key in ("data/action", "data/state"):
        v = np.asarray(group[key][:])
        if not np.all(np.isfinite(v)):
            step = int(np.argwhere(~np.isfinite(v))[0][0])
            e = int(np.searchsorted(ends_v, step, side="right"))
            raise _fail(path, key, f"non-finite value at episode {e} keyframe {step - (ends_v[e - 1] if e else 0)}")
    inst = np.asarray(group["meta/instance"][:])
    for j, obj in enumerate(objects):
        n = len(instances_raw[obj])
        if inst.size and (inst[:, j].min() < 0 or inst[:, j].max() >= n):
            e = int(np.argmax((inst[:, j] < 0) | (inst[:, j] >= n)))
            raise _fail(path, "meta/instance", f"episode {e}: instance index {int(inst[e, j])} of object "
                                               f"{obj!r} is outside its {n} categories")
    anchor_raw = attrs.get("action_anchor")
    anchor = None
    if anchor_raw is not None:
        if (not isinstance(anchor_raw, list) or len(anchor_raw) != K
                or any(not isinstance(m, list) or len(m) != 2 or any(not isinstance(v, int) or not -1 <= v < n_obj
                                                                    for v in m) for m in anchor_raw)):
            raise _fail(path, "attrs['action_anchor']", f"expected {K} pairs of object indices in [-1, {n_obj}), "
                                                        f"got {anchor_raw!r}")
        anchor = tuple((int(a), int(b)) for a, b in anchor_raw)
    info = StoreInfo(path=path, task=task, synchronous=synchronous, objects=objects,
                     instances={o: tuple(instances_raw[o]) for o in objects}, motion_mask=mask,
                     keyframe_count=K, num_points=P, dense_horizon=H, augmented=augmented,
                     multiplier=multiplier, spec_hash=spec_hash, dataset_version=version,
                     num_episodes=E, num_steps=T, action_anchor=anchor)
    return group, info


def open_store(path: str | os.PathLike, in_memory: bool | None = None) -> DatasetStore:
    """Validate and open a store; in_memory None decides by size against MEMORY_FRACTION of RAM."""
    group, info = read_info(path)
    if in_memory is None:
        nbytes = sum(int(np.prod(group[f"meta/{k}"].shape)) * np.dtype(group[f"meta/{k}"].dtype).itemsize
                     for k in L.META_KEYS)
        in_memory = nbytes <= _memory_budget()
    return DatasetStore(info.path, group, info, in_memory)


# ---------------------------------------------------------------------- torch dataset

class PolicyDataset(torch.utils.data.Dataset):
    """Episodes of a store as (cloud, initial state, action sequence) for one policy configuration."""

    def __init__(self, store: DatasetStore, layout: ActionLayout, observation: Observation,
                 num_points: int, episodes: Sequence[int] | np.ndarray | None = None):
        info = store.info
        if layout.motion_mask != info.motion_mask or layout.synchronous != info.synchronous:
            raise DatasetError(f"{store.path}: the action layout's motion mask / synchrony do not match "
                               f"the store's ({list(info.motion_mask)}, synchronous={info.synchronous})")
        if layout.kind == "dense" and layout.dense_horizon != info.dense_horizon:
            raise DatasetError(f"{store.path}: layout dense horizon {layout.dense_horizon} != store's {info.dense_horizon}")
        available = store.rows(f"meta/{CLOUD_KEYS[observation]}", np.array([0])).shape[1]
        if num_points > available:
            raise DatasetError(f"{store.path}: meta/{CLOUD_KEYS[observation]} holds {available} points per "
                               f"episode, fewer than the {num_points} the policy wants")
        self.store = store
        self.layout = layout
        self.observation = observation
        self.num_points = int(num_points)
        self.episodes = (np.arange(info.num_episodes) if episodes is None
                         else np.asarray(episodes, dtype=np.int64))
        if self.episodes.size == 0:
            raise DatasetError(f"{store.path}: no episode left to train on (all held out?)")
        self._tensors: dict[str, torch.Tensor] | None = None
        if store.in_memory:
            self._tensors = self._gather(self.episodes)

    def __len__(self) -> int:
        return int(self.episodes.size)

    def _gather(self, episodes: np.ndarray) -> dict[str, torch.Tensor]:
        cloud = self.store.clouds(self.observation, episodes)
        # which object each point is: meta/point_object for the object cloud; the scene cloud stores
        # none, so every point of it is -1 (not attributed)
        labels = (self.store.rows("meta/point_object", episodes).astype(np.int64) if self.observation == "object"
                  else np.full(cloud.shape[:2], -1, np.int64))
        cloud, labels = subsample(cloud, self.num_points, labels=labels)
        state = self.store.initial_state(episodes).astype(np.float32)
        paired = (self.store.dense_actions(episodes) if self.layout.kind == "dense"
                  else self.store.keyposes(episodes))
        action = self.layout.encode(paired).astype(np.float32)
        return {"points": torch.from_numpy(np.ascontiguousarray(cloud)),
                "labels": torch.from_numpy(np.ascontiguousarray(labels)),
                "state": torch.from_numpy(np.ascontiguousarray(state)),
                "action": torch.from_numpy(np.ascontiguousarray(action)),
                "episode": torch.from_numpy(episodes.copy())}

    def batch(self, index: np.ndarray | Sequence[int]) -> dict[str, torch.Tensor]:
        """Stacked items for dataset positions `index` (not episode ids)."""
        idx = np.asarray(index, dtype=np.int64)
        if self._tensors is not None:
            t = torch.from_numpy(idx)
            return {k: v[t] for k, v in self._tensors.items()}
        return self._gather(self.episodes[idx])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"dataset position {i} out of range for {len(self)} episodes")
        out = self.batch(np.array([i % len(self)]))
        return {k: v[0] for k, v in out.items()}

    def all(self) -> dict[str, torch.Tensor]:
        """Every episode at once (the normalizer fit); gathers from zarr when not in memory."""
        if self._tensors is not None:
            return self._tensors
        return self._gather(self.episodes)

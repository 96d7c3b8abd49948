"""The zarr writer: the layout contract (keys, shapes, dtypes, chunks, attributes, zarr format 2),
atomic publication (an interrupted or killed write leaves the previous store intact, the next run
completes), byte determinism; the encoders and the point-cloud sampling."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import zarr

from yoto_pipeline.dataset import layout
from yoto_pipeline.dataset.pointcloud import (farthest_point_indices, farthest_point_indices_numpy, grouped_fps,
                                              quotas, voxel_downsample)
from yoto_pipeline.dataset.writer import (DatasetWriteError, DatasetWriter, EpisodeBatch, poses_to_actions,
                                          poses_to_states, recover_and_clean, write_dataset)

K, P, N_OBJ = 6, 32, 2
ATTRS = {"schema": layout.SCHEMA, "task": "t", "synchronous": False, "objects": ["a", "b"],
         "instances": {"a": ["x"], "b": ["y", "z"]}, "motion_mask": [[1, 0]] * K, "keyframe_count": K,
         "num_points": P, "dense_horizon": layout.DENSE_HORIZON, "augmented": True, "multiplier": 3,
         "spec_hash": "0123", "action_anchor": [[0, -1]] * K}


def batch(e: int, seed: int) -> EpisodeBatch:
    rng = np.random.default_rng(seed)
    return EpisodeBatch(
        action=rng.normal(size=(e, K, layout.ACTION_DIM)), state=rng.normal(size=(e, K, layout.STATE_DIM)),
        moved=rng.integers(0, 2, (e, K, 2)), point_cloud=rng.normal(size=(e, P, 3)),
        point_object=rng.integers(0, N_OBJ, (e, P)), scene_point_cloud=rng.normal(size=(e, P, 3)),
        dense_action=rng.normal(size=(e, layout.DENSE_HORIZON, layout.ACTION_DIM)),
        source_rollout=np.full(e, seed), object_transform=rng.normal(size=(e, N_OBJ, 3)),
        instance=rng.integers(0, 2, (e, N_OBJ)))


def write(path: Path, sizes=(50, 50, 30)) -> object:
    return write_dataset(path, (batch(e, i) for i, e in enumerate(sizes)), n_episodes=sum(sizes), keyframes=K,
                         num_points=P, n_objects=N_OBJ, attrs=ATTRS)


def split(b: EpisodeBatch, sizes) -> list[EpisodeBatch]:
    edges = np.cumsum([0, *sizes])
    return [EpisodeBatch(**{f: getattr(b, f)[lo:hi] for f in EpisodeBatch.__dataclass_fields__})
            for lo, hi in zip(edges[:-1], edges[1:])]


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_layout_keys_shapes_dtypes_and_attributes(tmp_path):
    info = write(tmp_path / "s.zarr")
    E, T = 130, 130 * K
    assert info.episodes == E and info.steps == T and info.bytes > 0
    assert json.loads((tmp_path / "s.zarr" / ".zgroup").read_text())["zarr_format"] == 2
    g = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")     # a minimal reader: zarr directly
    for key, (dtype, tail) in layout.DATA_KEYS.items():
        a = g[f"data/{key}"]
        assert a.shape == (T, *tail) and a.dtype == np.dtype(dtype) and a.chunks[0] == layout.CHUNK_STEPS, key
    shapes = {"episode_ends": (E,), "point_cloud": (E, P, 3), "point_object": (E, P),
              "scene_point_cloud": (E, P, 3), "dense_action": (E, layout.DENSE_HORIZON, layout.ACTION_DIM),
              "source_rollout": (E,), "object_transform": (E, N_OBJ, 3), "instance": (E, N_OBJ)}
    dtypes = {"episode_ends": "int64", "point_cloud": "float32", "point_object": "int8",
              "scene_point_cloud": "float32", "dense_action": "float32", "source_rollout": "int32",
              "object_transform": "float32", "instance": "int16"}
    assert set(shapes) == set(layout.META_KEYS)
    for key in layout.META_KEYS:
        a = g[f"meta/{key}"]
        assert a.shape == shapes[key] and a.dtype == np.dtype(dtypes[key]), key
        assert a.chunks[0] == layout.CHUNK_EPISODES
    assert set(layout.ATTRS) == set(g.attrs)
    assert g.attrs["dataset_version"] == info.dataset_version
    ends = g["meta/episode_ends"][:]
    assert ends[0] == K and ends[-1] == T and np.all(np.diff(ends) == K)
    assert np.array_equal(g["data/keyframe"][:K * 3], np.tile(np.arange(K), 3))
    # the values went where they belong, across batch and chunk boundaries
    b1 = batch(50, 1)
    assert np.allclose(g["data/action"][50 * K:100 * K], b1.action.reshape(-1, layout.ACTION_DIM).astype(np.float32))
    assert np.allclose(g["meta/point_cloud"][50:100], b1.point_cloud.astype(np.float32))
    assert list(g["meta/source_rollout"][[0, 60, 120]]) == [0, 1, 2]


def test_same_episodes_same_bytes(tmp_path):
    """Same episodes, same bytes -- also when they come in other batch sizes (chunk-aligned buffering)."""
    full = batch(130, 0)
    kw = dict(n_episodes=130, keyframes=K, num_points=P, n_objects=N_OBJ, attrs=ATTRS)
    a = write_dataset(tmp_path / "a.zarr", split(full, (50, 50, 30)), **kw)
    b = write_dataset(tmp_path / "b.zarr", split(full, (10, 90, 1, 29)), **kw)
    assert a.dataset_version == b.dataset_version
    assert snapshot(tmp_path / "a.zarr") == snapshot(tmp_path / "b.zarr")
    c = write_dataset(tmp_path / "c.zarr", [batch(130, 5)], **kw)
    assert c.dataset_version != a.dataset_version


def test_interrupted_write_keeps_the_previous_store(tmp_path):
    path = tmp_path / "s.zarr"
    write(path)
    before = snapshot(path)
    with pytest.raises(RuntimeError, match="boom"):
        with DatasetWriter(path, n_episodes=130, keyframes=K, num_points=P, n_objects=N_OBJ, attrs=ATTRS) as w:
            w.add(batch(50, 7))
            raise RuntimeError("boom")
    assert snapshot(path) == before
    assert not list(tmp_path.glob(".s.zarr.*"))             # no partial folder left behind
    with pytest.raises(DatasetWriteError, match="shape"):     # a bad batch fails the same way
        with DatasetWriter(path, n_episodes=130, keyframes=K, num_points=P, n_objects=N_OBJ, attrs=ATTRS) as w:
            w.add(batch(50, 7))
            bad = batch(1, 8)
            bad.point_cloud = bad.point_cloud[:, :5]
            w.add(bad)
    assert snapshot(path) == before
    with pytest.raises(DatasetWriteError, match="sized for"):  # too few episodes is not a store
        write_dataset(path, [batch(5, 1)], n_episodes=6, keyframes=K, num_points=P, n_objects=N_OBJ, attrs=ATTRS)
    assert snapshot(path) == before
    info = write(path, sizes=(20, 20))                       # a re-run completes
    assert info.episodes == 40 and snapshot(path) != before


def test_killed_writer_leaves_the_previous_store_and_the_next_run_cleans_up(tmp_path):
    path = tmp_path / "s.zarr"
    write(path)
    before = snapshot(path)
    child = f"""
import os, sys, numpy as np
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
from test_dataset_writer import ATTRS, K, P, N_OBJ, batch
from yoto_pipeline.dataset.writer import DatasetWriter
w = DatasetWriter({str(path)!r}, n_episodes=130, keyframes=K, num_points=P, n_objects=N_OBJ, attrs=ATTRS).__enter__()
w.add(batch(128, 3))
os.kill(os.getpid(), 9)
"""
    proc = subprocess.run([sys.executable, "-c", child], cwd=str(Path(__file__).resolve().parents[1]))
    assert proc.returncode == -9
    assert snapshot(path) == before
    assert len(list(tmp_path.glob(".s.zarr.partial-*"))) == 1    # what the killed run left
    info = write(path, sizes=(10,))
    assert info.episodes == 10 and not list(tmp_path.glob(".s.zarr.partial-*"))


def test_crash_between_the_renames_is_recovered(tmp_path):
    path = tmp_path / "s.zarr"
    write(path)
    before = snapshot(path)
    aside = tmp_path / f".s.zarr.old-{os.getpid() + 10_000_000}-deadbeef"   # a process that no longer runs
    path.rename(aside)
    recover_and_clean(path)
    assert snapshot(path) == before and not aside.exists()


def test_encoders():
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]              # 90 deg about z
    T[:3, 3] = [0.1, 0.2, 0.3]
    a = poses_to_actions(T[None], np.array([1]))[0]
    assert np.allclose(a, [0.1, 0.2, 0.3, 0, 0, np.pi / 2, 1])
    flip = np.diag([1.0, -1.0, -1.0, 1.0])                       # approach pointing down
    s = poses_to_states(np.stack([T, flip]), np.array([0.08, 0.0]))
    assert np.allclose(s[0, 3:9], [0, 1, 0, -1, 0, 0]) and np.allclose(s[0, 9:12], [0, 0, -1])
    assert np.allclose(s[1, 9:12], [0, 0, 1]) and s[0, 12] == 0.08   # gravity along the TCP's approach


def test_point_sampling():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(700, 3))
    assert np.array_equal(farthest_point_indices(pts, 128), np.sort(farthest_point_indices_numpy(pts, 128)))
    pad = farthest_point_indices(pts[:50], 80)
    assert len(pad) == 80 and set(pad[:50]) == set(range(50))   # every point once, then repeats
    # FPS spreads: the sample's nearest-neighbour spacing beats a random subset's
    from scipy.spatial import cKDTree
    fps = pts[farthest_point_indices(pts, 64)]
    rnd = pts[rng.choice(700, 64, replace=False)]
    assert cKDTree(fps).query(fps, k=2)[0][:, 1].min() > cKDTree(rnd).query(rnd, k=2)[0][:, 1].min()
    q = quotas([600, 200, 0], 256)
    assert q.sum() == 256 and q[2] == 0 and q[0] > q[1] >= 25
    labels = np.r_[np.zeros(600, int), np.ones(100, int)]
    idx = grouped_fps(pts, labels, [0, 1], 100)
    assert len(idx) == 100 and set(labels[idx]) == {0, 1} and (labels[idx] == 1).sum() >= 10
    v = voxel_downsample(np.array([[0.0, 0, 0], [0.001, 0, 0], [0.02, 0, 0]]), 0.005)
    assert list(v) == [0, 2]


def test_store_files_are_what_zarr_writes(tmp_path):
    """The writer writes the store's files itself; every file -- group and array metadata, the
    attributes, the chunks (the padded last one; the all-zero ones left out) -- equals what zarr's
    own group, array and attribute writes give for the same rows."""
    b = batch(130, 3)
    b.object_transform[:] = 0.0        # an all-fill array: zarr stores no chunk of it
    info = write_dataset(tmp_path / "w.zarr", split(b, (70, 60)), n_episodes=130, keyframes=K, num_points=P,
                         n_objects=N_OBJ, attrs=ATTRS)
    ref = tmp_path / "ref.zarr"
    g = zarr.open_group(str(tmp_path / "w.zarr"), mode="r")
    root = zarr.open_group(str(ref), mode="w", zarr_format=layout.ZARR_FORMAT)
    from yoto_pipeline.dataset.writer import COMPRESSOR
    for name in [*(f"data/{k}" for k in layout.DATA_KEYS), *(f"meta/{k}" for k in layout.META_KEYS)]:
        src = g[name]
        dst = root.create_array(name, shape=src.shape, chunks=src.chunks, dtype=src.dtype, compressors=COMPRESSOR,
                                fill_value=0)
        dst[:] = src[:]
    root.attrs.update(dict(g.attrs))
    mine, theirs = snapshot(tmp_path / "w.zarr"), snapshot(ref)
    assert sorted(mine) == sorted(theirs)
    assert "meta/object_transform/0.0.0" not in mine and not g["meta/object_transform"][:].any()
    for k in theirs:
        assert mine[k] == theirs[k], k
    assert info.episodes == 130 and g.attrs["dataset_version"] == info.dataset_version

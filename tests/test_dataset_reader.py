"""The store reader: schema/key/shape validation with errors that name store and key, per-episode
views, the torch Dataset in every action representation, lazy vs in-memory access."""
import shutil

import numpy as np
import pytest
import torch
import zarr

from dataset_fixtures import toy_async, toy_sync, write_dataset_dir, write_store
from yoto_pipeline.dataset import layout as L
from yoto_pipeline.dataset.reader import DatasetError, PolicyDataset, open_store, resolve_store


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    return write_store(tmp_path_factory.mktemp("ds") / "aug.zarr", toy_async(), rollouts=3, multiplier=2,
                       num_points=96, dense_horizon=32)


def _copy(src, tmp_path):
    dst = tmp_path / "copy.zarr"
    shutil.copytree(src, dst)
    return dst


def _rewrite(path, key, value):
    g = zarr.open_group(str(path), mode="r+", zarr_format=2)
    del g[key]
    arr = g.create_array(key, shape=value.shape, dtype=value.dtype, chunks=value.shape or (1,))
    arr[...] = value


def test_open_reads_attrs_and_episode_views(store_path):
    s = open_store(store_path)
    info = s.info
    assert (info.task, info.synchronous, info.keyframe_count, info.num_points) == ("toy_async", False, 6, 96)
    assert info.num_episodes == 9 and info.num_steps == 54 and info.augmented and info.multiplier == 2
    assert info.motion_mask == toy_async().motion_mask and len(info.dataset_version) == 16
    kp = s.keyposes()
    assert kp.shape == (9, 6, 2, 7)
    np.testing.assert_array_equal(kp[4].reshape(6, 14), s.array("data/action")[24:30])
    np.testing.assert_array_equal(s.initial_state()[4], s.array("data/state")[24])
    assert s.clouds("object").shape == (9, 96, 3) and s.clouds("scene").shape == (9, 96, 3)
    assert s.dense_actions().shape == (9, 32, 2, 7)
    assert s.categories(0) == ("small_cabinet", "tea")
    # the object each action moves with (-1, the world, while an arm is still at home)
    assert info.action_anchor is not None and len(info.action_anchor) == 6
    assert info.action_anchor[0][0] == -1 and all(-1 <= v < 2 for m in info.action_anchor for v in m)


@pytest.mark.parametrize("kind,arrangement,obs,shape", [
    ("keyframes", "reorganized", "object", (6, 1, 7)),
    ("keyframes", "paired", "scene", (6, 2, 7)),
    ("dense", "paired", "scene", (32, 2, 7)),
])
def test_dataset_items_in_each_representation(store_path, kind, arrangement, obs, shape):
    s = open_store(store_path)
    ds = PolicyDataset(s, s.info.action_layout(kind, arrangement), obs, 48)
    item = ds[3]
    assert item["points"].shape == (48, 3) and item["points"].dtype == torch.float32
    assert item["state"].shape == (26,) and item["action"].shape == shape and int(item["episode"]) == 3
    # the 48 points are a subset of the stored cloud (farthest-point sample)
    full = torch.from_numpy(s.clouds(obs)[3])
    assert (item["points"][:, None, :] == full[None]).all(-1).any(1).all()
    # each keeps its object label (the object cloud's meta/point_object; the scene cloud has none)
    if obs == "object":
        where = (item["points"][:, None, :] == full[None]).all(-1).float().argmax(1).numpy()
        np.testing.assert_array_equal(item["labels"].numpy(), s.array("meta/point_object")[3][where])
    else:
        assert (item["labels"] == -1).all()
    batch = ds.batch(np.array([0, 5, 7]))
    assert batch["action"].shape == (3,) + shape
    torch.testing.assert_close(batch["action"][1], ds[5]["action"])


def test_lazy_reading_matches_in_memory(store_path):
    mem, lazy = open_store(store_path, in_memory=True), open_store(store_path, in_memory=False)
    lay = mem.info.action_layout("dense", "paired")
    a = PolicyDataset(mem, lay, "scene", 64, episodes=[1, 4, 8]).batch(np.array([2, 0]))
    b = PolicyDataset(lazy, lay, "scene", 64, episodes=[1, 4, 8]).batch(np.array([2, 0]))
    for k in a:
        torch.testing.assert_close(a[k], b[k])


def test_held_out_categories_and_point_count(store_path):
    s = open_store(store_path)
    keep = s.episodes_without({"item": ["tea"]})
    assert len(keep) > 0 and all("tea" not in s.categories(int(e)) for e in keep)
    assert len(keep) < s.info.num_episodes
    with pytest.raises(DatasetError, match="fewer than the 128"):
        PolicyDataset(s, s.info.action_layout("keyframes", "paired"), "object", 128)
    with pytest.raises(DatasetError, match="no episode left"):
        PolicyDataset(s, s.info.action_layout("keyframes", "paired"), "object", 32, episodes=[])


def test_resolve_store_picks_augmented_or_plain(tmp_path):
    folder = write_dataset_dir(tmp_path / "asset", toy_sync(), rollouts=2, multiplier=1, num_points=32)
    assert resolve_store(folder, True).name == L.AUGMENTED_STORE
    assert resolve_store(folder, False).name == L.PLAIN_STORE
    assert not open_store(resolve_store(folder, False)).info.augmented
    with pytest.raises(DatasetError, match="materialize augmented_dataset"):
        resolve_store(tmp_path / "missing", True)


@pytest.mark.parametrize("breakage,match", [
    (lambda p: shutil.rmtree(p / "data" / "state"), "data/state: missing"),
    (lambda p: _rewrite(p, "data/action", np.zeros((54, 14), np.float64)), "data/action: dtype float64"),
    (lambda p: _rewrite(p, "meta/point_cloud", np.zeros((9, 96, 2), np.float32)), r"meta/point_cloud: shape \(9, 96, 2\)"),
    (lambda p: zarr.open_group(str(p), mode="r+", zarr_format=2).attrs.update({"schema": "other/1"}), "schema"),
    (lambda p: zarr.open_group(str(p), mode="r+", zarr_format=2).attrs.update({"dataset_version": ""}), "dataset_version"),
    (lambda p: _rewrite(p, "meta/episode_ends", np.array([6, 12, 19, 24, 30, 36, 42, 48, 54], np.int64)),
     "episode 2 has 7 steps"),
    (lambda p: _rewrite(p, "data/moved", np.tile(np.array([[1, 1]], np.uint8), (54, 1))),
     r"episode 0 keyframe 0 has mask \[1, 1\]"),
    (lambda p: _rewrite(p, "data/keyframe", np.tile(np.arange(6, dtype=np.int16)[::-1], 9)), "data/keyframe: episode 0"),
    (lambda p: _rewrite(p, "meta/instance", np.full((9, 2), 7, np.int16)), "instance index 7"),
    (lambda p: zarr.open_group(str(p), mode="r+", zarr_format=2).attrs.update({"action_anchor": [[0, 5]] * 6}),
     r"attrs\['action_anchor'\]: expected 6 pairs of object indices in \[-1, 2\)"),
])
def test_validation_errors_name_store_and_key(store_path, tmp_path, breakage, match):
    p = _copy(store_path, tmp_path)
    breakage(p)
    with pytest.raises(DatasetError, match=match) as err:
        open_store(p)
    assert str(p) in str(err.value)


def test_non_finite_action_names_episode_and_keyframe(store_path, tmp_path):
    p = _copy(store_path, tmp_path)
    bad = np.asarray(zarr.open_group(str(p), mode="r", zarr_format=2)["data/action"][:])
    bad[15, 3] = np.nan                           # episode 2, keyframe 3
    _rewrite(p, "data/action", bad)
    with pytest.raises(DatasetError, match="episode 2 keyframe 3"):
        open_store(p)


def test_not_a_store(tmp_path):
    with pytest.raises(DatasetError, match="not a zarr"):
        open_store(tmp_path)


def test_farthest_point_sample_numpy_and_torch_agree_and_ignore_similarity_transforms():
    from yoto_pipeline.policy.rotations import random_rotation
    from yoto_pipeline.policy.sampling import farthest_point_indices, farthest_point_indices_np, subsample
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(300, 3)).astype(np.float32)
    a = farthest_point_indices_np(cloud, 40)
    b = farthest_point_indices(torch.from_numpy(cloud)[None], 40)[0].numpy()
    np.testing.assert_array_equal(a, b)
    assert len(set(a.tolist())) == 40
    moved = (cloud @ random_rotation(rng).T * 1.7 + 0.3).astype(np.float32)
    np.testing.assert_array_equal(farthest_point_indices_np(moved, 40), a)
    np.testing.assert_array_equal(subsample(cloud, 40), cloud[a])
    np.testing.assert_array_equal(subsample(cloud[None], 40)[0], cloud[a])
    with pytest.raises(ValueError, match="cannot sample"):
        farthest_point_indices_np(cloud, 301)

"""Geometric augmentation: the table transforms, augmented keyposes equal to the keyposes of a
scene with the object really moved (rotation included), valid ranges, the reach limit, and the
datasets stage end to end (both stores, byte determinism)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from scipy.spatial.transform import Rotation

from yoto_pipeline.dataset import layout
from yoto_pipeline.motion.ik import arm_solvers
from yoto_pipeline.motion.keyposes import pose2d_matrix, scene_frames
from yoto_pipeline.proliferate import ProliferationError
from yoto_pipeline.proliferate.augment import (SUMMARY_FILE, DatasetSummary, _line_ok, build_datasets, episodes,
                                               prepare, reach_limited_box, table_transforms)
from yoto_pipeline.proliferate.inject import inject
from yoto_pipeline.proliferate.reference import reference_keyframes
from yoto_pipeline.proliferate.rollout import edit_keyposes, frame_edits, holding_actions, rollout_arrays, run_rollout
from yoto_pipeline.proliferate.valid_range import FILE as RANGES_FILE, measure_valid_ranges
from yoto_pipeline.spec import load_task
from yoto_pipeline.spec.models import Pose2D
from yoto_pipeline.world.scene import build_scene

SPECS = Path(__file__).resolve().parents[1] / "task_specs"
LID = load_task(SPECS / "uncover_lid.yaml")
KEYS = ["g0__storage_box", "g8__gift_box"]   # opposite corners of the grid, two instances


@pytest.fixture(scope="module")
def lid():
    motion = inject(LID, reference_keyframes(LID), None, video=False)
    rollouts = [run_rollout(LID, motion, k, None, video=False) for k in KEYS]
    assert all(r.success for r in rollouts), [r.summary() for r in rollouts]
    return motion, rollouts


def test_table_transform_moves_a_body_like_its_placement():
    pivots = np.array([[0.1, -0.05]])
    params = np.array([[[0.02, -0.01, np.radians(30.0)]]])
    D = table_transforms(params, pivots)
    assert D.shape == (1, 2, 4, 4) and np.allclose(D[0, 1], np.eye(4))   # the extra one: the world
    body = pose2d_matrix((0.1, -0.05), 10.0)
    assert np.allclose(D[0, 0] @ body, pose2d_matrix((0.12, -0.06), 40.0), atol=1e-12)
    assert np.allclose(table_transforms(np.zeros((3, 1, 3)), pivots)[:, 0], np.eye(4))


def test_augmented_keyposes_are_those_of_the_moved_scene(lid):
    """A transform (dx, dy, dyaw) of the box gives the keyposes that editing the injected motion
    for a scene with the box really placed there gives, rotation included."""
    motion, rollouts = lid
    res = rollouts[0]
    arrays = rollout_arrays(res)
    prep = prepare(0, res, arrays, 256, 1)
    dx, dy, dyaw = 0.015, -0.01, np.radians(7.0)
    batch = episodes(prep, np.array([[[dx, dy, dyaw]]]))
    x, y, yaw = res.poses["lidded_box"]
    moved = Pose2D(xy=(x + dx, y + dy), yaw_deg=yaw + np.degrees(dyaw))
    scene = build_scene(LID, res.instances, {"lidded_box": moved})
    expect_poses, closed, _ = holding_actions(motion, edit_keyposes(motion, frame_edits(motion, scene_frames(scene))),
                                              {"lidded_box": 0})
    act = batch.action[0]
    for i in range(2):
        a = act[:, 7 * i: 7 * (i + 1)]
        assert np.allclose(a[:, :3], expect_poses[:, i, :3, 3], atol=1e-9)
        R = Rotation.from_rotvec(a[:, 3:6]).as_matrix()
        assert np.allclose(R, expect_poses[:, i, :3, :3], atol=1e-9)
        assert np.array_equal(a[:, 6], closed[:, i])
    # the cloud moved rigidly with the box: its points are unchanged in the box's frame
    T_old = arrays.object_poses[0]
    T_new = scene_frames(scene)["lidded_box/body"]
    before = arrays.object_points[prep.obj_idx]
    after = batch.point_cloud[0]
    local = lambda T, p: (p - T[:3, 3]) @ T[:3, :3]   # noqa: E731
    assert np.allclose(local(T_old, before), local(T_new, after), atol=1e-5)
    # the executed trajectory moves with the box from the first keyframe on (before it: blended from the world)
    D = table_transforms(np.array([[[dx, dy, dyaw]]]), prep.pivots)[0, 0]
    later = arrays.dense_segment >= 1
    pos = arrays.dense_poses[later][:, :, :3, 3] @ D[:3, :3].T + D[:3, 3]
    assert np.allclose(batch.dense_action[0][later][:, [0, 1, 2]], pos[:, 0], atol=1e-6)
    assert np.allclose(batch.dense_action[0][later][:, [7, 8, 9]], pos[:, 1], atol=1e-6)
    # untransformed episodes are the rollout as recorded
    plain = episodes(prep, np.zeros((1, 1, 3)))
    assert np.allclose(plain.action[0], arrays.action, atol=1e-6)
    assert np.allclose(plain.state[0], arrays.state, atol=1e-6)


def test_valid_ranges_come_from_the_verified_cells(lid):
    _, rollouts = lid
    failed = rollouts[0].model_copy(update={"success": False, "partition": "g4__shoe_box",
                                            "poses": {"lidded_box": (-0.06, 0.0, 0.0)}})
    ranges = measure_valid_ranges(LID, [*rollouts, failed])
    r = ranges.objects["lidded_box"]
    assert r.verified_xy == [(-0.09, -0.03), (-0.03, 0.03)] and r.failed_xy == [(-0.06, 0.0)]
    assert r.x == (-0.09, -0.03) and r.y == (-0.03, 0.03)
    (dx, dy) = r.displacement((-0.09, -0.03), (-0.02, 0.02), (-0.02, 0.02))
    assert dx == (0.0, 0.02) and dy == (0.0, 0.02)        # no farther out than the verified corner
    with pytest.raises(ProliferationError, match="no_successful_rollout"):
        measure_valid_ranges(LID, [failed])


def test_reach_limit_shrinks_an_unreachable_box(lid):
    _, rollouts = lid
    prep = prepare(0, rollouts[0], rollout_arrays(rollouts[0]), 128, 1)
    solvers = arm_solvers(LID.workcell)
    small = np.array([[[-0.01, 0.01], [-0.01, 0.01], [-0.05, 0.05]]])
    kept, scale = reach_limited_box(prep, small, solvers)
    assert scale == [1.0] and np.array_equal(kept, small)
    huge = np.array([[[-1.5, 1.5], [-1.5, 1.5], [0.0, 0.0]]])
    cut, scale = reach_limited_box(prep, huge, solvers)
    assert scale[0] < 1.0 and np.abs(cut).max() < 1.5


def test_held_line_check(lid):
    """The executor carries with a closed gripper along straight TCP lines; the reach check asks
    the same of the transformed keyposes."""
    _, rollouts = lid
    a = rollout_arrays(rollouts[0])
    ik = arm_solvers(LID.workcell)["L"]
    T0, q0 = a.keyposes[5, 0], a.q[5, 0]
    up = T0.copy()
    up[2, 3] += 0.05
    assert _line_ok(ik, T0, up, q0)
    far = T0.copy()
    far[:3, 3] += [0.0, 0.0, 1.2]                       # out of reach at the end of the line
    assert not _line_ok(ik, T0, far, q0)


def test_build_datasets_writes_both_stores_deterministically(lid, tmp_path):
    _, rollouts = lid
    s1 = build_datasets(LID, rollouts, "quick", tmp_path / "a")
    s2 = build_datasets(LID, list(reversed(rollouts)), "quick", tmp_path / "b")
    prof = LID.spec.training.profiles["quick"]
    M, P = prof.augmentation_multiplier, prof.num_points
    assert s1.rollouts_used == s2.rollouts_used and len(s1.rollouts_used) == 2
    assert s1.plain.episodes == 2 and s1.augmented.episodes == 2 * M
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert {layout.PLAIN_STORE, layout.AUGMENTED_STORE, SUMMARY_FILE, RANGES_FILE} <= {f.parts[0] for f in files}
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert DatasetSummary.load(tmp_path / "a") == s1.model_copy(update={"timings": {}})
    g = zarr.open_group(str(tmp_path / "a" / layout.AUGMENTED_STORE), mode="r")
    assert g.attrs["augmented"] is True and g.attrs["multiplier"] == M and g.attrs["num_points"] == P
    tr = g["meta/object_transform"][:]
    assert np.abs(tr[..., :2]).max() <= 0.02 + 1e-6 and np.abs(tr[..., 2]).max() <= np.radians(8.0) + 1e-6
    assert (np.abs(tr).reshape(len(tr), -1).max(axis=1) > 1e-4).all()   # every episode is a new placement
    assert list(g["meta/source_rollout"][:]) == [0] * M + [1] * M
    assert g["meta/point_cloud"].shape == (2 * M, P, 3)
    plain = zarr.open_group(str(tmp_path / "a" / layout.PLAIN_STORE), mode="r")
    assert plain.attrs["augmented"] is False and not np.any(plain["meta/object_transform"][:])
    assert g.attrs["dataset_version"] != plain.attrs["dataset_version"]

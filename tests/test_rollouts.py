"""Auto-rollouts: partitions, the keypose edit T_obj_new . T_obj_src^-1 . T_eef_src (rotation
included), a rollout on a moved/swapped object with its recorded arrays and files, a failing
rollout's report, byte determinism."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.artifacts import rollout_partition_keys
from yoto_pipeline.dataset import layout
from yoto_pipeline.motion.keyposes import scene_frames
from yoto_pipeline.proliferate import ProliferationError
from yoto_pipeline.proliferate.inject import inject
from yoto_pipeline.proliferate.reference import reference_keyframes
from yoto_pipeline.proliferate.rollout import (ARRAYS_FILE, RESULT_FILE, VIDEO_FILE, RolloutArrays, RolloutResult,
                                               edit_keyposes, frame_edits, parse_partition, partition_order,
                                               rollout_arrays, run_rollout, select_partitions)
from yoto_pipeline.spec import load_task
from yoto_pipeline.spec.models import Pose2D
from yoto_pipeline.world.scene import build_scene

SPECS = Path(__file__).resolve().parents[1] / "task_specs"
LID = load_task(SPECS / "uncover_lid.yaml")
DRAWER = load_task(SPECS / "pull_drawer.yaml")


@pytest.fixture(scope="module")
def lid_motion():
    return inject(LID, reference_keyframes(LID), None, video=False)


def test_partitions_parse_and_spread():
    spec = DRAWER.spec
    keys = rollout_partition_keys(spec)
    grid, inst = parse_partition(spec, "g2-1__bamboo_drawer-tea_box")
    assert grid == {"drawer": 2, "item": 1} and inst == {"drawer": "bamboo_drawer", "item": "tea_box"}
    with pytest.raises(ProliferationError, match="not a rollout partition"):
        parse_partition(spec, "g9-9__bamboo_drawer-tea_box")
    order = partition_order(spec)
    assert sorted(order) == sorted(keys) and len(order) == len(keys) == 243
    first = [parse_partition(spec, k) for k in select_partitions(spec, 4)]
    # the first few spread over both the grid and the instances
    assert len({tuple(g.values()) for g, _ in first}) == 4
    assert len({tuple(i.values()) for _, i in first}) == 4


def test_keypose_edit_is_the_rigid_object_motion_with_rotation(lid_motion):
    """Same instance, object moved and turned 25 deg: every anchored keypose becomes
    T_obj_new . T_obj_src^-1 . T_eef_src; world-anchored ones stay."""
    spec = LID.spec
    src = spec.placement.objects["lidded_box"].teach
    new = Pose2D(xy=(src.xy[0] + 0.03, src.xy[1] - 0.02), yaw_deg=src.yaw_deg + 25.0)
    scene = build_scene(LID, lid_motion.instances, {"lidded_box": new})
    frames_new = scene_frames(scene)
    frames_src = scene_frames(build_scene(LID, lid_motion.instances))
    T_obj = frames_new["lidded_box/body"] @ np.linalg.inv(frames_src["lidded_box/body"])
    c, s = np.cos(np.radians(25.0)), np.sin(np.radians(25.0))
    assert np.allclose(T_obj[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-9)
    edited = edit_keyposes(lid_motion, frame_edits(lid_motion, frames_new))
    src_poses = lid_motion.world_poses()
    for k, kp in enumerate(lid_motion.keyposes):
        for i, a in enumerate(("L", "R")):
            expect = T_obj @ src_poses[k, i] if kp[a].anchor != "world" else src_poses[k, i]
            assert np.allclose(edited[k, i], expect, atol=1e-9), (k, a)
    # the approach axis turned with the box (rotation included, not only an offset)
    z_src, z_new = src_poses[0, 0, :3, 1], edited[0, 0, :3, 1]
    assert np.degrees(np.arccos(np.clip(z_src @ z_new, -1, 1))) == pytest.approx(25.0, abs=1e-6)


def test_a_carried_bottle_pours_from_where_the_teaching_poured_whatever_its_height():
    """Perception's keyframes (no named frames) of pour_water: the bottle is grasped by its body
    frame (the nearest), so a shorter bottle held as high above its footprint holds its mouth
    nearer the hand. The pour is a keypose at work on the mug: its working frame is the bottle's
    mouth, and on the 18 cm juice bottle the edit lifts the hand along the tilted bottle so that
    the mouth lands where the 20 cm teaching bottle's did (moved with the grasp frame); the mug,
    brought to the bottle held up, follows the bottle's body."""
    pour = load_task(SPECS / "pour_water.yaml")
    bare = reference_keyframes(pour).model_copy(update={"diagnostics": {}})
    motion = inject(pour, bare, None, video=False)
    assert motion.passed, motion.summary()
    kp = motion.keyposes
    assert (kp[7]["L"].anchor, kp[7]["L"].working_frame, kp[7]["L"].grasp_keyframe) == \
        ("water_bottle/body", "water_bottle/mouth", 4)
    assert kp[6]["R"].anchor == "water_bottle/body"
    assert all(kp[k]["L"].working_frame is None for k in (4, 5, 9, 10))   # the grasp, the lift, the release
    src = motion.world_poses()
    teach_frames = scene_frames(build_scene(pour, motion.instances))
    same = edit_keyposes(motion, frame_edits(motion, teach_frames))
    assert np.allclose(same, src, atol=1e-9)                             # the teaching's instance: no change
    short = scene_frames(build_scene(pour, {**motion.instances, "water_bottle": "juice_bottle"}))
    edits = frame_edits(motion, short)
    edited = edit_keyposes(motion, edits)
    mouth_src = teach_frames["water_bottle/mouth"][:3, 3]
    mouth_new = short["water_bottle/mouth"][:3, 3]
    assert mouth_src[2] - mouth_new[2] == pytest.approx(0.02, abs=1e-3)
    carried_src = src[7, 0] @ np.linalg.inv(src[4, 0])         # the bottle's motion from its grasp to the pour
    carried_new = edited[7, 0] @ np.linalg.inv(edited[4, 0])
    at_pour_src = (carried_src @ np.append(mouth_src, 1.0))[:3]
    at_pour_new = (carried_new @ np.append(mouth_new, 1.0))[:3]
    assert np.allclose(at_pour_new, (edits["water_bottle/body"] @ np.append(at_pour_src, 1.0))[:3], atol=1e-9)
    # the rigid edit alone would have left the mouth 2 cm short along the bottle
    rigid = (edits["water_bottle/body"] @ src[7, 0]) @ np.linalg.inv(edited[4, 0])
    assert np.linalg.norm((rigid @ np.append(mouth_new, 1.0))[:3] - at_pour_new) == pytest.approx(0.02, abs=1e-3)
    assert np.allclose(edited[7, 0, :3, :3], src[7, 0, :3, :3], atol=1e-9)   # the tilt itself is kept


def test_rollout_records_a_verified_demonstration(lid_motion, tmp_path):
    key = "g0__storage_box"     # another cell of the grid and another (wider, taller) instance
    res = run_rollout(LID, lid_motion, key, tmp_path / "a")
    assert res.success, res.summary()
    assert res.length == len(LID.spec.substeps) and all(s.passed for s in res.substeps)
    for f in (RESULT_FILE, ARRAYS_FILE, VIDEO_FILE):
        assert (tmp_path / "a" / f).stat().st_size > 0, f
    assert RolloutResult.load(tmp_path / "a").model_dump(exclude={"timings"}) == res.model_dump(exclude={"timings"})
    a = RolloutArrays.load(tmp_path / "a")
    K = LID.spec.keyframes.count
    assert a.action.shape == (K, layout.ACTION_DIM) and a.state.shape == (K, layout.STATE_DIM)
    assert a.moved.shape == (K, 2) and a.dense_poses.shape == (layout.DENSE_HORIZON, 2, 4, 4)
    assert np.isfinite(a.state).all() and np.isfinite(a.action).all()
    assert len(a.object_points) > 200 and set(np.unique(a.object_labels)) == {0}
    # the observed cloud (mostly the box's edges) is centred where the grid cell puts the box
    x, y, _ = res.poses["lidded_box"]
    lo, hi = np.percentile(a.object_points[:, :2], [2, 98], axis=0)
    assert np.allclose((lo + hi) / 2, (x, y), atol=0.01)
    assert np.allclose(hi - lo, (0.25, 0.18), atol=0.02)   # storage_box: 25 x 18 cm
    # proprioception: unit rotation columns and gravity direction, openings within the jaw range
    for arm in range(2):
        s = a.state[:, 13 * arm: 13 * (arm + 1)]
        assert np.allclose(np.linalg.norm(s[:, 3:6], axis=1), 1, atol=1e-5)
        assert np.allclose(np.linalg.norm(s[:, 9:12], axis=1), 1, atol=1e-5)
        assert ((s[:, 12] >= -0.002) & (s[:, 12] <= 0.0801)).all()   # closed jaws squeeze a little past 0
    # the keyposes followed the box to its cell: the squeeze poses moved by the cell's offset
    teach = LID.spec.placement.objects["lidded_box"].teach.xy
    shift = a.keyposes[2, :, :2, 3] - lid_motion.world_poses()[2, :, :2, 3]
    assert np.allclose(shift.mean(axis=0), (x - teach[0], y - teach[1]), atol=0.01)
    # the same inputs give the same bytes (the video does not change the physics)
    again = run_rollout(LID, lid_motion, key, tmp_path / "b", video=False)
    assert (tmp_path / "a" / ARRAYS_FILE).read_bytes() == (tmp_path / "b" / ARRAYS_FILE).read_bytes()
    assert (tmp_path / "a" / RESULT_FILE).read_bytes() == (tmp_path / "b" / RESULT_FILE).read_bytes().replace(
        b'"video": null', b'"video": "rollout.mp4"')
    assert np.array_equal(rollout_arrays(again).state, a.state)


def test_failing_rollout_is_reported_with_its_substep(lid_motion):
    """Squeezing 3 cm outside the skirt lifts nothing: the rollout is kept as a report naming the
    failing substep and keyframe."""
    poses = lid_motion.world_poses()
    rows = []
    for k, kp in enumerate(lid_motion.keyposes):
        row = {}
        for i, a in enumerate(("L", "R")):
            T = poses[k, i].copy()
            if 2 <= k <= 5:
                T[1, 3] += 0.03 if a == "L" else -0.03
            row[a] = kp[a].model_copy(update={"T_world": T.tolist()})
        rows.append(row)
    bad = lid_motion.model_copy(update={"keyposes": rows})
    res = run_rollout(LID, bad, "g4__shoe_box", None, video=False)
    assert not res.success
    assert res.failure is not None and res.failure.substep is not None
    failed = next(s for s in res.substeps if not s.passed)
    assert res.failure.substep == failed.name and res.failure.keyframe == failed.end_keyframe - 1
    assert res.length < len(LID.spec.substeps)


def test_unverified_motion_is_refused(lid_motion):
    with pytest.raises(ProliferationError, match="unverified_motion"):
        run_rollout(LID, lid_motion.model_copy(update={"passed": False}), "g0__shoe_box")


def test_rollout_camera_renders_what_the_scene_renderer_renders():
    """A rollout renders its stereo pair and video frames in the process's one GL context
    (RolloutCamera); the pixels are those of world.render.SceneRenderer (one GL context per size),
    also after another model was rendered and closed in the same context. Video frames skip the
    multisampling (antialias=False)."""
    from yoto_pipeline.proliferate.rollout import RolloutCamera
    from yoto_pipeline.world.render import SceneRenderer
    spec = DRAWER.spec
    for key in select_partitions(spec, 2):
        grid, inst = parse_partition(spec, key)
        scene = build_scene(DRAWER, inst, {n: spec.placement.objects[n].grid[grid[n]] for n in grid})
        data = scene.make_data()
        camera = RolloutCamera(scene)
        try:
            with SceneRenderer.for_scene(scene) as ref:
                for cam in ("left", "right"):
                    assert np.array_equal(camera.rgb(data, cam), ref.rgb(data, cam))
                small = ref.rgb(data, "left", 320, 240)
                assert np.array_equal(camera.rgb(data, "left", 320, 240), small)
                # a video frame, without multisampling: the same picture but for the edges
                fast = camera.rgb(data, "left", 320, 240, antialias=False)
                assert np.array_equal(fast, camera.rgb(data, "left", 320, 240, antialias=False))
                diff = np.abs(fast.astype(int) - small.astype(int)).max(axis=2)
                assert 0 < (diff > 0).mean() < 0.2 and np.median(diff) == 0
                assert np.array_equal(camera.rgb(data, "left"), ref.rgb(data, "left"))   # after a fast frame
        finally:
            camera.close()

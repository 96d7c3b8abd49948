"""Injection: reference keyframes, hand-eye mapping into the arms' base frames, the Eq. 2 split,
anchors, reachability and replay reports (keyframe index, arm, reason), the replay of a task."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.keyframes.model import Keyframes, vec_tuple
from yoto_pipeline.proliferate import ProliferationError
from yoto_pipeline.motion.executor import BimanualExecutor
from yoto_pipeline.motion.keyposes import ArmTarget, BimanualKeyframe
from yoto_pipeline.motion.table_clearance import TABLE_CLEARANCE_M, TableClearance, keep_above_table
from yoto_pipeline.proliferate.inject import (REPORT_FILE, VIDEO_FILE, InjectedMotion, anchor_frames,
                                              camera_to_world, inject, split_by_mask)
from yoto_pipeline.proliferate.reference import reference_keyframes
from yoto_pipeline.spec import load_task
from yoto_pipeline.motion.keyposes import rigid_objects, scene_frames, teaching_keyframes
from yoto_pipeline.world.camera import calibration
from yoto_pipeline.world.robot import ARMS, mount_transform
from yoto_pipeline.world.scene import build_scene

SPECS = Path(__file__).resolve().parents[1] / "task_specs"
LID = load_task(SPECS / "uncover_lid.yaml")
DRAWER = load_task(SPECS / "pull_drawer.yaml")


def _with_pose(kf: Keyframes, k: int, arm: str, shift) -> Keyframes:
    """The keyframes with one arm's pose at keyframe k moved (world frame, camera pose dropped)."""
    frames = list(kf.keyframes)
    p = frames[k].poses[arm]
    new = p.model_copy(update={"position": vec_tuple(np.add(p.position, shift)), "position_camera": None,
                               "rotation_camera": None})
    frames[k] = frames[k].model_copy(update={"poses": {**frames[k].poses, arm: new}})
    return kf.model_copy(update={"keyframes": frames})


def test_reference_keyframes_follow_the_teaching():
    kf = reference_keyframes(DRAWER)
    spec = DRAWER.spec
    assert kf.count == spec.keyframes.count
    assert kf.motion_mask == spec.motion_mask
    scene = build_scene(DRAWER)
    teach = teaching_keyframes(scene)
    for k, (a, b) in enumerate(zip(kf.keyframes, teach)):
        for arm, target in b.targets.items():
            assert np.allclose(a.poses[arm].pose, target.pose, atol=1e-8), (k, arm)
            assert a.poses[arm].tied_object == target.object
    # a holding arm repeats its last pose: R holds from keyframe 2 to 3 with the pose of keyframe 1
    assert np.allclose(kf.keyframes[2].poses["R"].pose, kf.keyframes[1].poses["R"].pose)
    assert not kf.keyframes[2].poses["R"].moved
    # the left hand carries the item into keyframe 6 (0-based; grasped at 5)
    assert kf.keyframes[6].poses["L"].held_object == "item"
    assert kf.keyframes[5].poses["L"].held_object is None
    assert kf.diagnostics["tied_frames"][0]["R"] == "drawer/handle"
    # round trip through the keyframes asset's JSON
    assert Keyframes.model_validate_json(kf.to_json()) == kf


def test_split_by_mask_is_eq2():
    split, mixed = split_by_mask(DRAWER.spec.motion_mask, synchronous=False)
    K = len(DRAWER.spec.motion_mask)
    assert split == {"L": [2, 4, 5, 6, 7, 8], "R": [0, 1, 3, 9]}
    assert len(split["L"]) + len(split["R"]) == K and not mixed      # K = |A^L| + |A^R| = |A| / 2
    sync, _ = split_by_mask(LID.spec.motion_mask, synchronous=True)
    assert sync["L"] == sync["R"] == list(range(len(LID.spec.motion_mask)))
    both, mixed = split_by_mask([(1, 0), (1, 1), (0, 1)], synchronous=False)
    assert both == {"L": [0, 1], "R": [1, 2]} and mixed == [1]


def test_camera_poses_go_through_the_hand_eye_transform():
    kf = reference_keyframes(DRAWER)
    T_wc = calibration(DRAWER.workcell.camera).T_world_camera
    poses, mismatch = camera_to_world(kf, T_wc)
    assert mismatch < 1e-6
    assert np.allclose(poses[3, 1], kf.keyframes[3].poses["R"].pose, atol=1e-7)
    # another hand-eye transform moves every keypose with it: the camera frame is the source
    shift = np.eye(4)
    shift[:3, 3] = [0.01, -0.02, 0.005]
    moved, mismatch2 = camera_to_world(kf, shift @ T_wc)
    assert np.allclose(moved[:, :, :3, 3] - poses[:, :, :3, 3], [0.01, -0.02, 0.005], atol=1e-7)
    assert mismatch2 == pytest.approx(np.linalg.norm([0.01, -0.02, 0.005]), abs=1e-6)


def test_anchor_frames_without_named_frames():
    """Perception's keyframes name objects, not frames: the nearest frame of the tied object, and
    while the arm holds what it grasped, the frame it grasped it by."""
    kf = reference_keyframes(DRAWER)
    bare = kf.model_copy(update={"diagnostics": {}})
    scene = build_scene(DRAWER)
    frames = scene_frames(scene)
    poses, _ = camera_to_world(bare, calibration(DRAWER.workcell.camera).T_world_camera)
    anchors = anchor_frames(bare, poses, frames, ["drawer", "item"])
    assert anchors[1]["R"] == "drawer/handle"      # the grasp of the bar
    assert anchors[2]["L"] == "drawer/top"         # the press on the cabinet top
    assert anchors[5]["L"] == "item/body"          # the grasp of the item
    assert anchors[0]["L"] == "world"              # the left arm at home, tied to nothing
    named = anchor_frames(kf, poses, frames, ["drawer", "item"])
    assert named[6]["L"] == "drawer/handle"        # the teaching's own frame of the carry
    # a carried object: lifted, it moves with its grasp; set down lower, with the place it goes to
    for task, obj, checks in ((LID, "lidded_box", {6: "lidded_box/skirt_py", 9: "lidded_box/foot_py"}),
                              (load_task(SPECS / "unscrew_bottle.yaml"), "capped_bottle",
                               {1: "capped_bottle/body"})):
        ref = reference_keyframes(task)
        b = ref.model_copy(update={"diagnostics": {}})
        p, _ = camera_to_world(b, calibration(task.workcell.camera).T_world_camera)
        scene_t = build_scene(task)
        got = anchor_frames(b, p, scene_frames(scene_t), [obj], rigid=rigid_objects(scene_t))
        for k, frame in checks.items():
            assert got[k]["L"] == frame == ref.diagnostics["tied_frames"][k]["L"], (task.name, k)
    # the lid the other hand also carries is a part of the box, not the whole box: the put-down still
    # goes to the box's foot (a box and its loose lid are no rigid object)
    assert "lidded_box" not in rigid_objects(build_scene(LID))
    assert rigid_objects(build_scene(DRAWER)) == {"item"}
    with pytest.raises(ProliferationError, match="not an object of the task"):
        frames_wrong = list(bare.keyframes)
        p = frames_wrong[0].poses["R"].model_copy(update={"tied_object": "nonexistent"})
        frames_wrong[0] = frames_wrong[0].model_copy(update={"poses": {**frames_wrong[0].poses, "R": p}})
        anchor_frames(bare.model_copy(update={"keyframes": frames_wrong}), poses, frames, ["drawer", "item"])


def test_inject_reference_passes_and_round_trips(tmp_path):
    motion = inject(LID, reference_keyframes(LID), tmp_path)
    assert motion.passed, motion.summary()
    assert motion.substeps_passed == len(LID.spec.substeps)
    assert (tmp_path / REPORT_FILE).is_file() and (tmp_path / VIDEO_FILE).stat().st_size > 1000
    loaded = InjectedMotion.load(tmp_path)
    assert loaded == motion.model_copy(update={"timings": {}})   # wall times are not saved
    T_wb = mount_transform(LID.workcell.arms["L"])
    kp = loaded.keyposes[4]["L"]
    assert np.allclose(T_wb @ np.asarray(kp.T_base), np.asarray(kp.T_world), atol=1e-8)
    assert kp.q is not None and len(kp.q) == 6 and kp.tcp_position_error_mm < 5.0
    assert all(kp["L"].executed and kp["R"].executed for kp in loaded.keyposes)   # synchronous: both arms
    assert [kp.keyframe for kp in loaded.arm_trajectory("R")] == list(range(LID.spec.keyframes.count))
    # same keyframes, same bytes (the video does not change the replay)
    inject(LID, reference_keyframes(LID), tmp_path / "again", video=False)
    assert (tmp_path / "again" / REPORT_FILE).read_bytes() == (tmp_path / REPORT_FILE).read_bytes().replace(
        b'"video": "replay.mp4"', b'"video": null')


def test_unreachable_keypose_names_keyframe_arm_and_reason(tmp_path):
    bad = _with_pose(reference_keyframes(LID), 3, "R", (0.0, 0.0, 1.5))
    with pytest.raises(ProliferationError) as info:
        inject(LID, bad, tmp_path, video=False)
    err = info.value
    assert (err.keyframe, err.arm, err.reason) == (3, "R", "ik_unreachable")
    assert "keyframe 3" in str(err) and "arm R" in str(err)
    report = InjectedMotion.load(tmp_path)          # the report is written before raising
    assert not report.passed and report.issues[0].stage == "reach"
    assert [(i.keyframe, i.arm) for i in report.issues] == [(3, "R")]


def test_colliding_keypose_names_keyframe_arm_and_reason():
    bad = _with_pose(reference_keyframes(LID), 0, "L", (0.0, 0.0, -0.2))   # fingers through the table
    motion = inject(LID, bad, None, video=False, raise_on_failure=False)
    assert not motion.passed
    first = motion.issues[0]
    assert (first.stage, first.keyframe, first.arm, first.reason) == ("replay", 0, "L", "collision")
    assert "table" in first.detail


def test_a_grasp_a_millimetre_into_the_table_is_raised_above_it():
    """reorient_pen's grasp of the pen lying on the table leaves the fingers 1 mm above it; read
    1.5 mm lower from a video, they would touch it: the keypose is raised until the gripper clears
    the table by TABLE_CLEARANCE_M, the injected motion records the raised keypose, and the replay
    passes. 20 cm through the table is no perception error: it stays, and the replay reports the
    collision (the test above)."""
    pen = load_task(SPECS / "reorient_pen.yaml")
    low = _with_pose(reference_keyframes(pen), 1, "L", (0.0, 0.0, -0.0015))
    scene = build_scene(pen)
    executor = BimanualExecutor(scene)
    clearance = TableClearance(scene)
    poses, _ = camera_to_world(low, calibration(pen.workcell.camera).T_world_camera)
    split, _ = split_by_mask([tuple(m) for m in low.motion_mask], pen.spec.synchronous)
    seq = [BimanualKeyframe(k, {a: ArmTarget(poses[k, i], low.keyframes[k].poses[a].grip)
                                for i, a in enumerate(ARMS) if k in split[a]}) for k in range(low.count)]
    out, raised = keep_above_table(executor, seq, scene.home_q, clearance=clearance)
    assert [r[1] for r in raised if r[0] == 1] == ["L"]
    up = dict((r[0], r[2]) for r in raised if r[1] == "L")[1]
    assert 2.2 < up < 2.8, raised                     # from 0.5 mm into the table to 2 mm above it
    res, _, _ = executor.solve_target(1, "L", out[1].targets["L"].pose, scene.home_q["L"])
    assert clearance.gap("L", res.q, 0.01) == pytest.approx(TABLE_CLEARANCE_M, abs=2e-4)
    np.testing.assert_allclose(out[1].targets["L"].pose[:3, :3], seq[1].targets["L"].pose[:3, :3])
    motion = inject(pen, low, None, video=False)
    assert motion.passed and [1, "L"] in [r[:2] for r in motion.diagnostics["raised_above_table"]]
    z = np.array(motion.keyposes[1]["L"].T_world)[2, 3]
    assert z == pytest.approx(poses[1, 0, 2, 3] + up / 1e3, abs=1e-6)
    # the floor is part of the execution: an executor with it runs the raised target and reports it,
    # one without it (the teaching's own keyposes) runs the keyposes as given
    floored = BimanualExecutor(scene, virtual_floor=True).run(seq[:2])
    assert [r[:2] for r in floored.raised] == [[1, "L"]] and floored.raised[0][2] == pytest.approx(up)
    np.testing.assert_allclose(floored.executed[1].targets["L"].pose, out[1].targets["L"].pose)
    plain = BimanualExecutor(scene).run(seq[:2])
    assert plain.raised == []
    np.testing.assert_allclose(plain.executed[1].targets["L"].pose, seq[1].targets["L"].pose)
    deep = _with_pose(reference_keyframes(LID), 0, "L", (0.0, 0.0, -0.2))
    scene = build_scene(LID)
    poses, _ = camera_to_world(deep, calibration(LID.workcell.camera).T_world_camera)
    seq = [BimanualKeyframe(0, {"L": ArmTarget(poses[0, 0], "open")})]
    assert keep_above_table(BimanualExecutor(scene), seq, scene.home_q)[1] == []


def test_the_gap_read_from_the_tcp_pose_is_the_gap_at_the_joints():
    """keep_above_table reads the gripper's height from the target pose alone (the gripper is rigid
    in the TCP frame); over the table it is MuJoCo's geom distance at the configuration, to 0.01 mm,
    for an upright, a tilted and a sideways jaw just above and just into the table."""
    import mujoco
    scene = build_scene(DRAWER)
    clearance = TableClearance(scene)
    site = {a: mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_SITE, f"{a}/tcp") for a in ARMS}
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(2000):
        arm = ARMS[int(rng.integers(2))]
        q = scene.home_q[arm] + rng.normal(0.0, 0.6, len(scene.home_q[arm]))
        exact = clearance.gap(arm, q, 0.05)
        d = clearance.data
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = d.site_xmat[site[arm]].reshape(3, 3), d.site_xpos[site[arm]]
        read = clearance.gap_at_pose(arm, T, 0.05)
        if read is None or T[2, 3] < 0 or not -0.003 < exact < 0.02:   # not under the table top
            continue
        assert read == pytest.approx(exact, abs=1e-5)
        compared += 1
    assert compared >= 10


def test_keyframe_count_mismatch_is_refused():
    kf = reference_keyframes(LID)
    fewer = kf.model_copy(update={"keyframes": kf.keyframes[:-1]})
    with pytest.raises(ProliferationError, match="keyframe_count"):
        inject(LID, fewer, None, video=False)


def test_a_held_jaw_is_judged_closed_and_raised_off_the_table():
    """A tilted jaw's open corners reach lower than its closed ones (its lower finger swings down as
    it opens). An arm that holds something from its previous target on moves with the jaw closed
    and is judged so: a held put-down whose closed fingers are 0.5 mm into the table is raised to
    clear it by TABLE_CLEARANCE_M, though the open jaw would look more than 5 mm deep; the same pose
    reached with the jaw open is judged open."""
    from scipy.spatial.transform import Rotation
    scene = build_scene(LID)
    executor = BimanualExecutor(scene)
    clearance = TableClearance(scene)
    poses, _ = camera_to_world(reference_keyframes(LID), calibration(LID.workcell.camera).T_world_camera)
    low = poses[10, 0].copy()                         # the left hand sets the lid down
    low[:3, :3] = low[:3, :3] @ Rotation.from_euler("x", 25, degrees=True).as_matrix()
    closed = clearance.gap_at_pose("L", low, 0.1, held=True)
    opened = clearance.gap_at_pose("L", low, 0.1, held=False)
    assert closed is not None and opened is not None and closed - opened > 0.005
    low[2, 3] += -0.0005 - closed                     # closed fingers 0.5 mm into the table
    up = poses[5, 0]
    seq = [BimanualKeyframe(0, {"L": ArmTarget(up, "closed")}), BimanualKeyframe(1, {"L": ArmTarget(low, "closed")})]
    out, raised = keep_above_table(executor, seq, scene.home_q, clearance=clearance)
    assert [r[:2] for r in raised] == [[1, "L"]] and raised[0][2] == pytest.approx(2.5, abs=0.01)
    assert clearance.gap_at_pose("L", out[1].targets["L"].pose, 0.1, held=True) == pytest.approx(TABLE_CLEARANCE_M)
    # the same pose reached open (a grasp there): the open jaw's corners, too deep to be a reading error
    grasp = [BimanualKeyframe(0, {"L": ArmTarget(up, "open")}), BimanualKeyframe(1, {"L": ArmTarget(low, "closed")})]
    assert keep_above_table(executor, grasp, scene.home_q, clearance=clearance)[1] == []

"""Synthetic human demonstrations: two gloved hands perform the teaching script in the workcell;
videos, calibration and ground truth agree with each other and with the teaching; grasped objects
and articulated parts follow the hands; rendering is deterministic and atomic."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from yoto_pipeline.demo import glove  # noqa: E402
from yoto_pipeline.demo.errors import DemoError  # noqa: E402
from yoto_pipeline.demo.hand_model import CLOSED_EMPTY, OPEN, fingertips_local, grasp_shape, hand_points  # noqa: E402
from yoto_pipeline.demo.synthetic import DemoSimulation, render_synthetic_demo  # noqa: E402
from yoto_pipeline.motion.keyposes import teaching_keyframes  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.world.camera import calibration  # noqa: E402
from yoto_pipeline.world.render import SceneRenderer  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402
from yoto_pipeline.world.state import container_of, frame_pose, points_in_container  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PICK = ROOT / "tests" / "fixtures" / "pick_box.yaml"
DRAWER = ROOT / "task_specs" / "pull_drawer.yaml"


@pytest.fixture(scope="module")
def pick_task():
    return load_task(PICK)


@pytest.fixture(scope="module")
def pick_clip(tmp_path_factory, pick_task):
    """pick_box, first 3 keyframes: the left hand reaches, grasps the block and lifts it."""
    out = tmp_path_factory.mktemp("pick") / "raw_video"
    calls = []
    raw = render_synthetic_demo(pick_task, out, keyframes=3, progress=lambda done, total: calls.append((done, total)))
    return raw, calls


def _project(calib, p, which="left"):
    T = calib.T_world_camera
    pc = T[:3, :3].T @ (np.asarray(p, float) - T[:3, 3])
    if which == "right":
        pc = calib.R_right_left @ pc + calib.t_right_left
    K = calib.K_left if which == "left" else calib.K_right
    uvw = K @ pc
    return uvw[0] / uvw[2], uvw[1] / uvw[2]


def _hue_deg(rgb) -> float:
    pix = np.uint8([[np.clip(np.asarray(rgb), 0, 255)]])
    return float(cv2.cvtColor(pix, cv2.COLOR_RGB2HSV_FULL)[0, 0, 0]) * 360.0 / 256.0


def _hue_distance(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def _marker_seen(img, calib, p, rgb, which="left") -> float:
    """Fraction of the pixels of a marker's projected disk that show its palette hue (within 15
    degrees, saturated). 0 when the disk is off the image."""
    T = calib.T_world_camera
    pc = T[:3, :3].T @ (np.asarray(p, float) - T[:3, 3])
    if which == "right":
        pc = calib.R_right_left @ pc + calib.t_right_left
    K = calib.K_left if which == "left" else calib.K_right
    u, v = (K @ pc)[:2] / pc[2]
    r = K[0, 0] * glove.MARKER_RADIUS_M / pc[2]
    h, w = img.shape[:2]
    x0, x1, y0, y1 = int(np.floor(u - r)), int(np.ceil(u + r)) + 1, int(np.floor(v - r)), int(np.ceil(v + r)) + 1
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        return 0.0
    ys, xs = np.mgrid[y0:y1, x0:x1]
    disk = (xs - u) ** 2 + (ys - v) ** 2 <= r * r
    hsv = cv2.cvtColor(np.ascontiguousarray(img[y0:y1, x0:x1]), cv2.COLOR_RGB2HSV_FULL).astype(float)
    hue = hsv[..., 0] * 360.0 / 256.0
    want = _hue_deg(np.asarray(rgb) * 255)
    dist = np.minimum(np.abs(hue - want) % 360, 360 - np.abs(hue - want) % 360)
    ok = (dist < 15) & (hsv[..., 1] > 100) & (hsv[..., 2] > 30)
    return float(ok[disk].mean())


def test_hand_layout_is_exact_for_both_hands():
    """Mean of the fingertips = TCP, Alg. 1 @ HAND_TO_TCP = TCP rotation, markers apart."""
    for hand in ("L", "R"):
        for shape in (OPEN, CLOSED_EMPTY, grasp_shape(0.0375, 0.03), grasp_shape(0.10, 0.035), grasp_shape(0.0, 0.0)):
            pts = hand_points(shape, hand)
            tips = np.array([pts.markers[m] for m in glove.FINGERTIPS])
            assert np.allclose(glove.tcp_position(tips), 0.0, atol=1e-12)
            R = glove.tcp_rotation(pts.markers["wrist"], pts.markers["index_tip"], pts.markers["ring_tip"])
            assert np.allclose(R, np.eye(3), atol=1e-8)
            allm = np.array([pts.markers[m] for m in glove.MARKERS])
            gaps = np.linalg.norm(allm[:, None] - allm[None], axis=-1) + np.eye(6)
            assert gaps.min() > 2 * glove.MARKER_RADIUS_M, (hand, shape)
    # the left hand is the right one mirrored across the TCP x-z plane
    tl, tr = fingertips_local(OPEN, "L"), fingertips_local(OPEN, "R")
    assert all(np.allclose(tl[f] * [1, -1, 1], tr[f]) for f in tl)
    # a grasp puts the finger-side markers outside the object's jaw extent
    shape = grasp_shape(0.03, 0.03)
    assert min(abs(p[1]) for p in fingertips_local(shape, "R").values()) + 1e-9 >= 0.5 * shape.reach


def test_clip_files_and_calibration(pick_clip, pick_task):
    raw, calls = pick_clip
    cam = pick_task.workcell.camera
    assert (raw.width, raw.height, raw.fps) == (cam.width, cam.height, float(cam.fps)) == (640, 480, 20.0)
    assert sorted(p.name for p in raw.folder.iterdir()) == ["calibration.json", "groundtruth.json", "left.mp4",
                                                             "right.mp4"]
    assert (raw.folder / "calibration.json").read_text() == calibration(cam).to_json()
    gt = raw.load_groundtruth()
    # teaching t = 1, 2, 3 s; hold 0.6 s; tail 0.5 s -> 4.1 s at 20 fps
    assert raw.n_frames == gt["n_frames"] == len(gt["frames"]) == 83
    assert calls[-1] == (83, 83) and len(calls) == 83
    assert [(k["index"], k["frame"], k["arms"]) for k in gt["keyframes"]] == [(0, 20, "L"), (1, 40, "L"), (2, 60, "L")]
    assert gt["fps"] == 20.0
    assert not list(raw.folder.parent.glob(".*"))   # no temporary sibling left behind


def test_groundtruth_schema_and_hand_geometry(pick_clip):
    raw, _ = pick_clip
    gt = raw.load_groundtruth()
    H2T = np.asarray(glove.HAND_TO_TCP)
    for i, fr in enumerate(gt["frames"]):
        assert abs(fr["t"] - i / 20.0) < 1e-9
        assert set(fr["hands"]) == {"L", "R"} and set(fr["objects"]) == {"block", "can"}
        for hand, h in fr["hands"].items():
            assert set(h) >= {"markers", "center", "rotation", "grip", "holding", "visible_left"}
            assert list(h["markers"]) == list(glove.MARKERS)
            tips = np.array([h["markers"][m] for m in glove.FINGERTIPS])
            assert np.allclose(tips.mean(axis=0), h["center"], atol=2e-6)
            m = h["markers"]
            R = glove.alg1_rotation(m["wrist"], m["index_tip"], m["ring_tip"]) @ H2T
            assert np.allclose(R, h["rotation"], atol=1e-4), (i, hand)
            assert h["grip"] in ("open", "closed")
            assert isinstance(h["visible_left"], bool)
        for T in fr["objects"].values():
            assert np.allclose(np.asarray(T)[3], [0, 0, 0, 1])


def test_hands_reach_the_teaching_keyposes_and_carry_the_block(pick_clip, pick_task):
    raw, _ = pick_clip
    gt = raw.load_groundtruth()
    targets = teaching_keyframes(build_scene(pick_task))
    for kf in gt["keyframes"]:
        h = gt["frames"][kf["frame"]]["hands"]["L"]
        T = targets[kf["index"]].targets["L"].pose
        assert np.allclose(h["center"], T[:3, 3], atol=1e-5)
        assert np.allclose(h["rotation"], T[:3, :3], atol=1e-5)
    frames = gt["frames"]
    grasp, lift = gt["keyframes"][1]["frame"], gt["keyframes"][2]["frame"]
    assert all(f["hands"]["L"]["grip"] == "open" and f["hands"]["L"]["holding"] is None for f in frames[:grasp])
    assert all(f["hands"]["L"]["grip"] == "closed" and f["hands"]["L"]["holding"] == "block" for f in frames[grasp:])
    # the right hand never moves in these keyframes: it rests, open
    r0 = frames[0]["hands"]["R"]["center"]
    assert all(f["hands"]["R"]["center"] == r0 and f["hands"]["R"]["holding"] is None for f in frames)
    # the block rises rigidly with the hand; the can stays put
    z0 = frames[grasp]["objects"]["block"][2][3]
    dz_hand = frames[lift]["hands"]["L"]["center"][2] - frames[grasp]["hands"]["L"]["center"][2]
    assert abs(frames[lift]["objects"]["block"][2][3] - z0 - dz_hand) < 1e-3 and dz_hand > 0.1
    hand_in_block = [np.linalg.inv(np.asarray(f["objects"]["block"])) @ np.append(f["hands"]["L"]["center"], 1)
                     for f in frames[grasp:]]
    assert np.ptp(np.array(hand_in_block), axis=0).max() < 1e-3
    can = np.array([f["objects"]["can"] for f in frames])
    assert np.abs(can - can[0]).max() < 1e-3
    # the left hand is seen by the left camera for most of the clip
    assert np.mean([f["hands"]["L"]["visible_left"] for f in frames]) > 0.8


def test_groundtruth_markers_match_the_decoded_pixels(pick_clip):
    """Visible GT markers, projected with the calibration, land on their palette's hue in the
    decoded left video (a good part of the marker's disk); in the right video too for most."""
    raw, _ = pick_clip
    gt = raw.load_groundtruth()
    checked, good, good_right, hidden_ok, hidden = 0, 0, 0, 0, 0
    for f in range(0, raw.n_frames, 6):
        left, right = raw.read_frame("left", f), raw.read_frame("right", f)
        for hand, h in gt["frames"][f]["hands"].items():
            for mk, visible in h["markers_visible_left"].items():
                rgb = glove.PALETTES[hand][mk]
                seen = _marker_seen(left, raw.calibration, h["markers"][mk], rgb)
                if not visible:
                    hidden += 1
                    hidden_ok += seen < 0.3
                    continue
                checked += 1
                good += seen > 0.2
                good_right += _marker_seen(right, raw.calibration, h["markers"][mk], rgb, "right") > 0.2
    assert checked > 60 and hidden > 10
    assert good / checked > 0.95, (good, checked)
    assert good_right / checked > 0.8, (good_right, checked)
    # markers GT calls hidden (their centre ray is blocked) mostly are; a marker standing out past
    # its fingertip may still show a rim
    assert hidden_ok / hidden > 0.8, (hidden_ok, hidden)


def test_marker_colour_drift_after_mp4(pick_clip, pick_task):
    """Replaying the same simulation and rendering directly: decoded marker pixels stay within a
    few levels of the rendered ones (libx264 4:4:4, CRF 10)."""
    raw, _ = pick_clip
    gt = raw.load_groundtruth()
    sim = DemoSimulation(pick_task, keyframes=3)
    wanted = {10, 45, 75}
    drifts = []
    with SceneRenderer(sim.model, raw.width, raw.height) as r:
        for f in sim.frames():
            if f not in wanted:
                continue
            rendered = r.rgb(sim.data, "left").astype(int)
            decoded = raw.read_frame("left", f).astype(int)
            assert np.abs(rendered - decoded).mean() < 2.0
            for hand, h in gt["frames"][f]["hands"].items():
                for mk, visible in h["markers_visible_left"].items():
                    if visible:
                        u, v = (int(round(c)) for c in _project(raw.calibration, h["markers"][mk]))
                        a = rendered[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).mean(axis=0)
                        b = decoded[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).mean(axis=0)
                        drifts.append(np.abs(a - b).max())
            if f == max(wanted):
                break
    assert len(drifts) > 15
    assert max(drifts) < 12 and np.mean(drifts) < 4, (max(drifts), np.mean(drifts))


def test_rendering_is_deterministic(tmp_path, pick_task):
    a = render_synthetic_demo(pick_task, tmp_path / "a", keyframes=1, fps=10)
    b = render_synthetic_demo(pick_task, tmp_path / "b", keyframes=1, fps=10)
    assert a.n_frames == b.n_frames == 22 and a.fps == 10.0
    for name in ("left.mp4", "right.mp4", "groundtruth.json", "calibration.json"):
        assert (a.folder / name).read_bytes() == (b.folder / name).read_bytes(), name


def test_interrupted_render_leaves_nothing_half_written(tmp_path, pick_task):
    out = tmp_path / "raw_video"

    def stop(done, total):
        if done == 5:
            raise KeyboardInterrupt("simulated interruption")

    with pytest.raises(KeyboardInterrupt):
        render_synthetic_demo(pick_task, out, keyframes=1, progress=stop)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    # a previous version survives a failed re-render untouched
    out.mkdir()
    (out / "left.mp4").write_bytes(b"previous")
    with pytest.raises(KeyboardInterrupt):
        render_synthetic_demo(pick_task, out, keyframes=1, progress=stop)
    assert (out / "left.mp4").read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["raw_video"]
    with pytest.raises(DemoError, match="render at least one keyframe"):
        render_synthetic_demo(pick_task, out, keyframes=0)


def test_pull_drawer_clip_grasps_the_handle(tmp_path):
    task = load_task(DRAWER)
    raw = render_synthetic_demo(task, tmp_path / "drawer", keyframes=2)
    gt = raw.load_groundtruth()
    assert raw.n_frames == len(gt["frames"]) and raw.fps == 20.0
    grasp = gt["keyframes"][1]["frame"]
    assert gt["keyframes"][1]["arms"] == "R"
    assert gt["frames"][grasp]["hands"]["R"]["holding"] == "drawer"
    assert gt["frames"][grasp]["hands"]["R"]["holding_part"] == "drawer/drawer"
    assert gt["frames"][grasp - 1]["hands"]["R"]["holding"] is None
    assert abs(gt["frames"][-1]["joints"]["drawer/slide"]) < 2e-3     # grasped, not pulled yet
    visible = np.mean([f["hands"]["R"]["visible_left"] for f in gt["frames"]])
    assert visible > 0.8
    # hand colours are where the ground truth says, in the frame after the grasp
    img = raw.read_frame("left", grasp)
    h = gt["frames"][grasp]["hands"]["R"]
    hits = [_marker_seen(img, raw.calibration, h["markers"][mk], glove.PALETTES["R"][mk]) > 0.2
            for mk, vis in h["markers_visible_left"].items() if vis]
    assert len(hits) >= 3 and all(hits)


def test_pull_drawer_teaching_moves_drawer_and_item():
    """The whole pull_drawer teaching, simulated without rendering: the drawer slides with the
    right hand while the cabinet stays; the item rides in the left hand, drops into the tray and
    is carried in as the drawer is pushed shut. Expected amounts come from the task's own
    keyframes (the teaching is being tuned elsewhere)."""
    task = load_task(DRAWER)
    sim = DemoSimulation(task)
    kfs = sim.keyframes
    frames = sim.timeline.keyframe_frames
    m, d = sim.model, sim.data
    body_x = None
    grasp_k = next(k for k, kf in enumerate(kfs) if "R" in kf.targets and kf.targets["R"].grip == "closed")
    rec = {}
    for f in sim.frames():
        if f == 0:
            cabinet0 = frame_pose(m, d, "drawer")
            body_x = cabinet0[:3, 0]
        if f in frames or f == sim.n_frames - 1:
            rec[f] = (sim.record(f), frame_pose(m, d, "drawer"), frame_pose(m, d, "item"), d.joint("drawer/slide").qpos[0])
            if f == sim.n_frames - 1:
                container = container_of(sim.scene, "drawer")
                centre = frame_pose(m, d, "item")[:3, 3] + [0, 0, 0.01]
                inside_at_end = bool(points_in_container(m, d, container, centre[None])[0])
    tcp = {k: kf.targets["R"].pose[:3, 3] for k, kf in enumerate(kfs) if "R" in kf.targets}
    for k in tcp:
        if k <= grasp_k:
            continue
        expected = float(np.clip(np.dot(tcp[k] - tcp[grasp_k], body_x), 0.0, None))
        _, cabinet, _, slide = rec[frames[k]]
        assert abs(slide - min(expected, 0.16)) < 5e-3, (k, slide, expected)
        assert np.linalg.norm(cabinet[:3, 3] - cabinet0[:3, 3]) < 3e-3
    assert max(r[3] for r in rec.values()) > 0.1                          # it was pulled open
    last = rec[sim.n_frames - 1]
    assert last[0]["hands"]["L"]["holding"] is None and last[0]["hands"]["R"]["grip"] == "closed"
    assert inside_at_end, "the item should end inside the drawer tray"
    # the item was carried by the left hand at some keyframe
    assert any(r[0]["hands"]["L"]["holding"] == "item" for r in rec.values())


def test_groundtruth_file_is_compact_json(pick_clip):
    raw, _ = pick_clip
    text = raw.groundtruth_path.read_text()
    assert json.loads(text)["task"] == "pick_box" and "\n" not in text


def test_nothing_sleeps_in_the_demonstration(pick_task):
    """The demonstration carries objects by writing their poses, which sleeping trees do not follow
    (with sleeping on, the re-rendered pour_water and open_box demonstrations changed and their
    replays from the video failed): the workcell sleeps, the demonstration's scene does not."""
    import mujoco
    sleep = mujoco.mjtEnableBit.mjENBL_SLEEP
    assert pick_task.workcell.physics.sleep and build_scene(pick_task).model.opt.enableflags & sleep
    assert not DemoSimulation(pick_task).model.opt.enableflags & sleep

"""Perception units without rendering: Algorithm 1, stereo geometry (a general, non-rectified rig
too), local SGBM on a textured plane, rigid fill, gap interpolation and dropouts, grip logic,
hand-tracks zarr I/O, detection checks and the backend registry."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from yoto_pipeline.demo import glove
from yoto_pipeline.perception import PerceptionError, make_backend, register_backend
from yoto_pipeline.perception.backends import HandDetection, available_backends, check_detection
from yoto_pipeline.perception.contact import (ContactConfig, ContactTracker, fingertip_distances, glove_mask,
                                              remove_short_runs)
from yoto_pipeline.perception.hand_pose import (HAND_TO_TCP, algorithm1, is_rotation, rotation_angle_deg,
                                                slerp_rotations, tcp_rotation)
from yoto_pipeline.perception.stereo import StereoRig
from yoto_pipeline.perception.tracks import (HandTrack, HandTracks, dropouts, fill_markers, interpolate_gaps,
                                             track_frames)
from yoto_pipeline.spec.workcell import CameraSpec
from yoto_pipeline.world.camera import StereoCalibration, calibration

RNG = np.random.default_rng(20240611)


def _rot(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _ideal_calib():
    return calibration(CameraSpec(width=640, height=480, fovy_deg=58, baseline_m=0.06, position=(-0.78, 0, 0.62),
                                  look_at=(0.08, 0, 0), up=(0, 0, 1), fps=20))


def _general_calib():
    """A rig that is not rectified: different intrinsics, a toed-in right camera, distortion."""
    ideal = _ideal_calib()
    K_r = ideal.K_right.copy()
    K_r[0, 0] *= 1.02
    K_r[1, 1] *= 1.015
    K_r[0, 2] += 6.0
    K_r[1, 2] -= 4.0
    R = _rot((0.2, 1.0, 0.1), -2.5)
    t = R @ np.array([-0.065, 0.002, 0.001])
    return StereoCalibration(640, 480, ideal.K_left, K_r, np.array([-0.08, 0.02, 0.001, -0.0005, 0.0]),
                             np.array([0.05, -0.01, 0.0, 0.0, 0.0]), R, t, ideal.T_world_camera)


def _points_in_view(calib, n):
    T = calib.T_world_camera
    z = RNG.uniform(0.6, 1.3, n)
    x = RNG.uniform(-0.25, 0.25, n) * z
    y = RNG.uniform(-0.2, 0.2, n) * z
    return np.column_stack([x, y, z]) @ T[:3, :3].T + T[:3, 3]


# --------------------------------------------------------------------------- Algorithm 1

def test_algorithm1_formula_as_the_paper_writes_it():
    p_wri, p_ind, p_ring = RNG.normal(size=(3, 3))
    R = algorithm1(p_wri, p_ind, p_ring)
    l_iw, l_rw = p_ind - p_wri, p_ring - p_wri
    vz = np.cross(l_iw, l_rw)
    vz = vz / (np.linalg.norm(vz) + 1e-8)
    vy = (l_iw + l_rw) / 2.0
    vy = vy / (np.linalg.norm(vy) + 1e-8)
    vx = np.cross(vy, vz)
    np.testing.assert_allclose(R, np.column_stack([vx, vy, vz]), atol=1e-12)
    assert is_rotation(R, tol=1e-6)


def test_algorithm1_recovers_a_known_tcp_rotation():
    """Markers laid out in a hand frame as glove.py describes (index at -x, ring at +x, the wrist
    behind their midpoint on the approach line), posed by known rotations: Alg.1 @ HAND_TO_TCP
    gives those rotations back, vectorized over frames."""
    local = {"wrist": (0.0, 0.01, -0.17), "index": (-0.03, 0.01, 0.0), "ring": (0.03, 0.01, 0.0)}
    Rs = np.array([_rot(RNG.normal(size=3), RNG.uniform(0, 180)) for _ in range(20)])
    pos = RNG.uniform(-0.3, 0.3, (20, 3))
    world = {k: pos + np.einsum("tij,j->ti", Rs, v) for k, v in local.items()}
    R_est = tcp_rotation(world["wrist"], world["index"], world["ring"])
    assert np.max(rotation_angle_deg(R_est, Rs)) < 1e-3  # the paper's +1e-8 in the normalizations
    np.testing.assert_allclose(R_est, Rs, atol=1e-5)
    assert np.allclose(np.linalg.det(HAND_TO_TCP), 1.0)


def test_algorithm1_nan_in_nan_out():
    R = algorithm1(np.full(3, np.nan), np.ones(3), np.zeros(3))
    assert np.isnan(R).all()


def test_slerp_endpoints_and_midpoint():
    R0, R1 = _rot((0, 0, 1), 10), _rot((0, 0, 1), 70)
    out = slerp_rotations(R0, R1, [0.0, 0.5, 1.0])
    assert rotation_angle_deg(out[0], R0) < 1e-6 and rotation_angle_deg(out[2], R1) < 1e-6
    assert rotation_angle_deg(out[1], _rot((0, 0, 1), 40)) < 1e-6


# --------------------------------------------------------------------------- stereo geometry

@pytest.mark.parametrize("make", [_ideal_calib, _general_calib], ids=["rectified", "general"])
def test_triangulation_and_epipolar_windows(make):
    calib = make()
    rig = StereoRig(calib)
    assert rig.is_rectified == (make is _ideal_calib)
    P = _points_in_view(calib, 50)
    ul, ur = rig.project(P, "left"), rig.project(P, "right")
    X, err = rig.triangulate(ul, ur)
    assert np.max(np.linalg.norm(X - P, axis=1)) < 1e-6
    assert np.max(err) < 1e-4
    assert np.max(rig.epipolar_distance(ul, ur)) < 1e-3
    boxes = rig.epipolar_windows(ul, 0.5, 1.5, 3.0)
    inside = ((boxes[:, 0] <= ur[:, 0]) & (ur[:, 0] < boxes[:, 2])
              & (boxes[:, 1] <= ur[:, 1]) & (ur[:, 1] < boxes[:, 3]))
    on_image = (ur[:, 0] >= 0) & (ur[:, 0] < 640) & (ur[:, 1] >= 0) & (ur[:, 1] < 480)
    assert inside[on_image].all()
    # a pixel moved off its epipolar line is found off it
    assert np.all(rig.epipolar_distance(ul[:5], ur[:5] + [0, 3.0]) > 2.0)
    # NaN in, NaN out
    X2, _ = rig.triangulate(np.array([[np.nan, np.nan]]), ur[:1])
    assert np.isnan(X2).all()


def _plane_pair(calib, depth):
    """A textured fronto-parallel plane at optical-axis depth `depth` seen by both cameras (the
    right image warped from the left through the plane homography, both undistorted-ideal)."""
    img = (RNG.uniform(0, 255, (120, 160, 3))).astype(np.uint8)
    left = cv2.resize(img, (640, 480), interpolation=cv2.INTER_CUBIC)
    left = cv2.GaussianBlur(left, (3, 3), 0)
    n = np.array([0.0, 0.0, 1.0])
    H = calib.K_right @ (calib.R_right_left + np.outer(calib.t_right_left, n) / depth) @ np.linalg.inv(calib.K_left)
    right = cv2.warpPerspective(left, H, (640, 480), flags=cv2.INTER_LINEAR)
    return left, right


def test_local_sgbm_depth_on_a_textured_plane():
    calib = _ideal_calib()
    rig = StereoRig(calib)
    z = 0.9
    left, right = _plane_pair(calib, z)
    uv = np.array([[300.0, 220.0], [340.0, 260.0], [320.5, 240.5]])
    P = rig.keypoint_points(left, right, uv, 0.6, 1.3)
    zc = rig.world_to_camera(P)[:, 2]
    assert np.all(np.abs(zc - z) < 0.01), zc
    win = rig.depth_window(left, right, (280, 200, 360, 280), 0.6, 1.3)
    pts = win.points_world()
    assert len(pts) > 0.8 * 80 * 80
    assert np.median(np.abs(rig.world_to_camera(pts)[:, 2] - z)) < 0.005


def test_general_rig_rectified_depth_window():
    """Non-rectified rig, no distortion: a plane seen through the exact homography comes back at its
    depth through stereoRectify + windowed remap + SGBM."""
    g = _general_calib()
    calib = StereoCalibration(640, 480, g.K_left, g.K_right, np.zeros(5), np.zeros(5), g.R_right_left,
                              g.t_right_left, g.T_world_camera)
    rig = StereoRig(calib)
    assert not rig.is_rectified
    z = 1.0
    left, right = _plane_pair(calib, z)
    uv = np.array([[320.0, 240.0], [280.0, 210.0]])
    P = rig.keypoint_points(left, right, uv, 0.7, 1.4)
    assert np.all(np.abs(rig.world_to_camera(P)[:, 2] - z) < 0.015)


def test_depth_window_rejects_bad_requests():
    rig = StereoRig(_ideal_calib())
    img = np.zeros((480, 640, 3), np.uint8)
    with pytest.raises(PerceptionError, match="empty depth window"):
        rig.depth_window(img, img, (10, 10, 10, 20), 0.5, 1.0)
    with pytest.raises(PerceptionError, match="positive interval"):
        rig.depth_window(img, img, (10, 10, 50, 50), 1.0, 0.5)


# --------------------------------------------------------------------------- fill, gaps, dropouts

def _rigid_markers(T):
    local = RNG.uniform(-0.08, 0.08, (6, 3))
    Rs = [_rot((0.3, 1, 0.2), 3 * t) for t in range(T)]
    pos = np.array([[0.01 * t, -0.005 * t, 0.2] for t in range(T)])
    return np.array([local @ R.T + p for R, p in zip(Rs, pos)])


def test_fill_markers_carries_hidden_markers_rigidly():
    truth = _rigid_markers(30)
    pts = truth.copy()
    pts[10:20, 2] = np.nan      # index hidden for 10 frames
    pts[5:8, [1, 4]] = np.nan   # two markers at once
    filled, mask = fill_markers(pts, window=100)
    assert mask[10:20, 2].all() and mask[5:8, 1].all() and not mask[0].any()
    assert np.max(np.abs(filled - truth)) < 1e-9
    causal, cmask = fill_markers(pts, window=100, causal=True)
    assert np.max(np.abs(causal - truth)) < 1e-9
    # nothing to carry from within the window
    short, smask = fill_markers(pts, window=2)
    assert not smask[14, 2] and np.isnan(short[14, 2]).all()


def test_interpolate_gaps_and_dropouts():
    T = 40
    v = np.column_stack([np.linspace(0, 1, T), np.zeros(T), np.ones(T)])
    bad = v.copy()
    bad[5:9] = np.nan       # short: filled exactly (linear motion)
    bad[0:2] = np.nan       # short at the start: held
    bad[20:35] = np.nan     # long: stays NaN, reported
    out, filled = interpolate_gaps(bad, max_gap=10)
    np.testing.assert_allclose(out[5:9], v[5:9], atol=1e-12)
    np.testing.assert_allclose(out[0:2], np.repeat(v[2:3], 2, axis=0))
    assert filled[5:9].all() and filled[0:2].all() and not filled[20:35].any()
    assert np.isnan(out[20:35]).all()
    tracked = np.isfinite(out).all(axis=1)
    assert dropouts(tracked, "L") == [("L", 20, 34)]
    Rs = np.array([_rot((0, 0, 1), 2.0 * t) for t in range(T)])
    Rb = Rs.copy()
    Rb[10:13] = np.nan
    Rf, rf = interpolate_gaps(Rb, max_gap=5, rotations=True)
    assert rf[10:13].all() and np.max(rotation_angle_deg(Rf, Rs)) < 1e-6


# --------------------------------------------------------------------------- grip logic

def test_remove_short_runs():
    s = np.array([0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1, 0, 1, 1, 1, 1])
    out = remove_short_runs(s, 3)
    assert out.tolist() == [0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    assert remove_short_runs(np.array([1, 0, 0, 0, 0]), 3).tolist() == [0, 0, 0, 0, 0]


def test_fingertip_distances_is_robust_to_strays():
    cloud = np.column_stack([RNG.uniform(0, 0.1, 500), RNG.uniform(0, 0.1, 500), np.zeros(500)])
    tips = np.array([[0.05, 0.05, 0.01], [0.05, 0.05, 0.2], [np.nan] * 3])
    stray = np.vstack([cloud, [[0.05, 0.05, 0.19]]])  # one stray point next to the far tip
    d = fingertip_distances(tips, stray, k=4)
    assert d[0] < 0.012 and d[1] > 0.15 and np.isnan(d[2])
    assert np.isinf(fingertip_distances(tips[:1], cloud[:2], k=4)[0])


def test_contact_tracker_grasp_carry_release():
    """A box cloud; a hand touches it (fingertips within touch_on of it: closed), closes its fingers
    on it and carries it (the cloud follows the hand's rigid motion, so it stays closed), then
    spreads its fingers: it let go, the cloud stays put, and the hand moving away stays open. A
    touch without closing the fingers (a push) carries nothing."""
    cfg = ContactConfig(min_fingertips=2)
    box = np.column_stack([RNG.uniform(-0.025, 0.025, 800), RNG.uniform(-0.025, 0.025, 800),
                           RNG.uniform(0.0, 0.05, 800)])
    box[:, 0] = np.where(RNG.uniform(size=800) < 0.5, -0.025, 0.025)  # its two x faces
    tr = ContactTracker({"block": box}, cfg)
    z_min = box[:, 2].min()
    wrist = np.array([0.0, 0.0, 0.2])

    def hand(offset, spread):
        tips = np.array([[-spread, 0, 0.025], [spread, -0.02, 0.025], [spread, 0, 0.025], [spread, 0.02, 0.025],
                         [-spread, 0.02, 0.025]]) + offset
        return np.vstack([wrist + offset, tips])

    far = hand([0, 0, 0.15], 0.05)
    closed, _ = tr.update("L", far, far[1:], None)
    assert not closed
    touch = hand([0, 0, 0], 0.045)
    closed, d = tr.update("L", touch, touch[1:], None)
    assert closed and "L" not in tr.attached and np.sum(d < cfg.touch_on_model_m) >= 2
    grasp = hand([0, 0, 0], 0.037)   # the fingers close on it
    closed, d = tr.update("L", grasp, grasp[1:], None)
    assert closed and tr.attached["L"] == "block"
    for k in range(1, 6):  # carried 5 cm up
        m = hand([0, 0, 0.01 * k], 0.037)
        closed, _ = tr.update("L", m, m[1:], None)
        assert closed
    assert tr.clouds["block"][:, 2].min() == pytest.approx(z_min + 0.05, abs=1e-9)
    opened = hand([0, 0, 0.05], 0.06)   # fingers spread by > release_spread_m
    closed, _ = tr.update("L", opened, opened[1:], None)
    assert not closed and "L" not in tr.attached
    away = hand([0, 0, 0.12], 0.06)
    assert not tr.update("L", away, away[1:], None)[0]
    # the hand not seen: the state is held
    assert tr.update("L", None, None, None)[0] is False
    push = ContactTracker({"block": box}, cfg)
    for k in range(4):  # touches and backs off rigidly: open again, the box never moved
        m = hand([0, 0, 0.03 * k], 0.045)
        closed, _ = push.update("R", m, m[1:], None)
        assert closed == (k < 2) and not push.attached
    assert np.array_equal(push.clouds["block"], box)


def test_glove_mask_tells_fabric_from_grey_objects():
    g = np.array(glove.GLOVE_BASE_RGB)
    colours = np.array([g, 0.6 * g, 0.35 * g,                      # fabric, lit and shaded
                        (0.55, 0.55, 0.57), (0.35, 0.36, 0.40),     # grey drawer, pen cup
                        (0.72, 0.88, 0.98), (0.85, 0.8, 0.7), (0.8, 0.1, 0.1)])
    img = (np.repeat(colours[None], 4, axis=0) * 255).round().astype(np.uint8)
    m = glove_mask(img)[0]
    assert m[:3].all() and not m[3:].any()


# --------------------------------------------------------------------------- detections, registry

def test_check_detection_names_frame_and_hand():
    kp = np.full((6, 2), 100.0)
    ok = check_detection(HandDetection("L", kp, np.ones(6)), 3, 640, 480)
    assert ok.seen.all()
    with pytest.raises(PerceptionError, match=r"\[frame 7, hand R\] keypoints have shape"):
        check_detection(HandDetection("R", np.zeros((5, 2)), np.ones(6)), 7, 640, 480)
    with pytest.raises(PerceptionError, match=r"\[frame 2, hand L\] keypoint index_tip .* outside the 640x480"):
        bad = kp.copy()
        bad[2] = (700, 10)
        check_detection(HandDetection("L", bad, np.ones(6)), 2, 640, 480)
    with pytest.raises(PerceptionError, match=r"\[frame 1, hand L\] confidence outside"):
        check_detection(HandDetection("L", kp, np.full(6, 1.5)), 1, 640, 480)
    with pytest.raises(PerceptionError, match=r"\[frame 4\] backend returned a detection for hand 'X'"):
        check_detection(HandDetection("X", kp, np.ones(6)), 4, 640, 480)


def test_registry():
    assert {"glove", "mediapipe"} <= set(available_backends())
    with pytest.raises(PerceptionError, match="unknown hand backend 'nope'"):
        make_backend("nope")
    with pytest.raises(PerceptionError, match="is not a hand backend"):
        make_backend(object())
    assert make_backend("glove").name == "glove"


class _PlaneBackend:
    """A bare-hand-like backend (no markers, no right-view matching): fixed keypoints on a textured
    plane; the tracker must lift them with local SGBM."""
    name = "plane_test"
    marker_radius_m = None

    def __init__(self, uv):
        self.uv = uv

    def reset(self):
        pass

    def detect(self, image, frame, time_s):
        return {"R": HandDetection("R", self.uv.copy(), np.full(6, 0.9), 0.8, None)}

    def match_right(self, image, detection, rig, frame):
        return None


def test_track_frames_sgbm_fallback_and_errors():
    calib = _ideal_calib()
    rig = StereoRig(calib)
    z = 0.85
    left, right = _plane_pair(calib, z)
    uv = np.array([[300, 200], [270, 260], [290, 265], [310, 268], [330, 265], [350, 260]], float)
    register_backend("plane_test", lambda: _PlaneBackend(uv))
    tracks = track_frames([(left, right)] * 3, calib, 20.0, 3, backend="plane_test")
    tr = tracks["R"]
    truth = rig.backproject_left(uv, z)
    assert np.max(np.linalg.norm(tr.keypoints_3d[0] - truth, axis=1)) < 0.02  # SGBM: ~1/3 px at 31 px
    assert np.linalg.norm(tr.center_3d[1] - truth[1:].mean(axis=0)) < 0.012
    assert tr.chirality[0] == pytest.approx(0.8)
    assert np.isfinite(tr.center_mono_3d[0]).all()  # from the span with the default hand length
    assert tracks.dropouts == [("L", 0, 2)]
    with pytest.raises(PerceptionError, match=r"\[frame 1\] right image is uint8 \(240, 320, 3\)"):
        track_frames([(left, right), (left, right[::2, ::2])], calib, 20.0, backend="plane_test")
    with pytest.raises(PerceptionError, match=r"the video ended after 2 frame pairs; expected 5"):
        track_frames([(left, right)] * 2, calib, 20.0, 5, backend="plane_test")


# --------------------------------------------------------------------------- zarr I/O

def _tracks(T=12):
    hands = {}
    for h in ("L", "R"):
        tr = HandTrack.empty(T)
        tr.keypoints_2d[:] = RNG.uniform(0, 400, (T, 6, 2))
        tr.keypoints_2d[3, 2] = np.nan
        tr.confidence[:] = RNG.uniform(0, 1, (T, 6))
        tr.detected[:] = True
        tr.center_3d[:] = RNG.normal(size=(T, 3))
        tr.center_3d[8:] = np.nan
        tr.rotation[:] = np.eye(3)
        tr.grip[4:7] = 1
        tr.interpolated[2] = True
        hands[h] = tr
    return HandTracks(20.0, T, hands, [("L", 8, 11)], "glove")


def test_hand_tracks_zarr_roundtrip(tmp_path):
    t = _tracks()
    path = t.save(tmp_path / "hand_tracks.zarr")
    assert (path / ".zgroup").is_file() and (path / "L" / "center_3d" / ".zarray").is_file()  # format 2
    assert json.loads((path / ".zattrs").read_text())["dropouts"] == [["L", 8, 11]]
    back = HandTracks.load(path)
    assert back.dropouts == [("L", 8, 11)] and back.fps == 20.0 and back.n_frames == 12
    for h in ("L", "R"):
        for name in ("keypoints_2d", "confidence", "center_3d", "rotation", "grip", "interpolated", "detected"):
            a, b = getattr(t[h], name), getattr(back[h], name)
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    t.dropouts = []
    t.save(path)  # replaces the previous version
    assert HandTracks.load(path).dropouts == []
    assert "dropout" not in HandTracks.load(path).summary()


def test_hand_tracks_load_errors_name_the_path(tmp_path):
    with pytest.raises(PerceptionError, match="no hand tracks here"):
        HandTracks.load(tmp_path / "missing.zarr")
    path = _tracks().save(tmp_path / "t.zarr")
    import shutil
    shutil.rmtree(path / "R" / "grip")
    with pytest.raises(PerceptionError, match=r"t.zarr, hand R\] array R/grip missing"):
        HandTracks.load(path)
    attrs = json.loads((path / ".zattrs").read_text())
    attrs["schema"] = "something/else"
    (path / ".zattrs").write_text(json.dumps(attrs))
    with pytest.raises(PerceptionError, match="attribute schema is 'something/else'"):
        HandTracks.load(path)
    with pytest.raises(PerceptionError, match=r"no track for hand 'X'"):
        _tracks()["X"]


def test_summary_reports_dropout_ranges():
    s = _tracks().summary()
    assert "dropout: hand L, frames 8-11 (0.20 s) not tracked" in s


def test_glove_palette_checks():
    from yoto_pipeline.perception.glove_backend import GloveBackend
    bad = {h: dict(glove.PALETTES[h]) for h in ("L", "R")}
    bad["L"]["wrist"] = (0.6, 0.55, 0.5)
    with pytest.raises(PerceptionError, match=r"\[glove palette, hand L\] marker wrist colour"):
        GloveBackend(palettes=bad)
    close = {h: dict(glove.PALETTES[h]) for h in ("L", "R")}
    close["R"]["wrist"] = (1.0, 0.05, 0.0)  # almost the left wrist's red
    with pytest.raises(PerceptionError, match=r"markers L wrist and R wrist are only 3.0 deg apart in hue"):
        GloveBackend(palettes=close)
    from yoto_pipeline.perception.glove_backend import GloveConfig
    with pytest.raises(PerceptionError, match="too wide for the palette's least hue gap"):
        GloveBackend(GloveConfig(hue_tol=8.0))


def test_swapped_calibration_exchanges_the_views():
    """The rig with the cameras' roles exchanged (tracks.swapped_calibration, used to match a
    right-view marker back into the left image): its left view is the right one and vice versa,
    and triangulating on it gives the same world point."""
    from yoto_pipeline.perception.tracks import swapped_calibration
    rig = StereoRig(_general_calib())
    sw = StereoRig(swapped_calibration(rig.calib), rectify=False)
    rng = np.random.default_rng(0)
    X = rig.camera_to_world(np.column_stack([rng.uniform(-0.2, 0.2, (8, 2)), rng.uniform(0.6, 1.4, 8)]))
    np.testing.assert_allclose(sw.project(X, "left"), rig.project(X, "right"), atol=1e-6)
    np.testing.assert_allclose(sw.project(X, "right"), rig.project(X, "left"), atol=1e-6)
    p, err = sw.triangulate(rig.project(X, "right"), rig.project(X, "left"))
    np.testing.assert_allclose(p, X, atol=1e-5)
    assert np.nanmax(err) < 1e-3
    # the epipolar band of a right-view pixel in the left image holds its left match
    assert np.nanmax(sw.epipolar_distance(rig.project(X, "right"), rig.project(X, "left"))) < 1e-3


def test_prefetched_frames_keep_order_errors_and_stop_early():
    """The tracker's frames decode on a thread ahead of it: the same items in the same order, the
    source's error raised where it occurred, and a consumer that stops early stops the thread."""
    import threading
    import time

    from yoto_pipeline.perception.streams import prefetched as _prefetched

    assert list(_prefetched(iter(range(50)), 4)) == list(range(50))

    def failing():
        yield from range(3)
        raise PerceptionError("frame 3 does not decode", frame=3)

    got = []
    with pytest.raises(PerceptionError, match="frame 3"):
        for item in _prefetched(failing(), 2):
            got.append(item)
    assert got == [0, 1, 2]

    produced = []

    def endless():
        i = 0
        while True:
            produced.append(i)
            yield i
            i += 1

    it = _prefetched(endless(), 3)
    assert [next(it) for _ in range(5)] == list(range(5))
    it.close()
    n = len(produced)
    time.sleep(0.3)
    assert len(produced) == n <= 5 + 3 + 2
    assert not any(t.name == "frame-prefetch" for t in threading.enumerate())


def test_errors_pickle_with_their_parts():
    """A worker process's error reaches the parent with the frame, hand and file it names."""
    import pickle

    from yoto_pipeline.demo.errors import DemoError

    e = pickle.loads(pickle.dumps(PerceptionError("no markers", frame=3, hand="L", source="left.mp4")))
    assert (str(e), e.frame, e.hand, e.source) == ("[left.mp4, frame 3, hand L] no markers", 3, "L", "left.mp4")
    d = pickle.loads(pickle.dumps(DemoError("right.mp4: frame 4 does not decode", file="right.mp4", frame=4)))
    assert (str(d), d.file, d.frame, d.field) == ("right.mp4: frame 4 does not decode", "right.mp4", 4, None)

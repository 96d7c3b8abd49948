"""hand_tracks on rendered images: a pick_box workcell with two marker gloves (mocap bodies with the
glove.PALETTES spheres) moved along known poses, filmed by the workcell's binocular camera, encoded
to mp4 and decoded again (compression included) through the raw_video folder contract, then
tracked. Checks 2D detection, stereo lifting (mm against the known marker positions), Algorithm 1
against the known rotations, the monocular estimate, dropouts and grip from contact."""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from yoto_pipeline.demo import glove  # noqa: E402
from yoto_pipeline.demo.ingest import load_raw_video  # noqa: E402
from yoto_pipeline.perception import PerceptionError, track_hands  # noqa: E402
from yoto_pipeline.perception.glove_backend import GloveBackend  # noqa: E402
from yoto_pipeline.perception.hand_pose import rotation_angle_deg  # noqa: E402
from yoto_pipeline.perception.stereo import StereoRig  # noqa: E402
from yoto_pipeline.perception.tracks import HandTracks  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.world.camera import calibration  # noqa: E402
from yoto_pipeline.world.render import SceneRenderer  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pick_box.yaml"
FPS = 20.0

# Marker centres in the hand (TCP-equivalent) frame: the glove's own layout (glove.marker_layout) for
# a half-open hand, so that the fingertip mean is the origin and Alg.1 @ HAND_TO_TCP is exactly the
# hand frame; the fingers here are plain capsules from the palm to each marker.
SHAPE = glove.OPEN  # an open hand: touching with it is a press, not a grasp
LOCAL = {h: glove.marker_layout(SHAPE, h) for h in ("L", "R")}
HIDDEN = (0.0, 0.0, -5.0)


def _glove_xml(hand: str, local: dict | None = None) -> str:
    local = LOCAL if local is None else local
    g = " ".join(str(c) for c in glove.GLOVE_BASE_RGB) + " 1"
    vis = 'contype="0" conaffinity="0" group="2"'
    out = [f'<body name="glove_{hand}" mocap="true" pos="{HIDDEN[0]} {HIDDEN[1]} {HIDDEN[2]}">',
           f'<geom type="box" pos="0 0 -0.1" size="0.035 0.008 0.045" rgba="{g}" {vis}/>',
           f'<geom type="capsule" fromto="0 0 -0.2 0 0 -0.4" size="0.018" rgba="{g}" {vis}/>']
    for m, p in zip(glove.MARKERS, local[hand]):
        c = " ".join(str(v) for v in glove.PALETTES[hand][m])
        if m != "wrist":
            base = np.array([p[0] * 0.8, 0.0, -0.06])
            end = p - 0.016 * (p - base) / np.linalg.norm(p - base)
            out.append(f'<geom type="capsule" fromto="{base[0]} {base[1]} {base[2]} {end[0]} {end[1]} '
                       f'{end[2]}" size="0.0065" rgba="{g}" {vis}/>')
        out.append(f'<geom type="sphere" pos="{p[0]} {p[1]} {p[2]}" size="{glove.MARKER_RADIUS_M}" '
                   f'rgba="{c} 1" {vis}/>')
    out.append("</body>")
    return "".join(out)


def _rot(approach, jaw, twist_deg=0.0):
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(jaw, float) - z * (np.dot(jaw, z))
    y /= np.linalg.norm(y)
    R = np.column_stack([np.cross(y, z), y, z])
    c, s = np.cos(np.radians(twist_deg)), np.sin(np.radians(twist_deg))
    return R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


class GloveScene:
    def __init__(self, shape: glove.HandShape = SHAPE):
        self.task = load_task(FIXTURE)
        scene = build_scene(self.task)
        self.local = {h: glove.marker_layout(shape, h) for h in ("L", "R")}
        xml = scene.xml.replace("</worldbody>", _glove_xml("L", self.local) + _glove_xml("R", self.local)
                                + "</worldbody>")
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.calib = calibration(self.task.workcell.camera)
        self.renderer = SceneRenderer(self.model, self.calib.width, self.calib.height)

    def render(self, poses: dict[str, tuple | None]) -> tuple[np.ndarray, np.ndarray]:
        for hand, pose in poses.items():
            mid = self.model.body(f"glove_{hand}").mocapid[0]
            if pose is None:
                self.data.mocap_pos[mid] = HIDDEN
                continue
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, np.asarray(pose[1], float).ravel())
            self.data.mocap_pos[mid], self.data.mocap_quat[mid] = pose[0], q
        mujoco.mj_forward(self.model, self.data)
        return self.renderer.rgb(self.data, "left"), self.renderer.rgb(self.data, "right")

    def write_raw_video(self, folder: Path, frames: list[tuple[np.ndarray, np.ndarray]]):
        folder.mkdir(parents=True, exist_ok=True)
        for i, which in enumerate(("left", "right")):
            w = imageio_ffmpeg.write_frames(str(folder / f"{which}.mp4"), (self.calib.width, self.calib.height),
                                            fps=FPS, codec="libx264", pix_fmt_out="yuv444p", macro_block_size=1,
                                            quality=None, output_params=["-crf", "10"])
            w.send(None)
            for pair in frames:
                w.send(np.ascontiguousarray(pair[i]))
            w.close()
        (folder / "calibration.json").write_text(self.calib.to_json())
        return load_raw_video(folder)


def _markers(pose, hand: str) -> np.ndarray:
    return np.asarray(pose[0]) + LOCAL[hand] @ np.asarray(pose[1]).T


def _motion(n=30):
    """Both hands moving and turning over the table; R hidden in frames 8-9 (short gap), L hidden
    from frame 18 on (a dropout longer than max_gap_s, at the end of the video)."""
    out = []
    for i in range(n):
        a = 2 * np.pi * i / (n - 1)
        R = (np.array([0.05 + 0.06 * np.cos(a), -0.15 + 0.06 * np.sin(a), 0.22 + 0.04 * np.sin(2 * a)]),
             _rot((0.5, 0.1 * np.sin(a), 0.85), (-0.85, 0.0, 0.5), 25 * np.sin(a)))
        L = (np.array([-0.02 + 0.05 * np.sin(a), 0.17 + 0.04 * np.cos(a), 0.16 + 0.05 * np.cos(a)]),
             _rot((0.7, -0.2, -0.5), (-0.6, 0.0, 0.2 + 0.3 * np.sin(a)), -20 * np.cos(a)))
        out.append({"L": None if i >= 18 else L, "R": None if i in (8, 9) else R})
    return out


@pytest.fixture(scope="module")
def scene():
    s = GloveScene()
    yield s
    s.renderer.close()


@pytest.fixture(scope="module")
def moving(scene, tmp_path_factory):
    poses = _motion()
    frames = [scene.render(p) for p in poses]
    raw = scene.write_raw_video(tmp_path_factory.mktemp("raw_moving"), frames)
    tracks = track_hands(raw, "glove", None)
    return poses, raw, tracks, None


def test_2d_detection_on_decoded_frames(scene, moving):
    poses, raw, tracks, _ = moving
    rig = StereoRig(raw.calibration)
    backend = GloveBackend()
    errs = []
    for f, left in enumerate(raw.iter_frames("left")):
        dets = backend.detect(left, f)
        for hand in ("L", "R"):
            if poses[f][hand] is None:
                assert hand not in dets, f"frame {f}: hand {hand} is out of view but was detected"
                continue
            d = dets[hand]
            truth = rig.project(_markers(poses[f][hand], hand), "left")
            errs += list(np.linalg.norm(d.keypoints[d.seen] - truth[d.seen], axis=1))
    errs = np.array(errs)
    assert len(errs) > 0.8 * 6 * (18 + 28)
    assert np.median(errs) < 1.0 and np.percentile(errs, 95) < 2.5, (np.median(errs), np.percentile(errs, 95))
    assert np.array_equal(tracks["L"].detected, [p["L"] is not None for p in poses])
    assert np.array_equal(tracks["R"].detected, [p["R"] is not None for p in poses])


def test_stereo_centre_beats_monocular(moving):
    poses, raw, tracks, _ = moving
    err, err_mono, err_marker = [], [], []
    for hand in ("L", "R"):
        tr = tracks[hand]
        for f, p in enumerate(poses):
            if p[hand] is None or tr.interpolated[f]:
                continue
            m = _markers(p[hand], hand)
            centre = m[1:].mean(axis=0)
            assert np.allclose(centre, p[hand][0])  # the fingertip mean is the TCP position
            err.append(np.linalg.norm(tr.center_3d[f] - centre) * 1000)
            err_mono.append(np.linalg.norm(tr.center_mono_3d[f] - centre) * 1000)
            ok = np.isfinite(tr.keypoints_3d[f]).all(axis=1)
            err_marker += list(np.linalg.norm(tr.keypoints_3d[f][ok] - m[ok], axis=1) * 1000)
    err, err_mono = np.array(err), np.array(err_mono)
    assert len(err) >= 40
    assert np.median(err) <= 3.0 and np.percentile(err, 95) <= 8.0, (np.median(err), np.percentile(err, 95))
    assert np.median(err_marker) <= 4.0
    assert np.median(err_mono) >= 3 * np.median(err), (np.median(err_mono), np.median(err))
    assert np.median(err_mono) < 100  # a real estimate, not noise


def test_rotation_by_algorithm1_matches_the_hand_pose(moving):
    poses, raw, tracks, _ = moving
    ang = []
    for hand in ("L", "R"):
        for f, p in enumerate(poses):
            if p[hand] is not None:
                ang.append(rotation_angle_deg(tracks[hand].rotation[f], p[hand][1]))
    ang = np.array(ang)
    assert np.median(ang) < 4.0 and np.percentile(ang, 90) < 10.0, (np.median(ang), np.percentile(ang, 90))


def test_dropouts_interpolated_or_reported(moving):
    poses, raw, tracks, _ = moving
    R = tracks["R"]
    assert R.interpolated[8] and R.interpolated[9] and not R.interpolated[7]
    assert np.isfinite(R.center_3d[8:10]).all()
    truth = np.array([poses[f]["R"][0] for f in (7, 10)])
    assert np.linalg.norm(R.center_3d[8] - (2 * truth[0] + truth[1]) / 3) < 0.006
    assert tracks.dropouts == [("L", 18, 29)]
    assert np.isnan(tracks["L"].center_3d[18:]).all() and np.isnan(tracks["L"].keypoints_2d[18:]).all()
    assert "hand L, frames 18-29" in tracks.summary()


def test_tracks_roundtrip(moving, tmp_path):
    # the frame-pair rate is a benchmark (benchmarks/perception.py, BENCHMARKS.md), not a timed test
    poses, raw, tracks, _ = moving
    back = HandTracks.load(tracks.save(tmp_path / "hand_tracks.zarr"))
    assert np.array_equal(back["R"].center_3d, tracks["R"].center_3d, equal_nan=True)
    assert back.dropouts == tracks.dropouts


def test_touch_without_closing_is_contact_not_a_grasp(scene, tmp_path):
    """The right hand's middle fingertip comes to touch the can (marker surface on the can's
    surface) for frames 6-15 and backs off, its fingers never closing; the left hand stays clear of
    everything. Touching exactly then, from local stereo alone and with the observed can cloud as
    well; the grip stays open (a press, not a grasp)."""
    xs = [-0.22, -0.19, -0.16, -0.13, -0.11, -0.095] + [-0.081] * 10 + [-0.095, -0.11, -0.13, -0.16, -0.19, -0.22]
    Rr = _rot((1, 0, 0), (0, 1, 0))  # jaw sideways: only the middle and index tips come near the can
    Ll = (np.array([-0.02, 0.2, 0.2]), _rot((0.7, -0.2, -0.5), (-0.6, 0.0, 0.3)))
    middle = LOCAL["R"][glove.MARKERS.index("middle_tip")]
    frames = [scene.render({"R": (np.array([x + 0.04, -0.15, 0.06]) - Rr @ middle, Rr), "L": Ll}) for x in xs]
    raw = scene.write_raw_video(tmp_path / "raw_touch", frames)
    want = np.array([0] * 6 + [1] * 10 + [0] * 6)
    stereo_only = track_hands(raw, "glove", None)
    got = stereo_only["R"].touching
    # the index tip comes within touching distance a frame or two before and after the middle tip does
    assert np.sum(got != want) <= 3 and got[7:15].all() and not got[:5].any() and not got[18:].any(), got
    assert not stereo_only["L"].touching.any()
    assert not stereo_only["R"].grip.any() and not stereo_only["L"].grip.any()
    rng = np.random.default_rng(3)
    th, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0, 0.10, 3000)
    can = np.column_stack([0.03 * np.cos(th), -0.15 + 0.03 * np.sin(th), z])
    with_objects = track_hands(raw, "glove", {"can": can})
    got = with_objects["R"].touching
    # the index tip comes within touching distance a frame or two before and after the middle tip does
    assert np.sum(got != want) <= 3 and got[7:15].all() and not got[:5].any() and not got[18:].any(), got
    assert not with_objects["L"].touching.any()
    assert not with_objects["R"].grip.any()
    d = with_objects["R"].contact_distance
    assert np.nanmin(d[8:14]) < 0.02 and np.nanmin(d[:3]) > 0.08


def test_an_empty_fist_is_closed_without_contact(tmp_path):
    """Both hands clenched to empty fists (glove.CLOSED_EMPTY) move through the air touching nothing:
    contact cannot see it, the fitted articulation does: the grip is closed, nothing is touched. (The
    open hands of the other tests never read closed.)"""
    fists = GloveScene(glove.CLOSED_EMPTY)
    try:
        frames = [fists.render({h: p for h, p in poses.items() if h == "R" or p is not None})
                  for poses in _motion(14)]
        raw = fists.write_raw_video(tmp_path / "raw_fists", frames)
    finally:
        fists.renderer.close()
    tracks = track_hands(raw, "glove", None)
    for h in ("L", "R"):
        seen = tracks[h].detected & np.isfinite(tracks[h].articulation[:, 0])
        assert seen.sum() >= 8, (h, seen)
        assert np.nanmax(tracks[h].articulation[seen, 0]) < 0.04, tracks[h].articulation[:, 0]
        assert tracks[h].grip[seen].all() and not tracks[h].touching.any(), (h, tracks[h].grip)


def test_frame_size_mismatch_names_frame_and_stream(scene, tmp_path):
    poses = _motion(4)
    frames = [scene.render(p) for p in poses]
    raw = scene.write_raw_video(tmp_path / "raw_small", frames)

    class Shrunk:
        folder, calibration, fps, n_frames = raw.folder, raw.calibration, raw.fps, raw.n_frames

        def iter_frames(self, which):
            for i, img in enumerate(raw.iter_frames(which)):
                yield img[:, :320] if (which == "right" and i == 2) else img

    with pytest.raises(PerceptionError, match=r"frame 2\] right image is uint8 \(480, 320, 3\)"):
        track_hands(Shrunk())

    class Short(Shrunk):
        def iter_frames(self, which):
            for i, img in enumerate(raw.iter_frames(which)):
                if which == "left" and i == 3:
                    return
                yield img

    with pytest.raises(PerceptionError, match=r"frame 3\] left.mp4 ended at frame 3 while the other stream goes on"):
        track_hands(Short())


def test_tracks_of_frames_decoded_ahead_equal_those_of_the_frames_in_order(moving):
    """track_hands decodes the video on a thread ahead of the tracker; the tracks are the same, array
    for array, as track_frames over the same frames decoded beforehand."""
    from yoto_pipeline.perception.tracks import track_frames

    poses, raw, tracks, _ = moving
    frames = list(zip(raw.iter_frames("left"), raw.iter_frames("right")))
    got = track_frames(frames, raw.calibration, raw.fps, raw.n_frames, "glove", None)
    assert got.dropouts == tracks.dropouts and got.backend == tracks.backend
    for h in ("L", "R"):
        for name in ("keypoints_2d", "keypoints_3d", "center_3d", "center_mono_3d", "rotation", "grip",
                     "articulation", "contact_distance", "interpolated"):
            np.testing.assert_array_equal(getattr(got[h], name), getattr(tracks[h], name), err_msg=name)


def test_a_stream_that_stops_decoding_is_named(scene, tmp_path):
    """A right video shorter than the frame count: the error names the file and the frame, raised
    from the decoding thread where the tracker reaches that frame."""
    from dataclasses import replace as _replace

    from yoto_pipeline.demo.errors import DemoError

    frames = [scene.render(p) for p in _motion(6)]
    raw = scene.write_raw_video(tmp_path / "raw_long", frames)
    short = scene.write_raw_video(tmp_path / "raw_short", frames[:4])
    cut = _replace(raw, right_path=short.right_path)
    with pytest.raises(DemoError, match=r"raw_short/right.mp4: frame 4 does not decode") as info:
        track_hands(cut, "glove", None)
    assert info.value.frame == 4 and info.value.file.endswith("raw_short/right.mp4")

"""Object observation from the first stereo frame: SGBM -> cloud -> table plane -> DBSCAN -> assignment.

The first frame is rendered here (build_scene + the binocular camera) and sent once through H.264
(libx264, crf 12, yuv444p: the raw_video contract) so that the stereo matcher sees video pixels.
The scene's true object poses are read only to score the result.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import imageio_ffmpeg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from yoto_pipeline.perception.objects import ObjectObservation, observe_objects, observe_pair  # noqa: E402
from yoto_pipeline.perception.errors import PerceptionError  # noqa: E402
from yoto_pipeline.perception.segmentation import (GeometricSegmenter, Segmentation, StereoPair,  # noqa: E402
                                                   disparity_map, make_segmenter, object_targets)
from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.spec.models import Pose2D  # noqa: E402
from yoto_pipeline.world.camera import calibration  # noqa: E402
from yoto_pipeline.world.render import SceneRenderer  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PICK_BOX = ROOT / "tests" / "fixtures" / "pick_box.yaml"
REORIENT_PEN = ROOT / "task_specs" / "reorient_pen.yaml"


def h264_roundtrip(images: list[np.ndarray]) -> list[np.ndarray]:
    """Encode RGB frames as one libx264 crf 12 yuv444p stream and decode them again."""
    with tempfile.TemporaryDirectory() as tmp:
        out = []
        for i, img in enumerate(images):
            cv2.imwrite(f"{tmp}/{i}.png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", "-i", f"{tmp}/{i}.png",
                            "-c:v", "libx264", "-crf", "12", "-pix_fmt", "yuv444p", f"{tmp}/{i}.mp4"], check=True)
            cap = cv2.VideoCapture(f"{tmp}/{i}.mp4")
            ok, frame = cap.read()
            cap.release()
            assert ok, "the H.264 test stream could not be decoded"
            out.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        return out


def first_frame(task, poses=None):
    scene = build_scene(task, poses=poses)
    data = scene.make_data()
    with SceneRenderer.for_scene(scene) as r:
        left, right = r.rgb(data, "left"), r.rgb(data, "right")
    left, right = h264_roundtrip([left, right])
    truth = {}
    for t in object_targets(task):
        p = np.asarray(data.site(f"{t.name}/body").xpos, float)
        truth[t.name] = p + np.array([0.0, 0.0, t.height_m / 2])
    return StereoPair(left, right, calibration(task.workcell.camera), 0, f"{task.name} (rendered)"), truth


@pytest.fixture(scope="module", params=[PICK_BOX, REORIENT_PEN], ids=["pick_box", "reorient_pen"])
def observed(request):
    task = load_task(request.param)
    pair, truth = first_frame(task)
    return task, pair, truth, observe_pair(pair, task)


def test_every_object_found_near_its_true_centre(observed):
    task, _, truth, obs = observed
    assert set(obs.names) == {o.name for o in task.spec.objects}
    for name, centre in truth.items():
        err = np.linalg.norm(obs[name].center - centre)
        assert err < 0.02, f"{task.name}/{name}: box centre {obs[name].center.round(3)} is {err * 1000:.0f} mm " \
                           f"from the true centre {centre.round(3)}"
        assert len(obs[name].points) >= 50, f"{task.name}/{name}: only {len(obs[name].points)} points"


def test_object_points_stay_on_their_object(observed):
    """No robot-arm or table points: every point lies within 3 cm of the object's true box and above
    the table."""
    task, _, truth, obs = observed
    targets = {t.name: t for t in object_targets(task)}
    for name, obj in obs.objects.items():
        t = targets[name]
        out = t.outside_distance(obj.points, obj.points[:, 2])
        assert np.percentile(out, 99) < 0.03, f"{task.name}/{name}: 1% of its points lie {np.percentile(out, 99):.3f} m outside it"
        assert obj.points[:, 2].min() > 0.0, f"{task.name}/{name}: table points kept"
    # the scene cloud keeps what is above the table (the robot arms at home included)
    assert len(obs.scene_points) > sum(len(o.points) for o in obs.objects.values())
    assert abs(obs.table_plane[2]) > 0.99


def test_textureless_pixels_give_no_disparity(observed):
    """The plain table has no texture: the matcher's guesses there are rejected, edges are kept."""
    _, pair, _, _ = observed
    d = disparity_map(pair.left, pair.right)
    gray = cv2.cvtColor(pair.left, cv2.COLOR_RGB2GRAY).astype(float)
    flat = cv2.boxFilter(np.abs(cv2.Sobel(gray, cv2.CV_64F, 1, 0, ksize=3)) / 4, -1, (9, 9)) < 0.5
    assert flat.mean() > 0.3  # the frame really has large uniform areas
    assert (d[flat] > 0).mean() < 0.01
    assert (d > 0).sum() > 2000


def test_save_load_roundtrip(observed, tmp_path):
    _, _, _, obs = observed
    path = obs.save(tmp_path / "objects.npz")
    back = ObjectObservation.load(path)
    assert back.names == obs.names and back.task == obs.task and back.backend == "geometric"
    for name in obs.names:
        np.testing.assert_allclose(back[name].points, obs[name].points, atol=1e-6)
        np.testing.assert_allclose(back[name].centroid, obs[name].centroid, atol=1e-6)
    np.testing.assert_allclose(back.T_world_camera, obs.T_world_camera)
    assert back.summary() == obs.summary()
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(PerceptionError, match="bad.npz"):
        ObjectObservation.load(tmp_path / "bad.npz")


def test_deterministic(observed):
    task, pair, _, obs = observed
    again = observe_pair(pair, task)
    for name in obs.names:
        assert np.array_equal(again[name].points, obs[name].points)


def test_missing_object_is_an_error_that_names_it():
    task = load_task(PICK_BOX)
    # the can stands 25 cm away from where the task file says
    pair, _ = first_frame(task, poses={"can": Pose2D(xy=(0.25, -0.4), yaw_deg=0.0)})
    with pytest.raises(PerceptionError, match=r"object 'can'.*placement xy=\[0.0, -0.15\]"):
        observe_pair(pair, task)


class _FakeRaw:
    """The part of demo.ingest.RawVideo that observe_objects uses."""

    def __init__(self, pair):
        self.pair, self.calibration, self.n_frames, self.folder = pair, pair.calibration, 3, "fake_raw"

    def read_frame(self, which, index):
        return {"left": self.pair.left, "right": self.pair.right}[which]


def test_observe_objects_reads_the_raw_video_frame(observed):
    task, pair, _, obs = observed
    got = observe_objects(_FakeRaw(pair), task, frame=0)
    assert np.array_equal(got[obs.names[0]].points, obs[obs.names[0]].points)
    with pytest.raises(PerceptionError, match="fake_raw: frame 7"):
        observe_objects(_FakeRaw(pair), task, frame=7)


def test_backend_is_pluggable(observed):
    task, pair, _, _ = observed

    class Fixed:
        name = "fixed"

        def segment(self, pair, targets):
            objs = {t.name: np.array([[t.xy[0], t.xy[1], t.height_m / 2]]) for t in targets}
            return Segmentation(objs, {k: np.ones((1, 3)) for k in objs}, np.zeros((1, 3)), np.zeros((1, 3)),
                                np.array([0, 0, 1.0, 0]))

    obs = observe_pair(pair, task, backend=Fixed())
    assert obs.backend == "fixed" and all(len(o.points) == 1 for o in obs.objects.values())
    assert isinstance(make_segmenter("geometric"), GeometricSegmenter)
    with pytest.raises(PerceptionError, match="unknown segmentation backend 'sam'"):
        make_segmenter("sam")
    with pytest.raises(PerceptionError, match="not a segmentation backend"):
        make_segmenter(object())

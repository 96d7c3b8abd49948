"""raw_video ingestion: a recorded demonstration named by the task YAML is validated (both streams
readable, same frame count and rate, size = calibration, calibration complete) and copied; every
bad input raises DemoError naming the file and what is wrong, and nothing is half-written."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from yoto_pipeline.demo.errors import DemoError
from yoto_pipeline.demo.ingest import (CALIBRATION_FILE, ingest_recorded, load_calibration, load_raw_video,
                                       probe_stream)
from yoto_pipeline.demo.synthetic import make_raw_video, open_writer
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.camera import calibration

ROOT = Path(__file__).resolve().parent.parent
FIXTURE = ROOT / "tests" / "fixtures" / "pick_box.yaml"
W, H = 640, 480


def _frames(n: int, seed: int) -> list[np.ndarray]:
    """Smooth moving test pattern (cheap to encode) with a frame-number stripe."""
    rng = np.random.default_rng(seed)
    base = (rng.random((H // 16, W // 16, 3)) * 255).astype(np.uint8).repeat(16, 0).repeat(16, 1)
    out = []
    for i in range(n):
        img = np.roll(base, 8 * i, axis=1).copy()
        img[:12, : 20 * (i + 1)] = 255
        out.append(img)
    return out


def _write(path: Path, n: int, fps: float = 20, seed: int = 0, size=(W, H)) -> None:
    w = open_writer(path, size[0], size[1], fps)
    for f in _frames(n, seed):
        w.send(np.ascontiguousarray(f[: size[1], : size[0]]))
    w.close()


@pytest.fixture(scope="module")
def task():
    return load_task(FIXTURE)


@pytest.fixture(scope="module")
def recording(tmp_path_factory, task):
    """A valid 12-frame recording in the raw_video layout."""
    d = tmp_path_factory.mktemp("recording")
    _write(d / "left.mp4", 12, seed=1)
    _write(d / "right.mp4", 12, seed=2)
    (d / CALIBRATION_FILE).write_text(calibration(task.workcell.camera).to_json())
    return d


def _copy(recording: Path, tmp_path: Path) -> Path:
    d = tmp_path / "rec"
    shutil.copytree(recording, d)
    return d


def test_valid_recording_loads_and_reads_frames(recording, task):
    raw = load_raw_video(recording)
    assert (raw.n_frames, raw.fps, raw.width, raw.height) == (12, 20.0, W, H)
    expected = calibration(task.workcell.camera)
    assert np.allclose(raw.calibration.K_left, expected.K_left)
    assert np.allclose(raw.calibration.T_world_camera, expected.T_world_camera)
    frames = list(raw.iter_frames("left"))
    assert len(frames) == 12 and frames[0].shape == (H, W, 3) and frames[0].dtype == np.uint8
    # frame 5 decoded on its own equals frame 5 of the sequence; the stripe says which frame it is
    f5 = raw.read_frame("left", 5)
    assert np.array_equal(f5, frames[5])
    assert f5[:12, : 20 * 6].mean() > 240 and f5[:12, 20 * 6 + 4: 20 * 7].mean() < 250
    # high-quality encoding: pixels within a few levels of the source
    src = _frames(12, 1)[5]
    assert np.abs(f5.astype(int) - src).mean() < 3.0
    with pytest.raises(DemoError, match="out of range 0-11"):
        raw.read_frame("right", 12)
    with pytest.raises(DemoError, match="unknown stream"):
        raw.read_frame("middle", 0)


def test_unreadable_video_names_the_file(recording, tmp_path):
    d = _copy(recording, tmp_path)
    (d / "left.mp4").write_text("this is not a video\n")
    with pytest.raises(DemoError) as err:
        load_raw_video(d)
    assert str(d / "left.mp4") in str(err.value) and "unreadable" in str(err.value)
    (d / "left.mp4").write_bytes(b"")
    with pytest.raises(DemoError, match=r"left video is unreadable: the file is empty"):
        load_raw_video(d)


def test_truncated_video_names_file_and_frames(recording, tmp_path):
    d = _copy(recording, tmp_path)
    _write(d / "right.mp4", 40, seed=3)
    data = (d / "right.mp4").read_bytes()
    (d / "right.mp4").write_bytes(data[: int(len(data) * 0.8)])
    with pytest.raises(DemoError) as err:
        probe_stream(d / "right.mp4", "right")
    msg = str(err.value)
    assert str(d / "right.mp4") in msg
    assert "truncated" in msg and "declares 40 frames" in msg
    assert err.value.frame is not None and 0 < err.value.frame < 40
    assert f"missing from frame {err.value.frame}" in msg
    # cut before the first frame's data: nothing decodes at all
    (d / "right.mp4").write_bytes(data[:2000])
    with pytest.raises(DemoError, match="right video is unreadable"):
        load_raw_video(d)


def test_frame_count_mismatch(recording, tmp_path):
    d = _copy(recording, tmp_path)
    _write(d / "right.mp4", 9, seed=2)
    with pytest.raises(DemoError) as err:
        load_raw_video(d)
    msg = str(err.value)
    assert "frame counts differ" in msg and "left has 12 frames, right 9" in msg
    assert str(d / "left.mp4") in msg and str(d / "right.mp4") in msg
    assert "frames 9-11" in msg


def test_fps_mismatch(recording, tmp_path):
    d = _copy(recording, tmp_path)
    _write(d / "right.mp4", 12, fps=15, seed=2)
    with pytest.raises(DemoError, match=r"frame rates differ: left 20 fps, right 15 fps") as err:
        load_raw_video(d)
    assert str(d / "right.mp4") in str(err.value)


def test_size_must_match_calibration(recording, tmp_path):
    d = _copy(recording, tmp_path)
    for side in ("left", "right"):
        _write(d / f"{side}.mp4", 12, seed=4, size=(320, 240))
    with pytest.raises(DemoError, match=r"frame size 320x240 does not match the calibration's image_size 640x480"):
        load_raw_video(d)


@pytest.mark.parametrize("field", ["K_right", "T_world_camera", "dist_left", "image_size"])
def test_missing_calibration_field(recording, tmp_path, field):
    d = _copy(recording, tmp_path)
    data = json.loads((d / CALIBRATION_FILE).read_text())
    del data[field]
    (d / CALIBRATION_FILE).write_text(json.dumps(data))
    with pytest.raises(DemoError) as err:
        load_raw_video(d)
    msg = str(err.value)
    assert str(d / CALIBRATION_FILE) in msg and "incomplete" in msg and repr(field) in msg
    assert err.value.field == field


@pytest.mark.parametrize("field,value,expected", [
    ("K_left", [[1, 0, 0], [0, 1, 0]], "field 'K_left' has shape [2, 3], expected [3, 3]"),
    ("R_right_left", [[1, 0, 0], [0, 1, 0], [0, 0, 2]], "field 'R_right_left' is not a rotation matrix"),
    ("dist_right", [0, 0, 0], "field 'dist_right' has 3 coefficients"),
    ("t_right_left", [0, 0, 0], "field 't_right_left' is (almost) zero"),
    ("image_size", [640], "field 'image_size' must be [width, height]"),
])
def test_malformed_calibration_field(recording, tmp_path, field, value, expected):
    d = _copy(recording, tmp_path)
    data = json.loads((d / CALIBRATION_FILE).read_text())
    data[field] = value
    (d / CALIBRATION_FILE).write_text(json.dumps(data))
    with pytest.raises(DemoError) as err:
        load_calibration(d / CALIBRATION_FILE)
    assert expected in str(err.value) and str(d / CALIBRATION_FILE) in str(err.value)
    (d / CALIBRATION_FILE).write_text("{not json")
    with pytest.raises(DemoError, match="not valid JSON"):
        load_calibration(d / CALIBRATION_FILE)


def _task_with_demo(tmp_path: Path, rec: Path) -> Path:
    spec = yaml.safe_load(FIXTURE.read_text())
    spec["workcell"] = str(ROOT / "task_specs" / "workcell.yaml")
    spec["demonstration"] = {"left_video": f"{rec.name}/left.mp4", "right_video": f"{rec.name}/right.mp4",
                             "calibration": f"{rec.name}/{CALIBRATION_FILE}"}
    path = tmp_path / "recorded_task.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_ingest_recorded_copies_atomically(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    task = load_task(_task_with_demo(tmp_path, rec))
    referenced = ingest_recorded(task)
    assert referenced.left_path == (rec / "left.mp4").resolve() and referenced.n_frames == 12
    out = tmp_path / "runs" / "raw_video"
    raw = make_raw_video(task, out)          # the asset entry point takes the recorded branch
    assert raw.folder == out and raw.n_frames == 12
    assert sorted(p.name for p in out.iterdir()) == ["calibration.json", "left.mp4", "right.mp4"]
    assert (out / "left.mp4").read_bytes() == (rec / "left.mp4").read_bytes()
    assert raw.load_groundtruth() is None
    # a bad right stream: DemoError, the previous copy stays intact, no temporary folder is left
    before = (out / "right.mp4").read_bytes()
    _write(rec / "right.mp4", 7, seed=2)
    with pytest.raises(DemoError, match="frame counts differ"):
        ingest_recorded(task, out)
    assert (out / "right.mp4").read_bytes() == before
    assert [p.name for p in out.parent.iterdir()] == ["raw_video"]


def test_ingest_recorded_missing_file_names_the_field(recording, tmp_path):
    rec = _copy(recording, tmp_path)
    task = load_task(_task_with_demo(tmp_path, rec))
    (rec / "right.mp4").unlink()
    with pytest.raises(DemoError) as err:
        ingest_recorded(task, tmp_path / "out")
    assert "demonstration.right_video: file not found" in str(err.value)
    assert str(task.path) in str(err.value)
    assert not (tmp_path / "out").exists()


def test_ingest_without_demonstration_is_an_error(task):
    with pytest.raises(DemoError, match="names no recorded demonstration"):
        ingest_recorded(task)

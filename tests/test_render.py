"""Offscreen rendering: sizes, stereo, depth consistent with the calibration, renderer reuse, PNGs."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.world.camera import calibration  # noqa: E402
from yoto_pipeline.world.render import (RenderError, SceneRenderer, depth_to_png16, png_bytes,  # noqa: E402
                                        preview_png)
from yoto_pipeline.world.scene import build_scene  # noqa: E402

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pick_box.yaml"


@pytest.fixture(scope="module")
def scene():
    return build_scene(load_task(FIXTURE))


@pytest.fixture(scope="module")
def renderer(scene):
    with SceneRenderer.for_scene(scene) as r:
        yield r


def _project(calib, point_world, camera: str):
    """Pixel (u, v) and optical-axis depth of a world point in the left or right camera (OpenCV)."""
    T = calib.T_world_camera
    p_left = T[:3, :3].T @ (np.asarray(point_world, float) - T[:3, 3])
    p = p_left if camera == "left" else calib.R_right_left @ p_left + calib.t_right_left
    K = calib.K_left if camera == "left" else calib.K_right
    uvw = K @ p
    return uvw[0] / uvw[2], uvw[1] / uvw[2], p[2]


def test_stereo_rgb_at_camera_size_deterministic(scene, renderer):
    cam = scene.task.workcell.camera
    data = scene.make_data()
    frame = renderer.stereo(data)
    for img in (frame.left_rgb, frame.right_rgb):
        assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
        assert img.std() > 10  # not a blank frame
    assert np.abs(frame.left_rgb.astype(int) - frame.right_rgb).mean() > 1  # two viewpoints
    assert np.array_equal(renderer.rgb(data, "left"), frame.left_rgb)  # same state, same pixels


def test_depth_and_colour_agree_with_calibration(scene, renderer):
    """The top centre of the box projects, through calibration(), onto a box-coloured pixel whose
    rendered depth equals the point's camera z, in both cameras."""
    calib = calibration(scene.task.workcell.camera)
    data = scene.make_data()
    pose, size = scene.poses["block"], np.asarray(scene.instances["block"].size_cm) / 100
    top = (pose.xy[0], pose.xy[1], size[2])
    for camera in ("left", "right"):
        u, v, z = _project(calib, top, camera)
        # a few pixels below the top edge's centre: still on the top face
        ui, vi = int(round(u)), int(round(v)) + 2
        depth = renderer.depth(data, camera)
        assert depth.shape == (calib.height, calib.width) and depth.dtype == np.float32
        assert np.isfinite(depth).all() and depth.min() > 0
        assert depth[vi, ui] == pytest.approx(z, abs=0.01), camera
        r, g, b = renderer.rgb(data, camera)[vi, ui].astype(int)
        assert r > g > b, f"{camera}: pixel {(ui, vi)} is {(r, g, b)}, expected the orange block"
    # right camera sits +baseline along the left camera's x: the point shifts left by f*b/z pixels
    ul, _, zl = _project(calib, top, "left")
    ur, _, _ = _project(calib, top, "right")
    assert ul - ur == pytest.approx(calib.K_left[0, 0] * calib.baseline_m / zl, rel=1e-6)


def test_depth_does_not_disturb_rgb_and_moves_with_the_state(scene, renderer):
    data = scene.make_data()
    before = renderer.rgb(data)
    renderer.depth(data)
    assert np.array_equal(renderer.rgb(data), before)
    qadr = scene.model.jnt_qposadr[scene.model.joint("block/free").id]
    data.qpos[qadr + 2] += 0.2  # lift the block 20 cm
    import mujoco
    mujoco.mj_forward(scene.model, data)
    assert not np.array_equal(renderer.rgb(data), before)


def test_one_renderer_per_size_and_size_limits(scene):
    with SceneRenderer(scene.model, 320, 240) as r:
        data = scene.make_data()
        assert r.rgb(data).shape == (240, 320, 3)
        first = r._renderers[(320, 240)]
        r.depth(data)
        r.rgb(data, "right")
        assert list(r._renderers) == [(320, 240)] and r._renderers[(320, 240)] is first
        assert r.rgb(data, width=160, height=120).shape == (120, 160, 3)
        assert len(r._renderers) == 2
        with pytest.raises(RenderError, match="exceeds the model's offscreen buffer 640x480"):
            r.rgb(data, width=1280, height=960)
        with pytest.raises(RenderError, match="unknown camera 'top'"):
            r.rgb(data, "top")


def test_png_encoding_round_trips():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(png_bytes(rgb), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, rgb)
    small = cv2.imdecode(np.frombuffer(png_bytes(rgb, max_width=20), np.uint8), cv2.IMREAD_COLOR)
    assert small.shape == (15, 20, 3)
    depth = np.array([[0.5, 1.2344], [np.inf, 0.0]], np.float32)
    mm = cv2.imdecode(np.frombuffer(depth_to_png16(depth), np.uint8), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16 and mm.tolist() == [[500, 1234], [0, 0]]
    with pytest.raises(RenderError, match="float64"):
        png_bytes(np.zeros((2, 2)))


def test_preview_png(scene, renderer):
    png = preview_png(scene, camera="right", renderer=renderer, max_width=320)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).shape == (240, 320, 3)

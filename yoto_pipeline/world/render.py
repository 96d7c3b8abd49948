"""Offscreen rendering of a workcell through its binocular camera (MuJoCo, EGL by default).

MuJoCo picks its GL backend when it is first imported, from MUJOCO_GL. This module sets
MUJOCO_GL=egl if nothing set it before; a process that imported mujoco earlier with another
backend gets a RenderError that says so when the first renderer is created.

Images follow the camera convention of calibration(): row 0 is the top of the image, RGB uint8
(H, W, 3); depth is float32 (H, W) metres along the optical axis (the OpenCV z of each pixel).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from dataclasses import dataclass  # noqa: E402

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

CAMERAS = {"left": "cam_left", "right": "cam_right"}


class RenderError(RuntimeError):
    """Rendering could not be set up or a request was invalid; the message says which camera/size."""


def _camera_name(camera: str) -> str:
    if camera in CAMERAS:
        return CAMERAS[camera]
    if camera in CAMERAS.values():
        return camera
    raise RenderError(f"unknown camera {camera!r}; expected one of {sorted(CAMERAS)} or {sorted(CAMERAS.values())}")


@dataclass
class StereoFrame:
    left_rgb: np.ndarray
    right_rgb: np.ndarray
    left_depth: np.ndarray | None = None
    right_depth: np.ndarray | None = None


class SceneRenderer:
    """Renders one model's cameras. Holds one mujoco.Renderer per image size (created on first use
    and reused for every later frame of that size); close() frees the GL contexts."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int):
        self.model = model
        self.width = int(width)
        self.height = int(height)
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        # a camera sees what a real one would: geoms only, no sites (frames), joints or contacts
        self.scene_option = mujoco.MjvOption()
        self.scene_option.sitegroup[:] = 0
        for cam in CAMERAS.values():
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, cam) < 0:
                raise RenderError(f"the model has no camera {cam!r}; build it with world.scene.build_scene")

    @classmethod
    def for_scene(cls, scene) -> "SceneRenderer":
        """A renderer at the workcell camera's image size."""
        cam = scene.task.workcell.camera
        return cls(scene.model, cam.width, cam.height)

    def _renderer(self, width: int | None, height: int | None) -> mujoco.Renderer:
        size = (int(width or self.width), int(height or self.height))
        renderer = self._renderers.get(size)
        if renderer is None:
            offw, offh = self.model.vis.global_.offwidth, self.model.vis.global_.offheight
            if size[0] > offw or size[1] > offh:
                raise RenderError(f"image size {size[0]}x{size[1]} exceeds the model's offscreen buffer {offw}x{offh}")
            try:
                renderer = mujoco.Renderer(self.model, height=size[1], width=size[0])
            except Exception as exc:  # GL context creation: the message depends on the backend
                raise RenderError(
                    f"cannot create a {size[0]}x{size[1]} offscreen renderer with MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL')!r} ({exc}). Set MUJOCO_GL=egl before anything imports "
                    f"mujoco, and install libegl1/libegl-mesa0 (scripts/install_system_deps.sh)") from exc
            self._renderers[size] = renderer
        return renderer

    def rgb(self, data: mujoco.MjData, camera: str = "left", width: int | None = None,
            height: int | None = None) -> np.ndarray:
        r = self._renderer(width, height)
        r.disable_depth_rendering()
        r.update_scene(data, camera=_camera_name(camera), scene_option=self.scene_option)
        return r.render().copy()

    def depth(self, data: mujoco.MjData, camera: str = "left", width: int | None = None,
              height: int | None = None) -> np.ndarray:
        r = self._renderer(width, height)
        r.enable_depth_rendering()
        try:
            r.update_scene(data, camera=_camera_name(camera), scene_option=self.scene_option)
            return r.render().copy()
        finally:
            r.disable_depth_rendering()

    def stereo(self, data: mujoco.MjData, depth: bool = False) -> StereoFrame:
        frame = StereoFrame(self.rgb(data, "left"), self.rgb(data, "right"))
        if depth:
            frame.left_depth = self.depth(data, "left")
            frame.right_depth = self.depth(data, "right")
        return frame

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def png_bytes(image: np.ndarray, max_width: int | None = None) -> bytes:
    """Encode an RGB uint8 (H, W, 3), gray uint8 or gray uint16 (H, W) image as PNG; optionally
    downscaled (area filter) so that its width is at most max_width."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif not (img.ndim == 2 and img.dtype in (np.uint8, np.uint16)):
        raise RenderError(f"png_bytes takes RGB uint8 (H,W,3) or gray uint8/uint16 (H,W), got {img.dtype} {img.shape}")
    if max_width is not None and img.shape[1] > max_width:
        h = max(1, round(img.shape[0] * max_width / img.shape[1]))
        img = cv2.resize(img, (max_width, h), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RenderError(f"PNG encoding failed for an image of shape {img.shape}")
    return buf.tobytes()


def depth_to_png16(depth: np.ndarray) -> bytes:
    """Depth in metres as a 16-bit PNG in millimetres (0 = no value, as RealSense/OpenCV tools expect)."""
    d = np.asarray(depth, np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0)
    return png_bytes(np.clip(mm, 0, 65535).astype(np.uint16))


def preview_png(scene, data: mujoco.MjData | None = None, camera: str = "left",
                max_width: int | None = None, renderer: SceneRenderer | None = None) -> bytes:
    """PNG of one camera's view of the scene (a fresh reset state when data is None)."""
    data = scene.make_data() if data is None else data
    if renderer is not None:
        return png_bytes(renderer.rgb(data, camera), max_width)
    with SceneRenderer.for_scene(scene) as own:
        return png_bytes(own.rgb(data, camera), max_width)

"""Object segmentation from one stereo pair: the pluggable backend Protocol and the geometric backend.

The geometric backend works from pixels only: OpenCV StereoSGBM (left-right consistency checked,
textureless pixels rejected) -> a world point cloud through the calibration (open3d) -> table plane
removal (open3d RANSAC, restricted to horizontal planes near the table height the calibration
defines) -> DBSCAN clusters (open3d) -> each cluster assigned to the task object whose expected
footprint (the spec's instance sizes at its placement) contains most of its points; clusters that
fit no object (robot arms, hands, clutter) are dropped.

A learned segmenter (open-vocabulary masks plus stereo, as the paper) replaces it by implementing
SegmentationBackend.segment with the same inputs and output.

Why textureless pixels are rejected: SGBM's smoothness term propagates disparities across uniform
regions (the plain table top, single-colour object faces); there the winning disparity is a guess,
and the guesses float centimetres above or below the true surface. Keeping only pixels with image
gradient inside the matching block, and only disparities the right-to-left match confirms, leaves
edges, shading changes and textured surfaces, all of which are correct to a fraction of a pixel.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from ..spec.kinds import KINDS
from ..spec.loader import LoadedTask
from ..world.camera import StereoCalibration
from .errors import PerceptionError


# --------------------------------------------------------------------------- inputs and outputs

@dataclass(frozen=True)
class StereoPair:
    """One rectifiable stereo frame: RGB uint8 (H, W, 3) images of the left and right cameras."""
    left: np.ndarray
    right: np.ndarray
    calibration: StereoCalibration
    frame: int = 0
    source: str = ""  # where the frame came from (a folder or file), for messages

    def where(self) -> str:
        return f"{self.source or 'stereo pair'} frame {self.frame}"


@dataclass(frozen=True)
class ObjectTarget:
    """What the spec says about one object the segmenter should find: its shape and where it stands.

    footprint_m: (length, width) of the object's footprint on the table along its body x and y;
    height_m: its height above the table; xy/yaw_deg: its placement (the body frame on the table).
    """
    name: str
    kind: str
    footprint_m: tuple[float, float]
    height_m: float
    xy: tuple[float, float]
    yaw_deg: float

    def local_xy(self, points: np.ndarray) -> np.ndarray:
        """World points -> (N, 2) coordinates in the object's footprint frame."""
        c, s = np.cos(np.radians(self.yaw_deg)), np.sin(np.radians(self.yaw_deg))
        d = points[:, :2] - np.asarray(self.xy)
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    def outside_distance(self, points: np.ndarray, height_above_table: np.ndarray) -> np.ndarray:
        """Per point, how far (m) it lies outside the object's expected box (0 inside)."""
        loc = np.abs(self.local_xy(points))
        half = np.asarray(self.footprint_m) / 2
        dxy = np.maximum(loc - half, 0.0)
        dz = np.maximum(height_above_table - self.height_m, 0.0)
        return np.sqrt((dxy ** 2).sum(axis=1) + dz ** 2)


def object_targets(task: LoadedTask, instances: dict[str, str] | None = None) -> list[ObjectTarget]:
    """The segmentation targets of a task: each object as its teaching instance (or the named one)
    at its teaching placement. These are task facts the YAML states, not the answer of perception."""
    out = []
    for obj in task.spec.objects:
        category = (instances or {}).get(obj.name) or obj.teaching_instance or obj.instances[0].category
        inst = next((i for i in obj.instances if i.category == category), None)
        if inst is None:
            raise PerceptionError(f"{task.path}: object {obj.name!r} has no instance {category!r}")
        size = np.asarray(inst.size_cm, float) / 100.0
        labels = KINDS[obj.kind].size_labels
        if labels == ("length", "width", "height"):
            foot, height = (size[0], size[1]), size[2]
        elif labels == ("height", "diameter"):
            foot, height = (size[1], size[1]), size[0]
        elif labels == ("length", "diameter"):  # lying along its body x
            foot, height = (size[0], size[1]), size[1]
        else:
            raise PerceptionError(f"{task.path}: object {obj.name!r}: kind {obj.kind!r} has a size layout "
                                  f"{labels} the geometric segmenter does not know")
        pose = task.spec.placement.objects[obj.name].teach
        out.append(ObjectTarget(obj.name, obj.kind, (float(foot[0]), float(foot[1])), float(height),
                                (float(pose.xy[0]), float(pose.xy[1])), float(pose.yaw_deg)))
    return out


@dataclass
class Segmentation:
    """A backend's answer: world points (N, 3) and colours (N, 3, RGB in [0, 1]) per object, the scene
    cloud without the table, the table plane (a, b, c, d with a x + b y + c z + d = 0, normal up)
    and diagnostics worth logging (counts, how the plane was found)."""
    objects: dict[str, np.ndarray]
    colors: dict[str, np.ndarray]
    scene: np.ndarray
    scene_colors: np.ndarray
    table_plane: np.ndarray
    diagnostics: dict = field(default_factory=dict)


@runtime_checkable
class SegmentationBackend(Protocol):
    """Turns one stereo pair into per-object world point clouds of the task's objects."""
    name: str

    def segment(self, pair: StereoPair, targets: list[ObjectTarget]) -> Segmentation:
        ...


# --------------------------------------------------------------------------- stereo

@dataclass(frozen=True)
class StereoParams:
    """SGBM for the 640x480, 6 cm baseline, f ~ 433 px rig: working depths 0.5-1.5 m give disparities
    of 17-52 px, so 64 disparities from 0 cover them with margin."""
    num_disparities: int = 64
    min_disparity: int = 0
    block_size: int = 5
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    lr_max_diff_px: float = 1.0      # left-right consistency
    texture_min: float = 4.0         # mean |d/dx| gray level inside the block; below: textureless
    max_depth_m: float = 2.5


def _sgbm(p: StereoParams) -> cv2.StereoSGBM:
    b = p.block_size
    return cv2.StereoSGBM_create(minDisparity=p.min_disparity, numDisparities=p.num_disparities, blockSize=b,
                                 P1=8 * 3 * b * b, P2=32 * 3 * b * b, disp12MaxDiff=-1,
                                 uniquenessRatio=p.uniqueness_ratio, speckleWindowSize=p.speckle_window,
                                 speckleRange=p.speckle_range, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)


@dataclass(frozen=True)
class Rectification:
    """How to turn the left/right images into a rectified pair, and rectified pixels into left-camera
    points. identity: the rig is already rectified (the synthetic one), so no resampling happens."""
    identity: bool
    Q: np.ndarray
    R1: np.ndarray  # rotation from left camera to rectified left camera
    maps: tuple | None


def rectification(calib: StereoCalibration) -> Rectification:
    size = (calib.width, calib.height)
    ideal = (np.allclose(calib.R_right_left, np.eye(3), atol=1e-9) and np.allclose(calib.dist_left, 0)
             and np.allclose(calib.dist_right, 0) and np.allclose(calib.K_left, calib.K_right)
             and abs(calib.t_right_left[1]) < 1e-9 and abs(calib.t_right_left[2]) < 1e-9
             and calib.t_right_left[0] < 0)
    if ideal:
        K = calib.K_left
        f, cx, cy, B = K[0, 0], K[0, 2], K[1, 2], -float(calib.t_right_left[0])
        Q = np.array([[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, 1 / B, 0]], float)
        return Rectification(True, Q, np.eye(3), None)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(calib.K_left, calib.dist_left, calib.K_right, calib.dist_right,
                                                size, calib.R_right_left, calib.t_right_left,
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    m1 = cv2.initUndistortRectifyMap(calib.K_left, calib.dist_left, R1, P1, size, cv2.CV_32FC1)
    m2 = cv2.initUndistortRectifyMap(calib.K_right, calib.dist_right, R2, P2, size, cv2.CV_32FC1)
    return Rectification(False, Q, R1, (m1, m2))


def disparity_map(left: np.ndarray, right: np.ndarray, params: StereoParams = StereoParams()) -> np.ndarray:
    """Left-image disparity (px, float32) of a rectified RGB pair; 0 where no trustworthy match:
    outside the matcher's range, failing the left-right check, or in a textureless block."""
    lb = np.ascontiguousarray(left[..., ::-1])
    rb = np.ascontiguousarray(right[..., ::-1])
    sgbm = _sgbm(params)
    dl = sgbm.compute(lb, rb).astype(np.float32) / 16.0
    # the right image's disparity: match the mirrored pair (right as the reference)
    dr = sgbm.compute(np.ascontiguousarray(rb[:, ::-1]), np.ascontiguousarray(lb[:, ::-1])).astype(np.float32)
    dr = dr[:, ::-1] / 16.0
    h, w = dl.shape
    xr = np.arange(w)[None, :] - np.rint(dl).astype(int)
    ok = (dl > params.min_disparity) & (xr >= 0)
    dr_at = dr[np.arange(h)[:, None], np.clip(xr, 0, w - 1)]
    ok &= np.abs(dr_at - dl) <= params.lr_max_diff_px
    if params.texture_min > 0:
        gray = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY).astype(np.float32)
        gx = np.abs(cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)) / 4.0  # per-pixel gray-level step
        ok &= cv2.boxFilter(gx, -1, (params.block_size, params.block_size)) >= params.texture_min
    return np.where(ok, dl, 0.0).astype(np.float32)


def stereo_cloud(pair: StereoPair, params: StereoParams = StereoParams()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points (N, 3), their RGB colours (N, 3) in [0, 1] and left-image pixels (N, 2) of every
    trustworthy stereo match of a pair."""
    calib = pair.calibration
    for side, img in (("left", pair.left), ("right", pair.right)):
        if img.shape != (calib.height, calib.width, 3) or img.dtype != np.uint8:
            raise PerceptionError(f"{pair.where()}: the {side} image is {img.dtype} {img.shape}; expected uint8 "
                                  f"({calib.height}, {calib.width}, 3) as the calibration says")
    rect = rectification(calib)
    left, right = pair.left, pair.right
    if not rect.identity:
        (m1x, m1y), (m2x, m2y) = rect.maps
        left = cv2.remap(left, m1x, m1y, cv2.INTER_LINEAR)
        right = cv2.remap(right, m2x, m2y, cv2.INTER_LINEAR)
    disp = disparity_map(left, right, params)
    xyz = cv2.reprojectImageTo3D(disp, rect.Q)
    valid = (disp > 0) & np.isfinite(xyz).all(axis=2) & (xyz[..., 2] > 0) & (xyz[..., 2] < params.max_depth_m)
    v, u = np.nonzero(valid)
    p_rect = xyz[v, u].astype(float)
    p_cam = p_rect @ rect.R1  # rectified -> left camera (R1 maps camera to rectified)
    T = calib.T_world_camera
    p_world = p_cam @ T[:3, :3].T + T[:3, 3]
    colors = left[v, u].astype(float) / 255.0
    return p_world, colors, np.column_stack([u, v]).astype(float)


# --------------------------------------------------------------------------- geometric backend

@dataclass(frozen=True)
class GeometricParams:
    stereo: StereoParams = StereoParams()
    voxel_m: float = 0.004
    plane_search_m: float = 0.04       # RANSAC only among points this close to the calibrated table height
    plane_distance_m: float = 0.006    # RANSAC inlier distance
    plane_max_tilt_deg: float = 5.0
    min_plane_fraction: float = 0.03   # RANSAC inliers needed, as a fraction of the image's pixels
    min_points: int = 200
    min_height_m: float = 0.007        # points at most this high above the plane are table
    max_height_m: float = 0.6
    search_margin_m: float = 0.05      # how far outside its expected footprint an object's points may lie
    dbscan_eps_m: float = 0.012
    dbscan_min_points: int = 6
    min_cluster_points: int = 10
    min_inside_fraction: float = 0.5   # of a cluster's points within an object's search region
    outlier_neighbors: int = 12
    outlier_std: float = 2.5
    ransac_iterations: int = 1000
    seed: int = 0


class GeometricSegmenter:
    """Stereo depth -> cloud -> table-plane removal -> DBSCAN -> assignment by the spec's sizes and
    placements. Deterministic for a given pair (open3d's RANSAC is seeded)."""
    name = "geometric"

    def __init__(self, params: GeometricParams = GeometricParams()):
        self.params = params

    # -- steps, each usable on its own
    def table_plane(self, points: np.ndarray, n_pixels: int) -> tuple[np.ndarray, str, int]:
        """(plane, how, inliers): open3d RANSAC among the points near the table height the calibration
        defines (the world's z = 0), refined by least squares over its inliers; accepted when it is
        horizontal within plane_max_tilt_deg and its inliers cover min_plane_fraction of the image.
        A textureless table gives too few trustworthy points for that, and then the calibration's own
        plane z = 0 is used ('calibration')."""
        import open3d as o3d

        p = self.params
        need = max(p.min_points, int(p.min_plane_fraction * n_pixels))
        near = points[np.abs(points[:, 2]) < p.plane_search_m]
        if len(near) >= need:
            o3d.utility.random.seed(p.seed)
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(near))
            _, inliers = pcd.segment_plane(p.plane_distance_m, 3, p.ransac_iterations)
            inl = near[np.asarray(inliers, int)]
            centre = inl.mean(axis=0)
            normal = np.linalg.svd(inl - centre, full_matrices=False)[2][2]
            if normal[2] < 0:
                normal = -normal
            plane = np.append(normal, -normal @ centre)
            tilt = np.degrees(np.arccos(min(1.0, normal[2])))
            if tilt <= p.plane_max_tilt_deg and len(inl) >= need:
                return plane, "ransac", len(inl)
        return np.array([0.0, 0.0, 1.0, 0.0]), "calibration", 0

    def segment(self, pair: StereoPair, targets: list[ObjectTarget],
                cloud: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> Segmentation:
        """cloud: the pair's stereo_cloud(pair, self.params.stereo), where the caller has it already."""
        import open3d as o3d

        p = self.params
        if not targets:
            raise PerceptionError(f"{pair.where()}: no objects to look for")
        points, colors, _ = cloud if cloud is not None else stereo_cloud(pair, p.stereo)
        if len(points) < p.min_points:
            raise PerceptionError(f"{pair.where()}: stereo matching found only {len(points)} trustworthy "
                                  f"points; is the pair rectified and the calibration right?")
        plane, how, n_inliers = self.table_plane(points, pair.calibration.width * pair.calibration.height)
        height = points @ plane[:3] + plane[3]
        keep = (height > p.min_height_m) & (height < p.max_height_m)
        points, colors, height = points[keep], colors[keep], height[keep]

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd.colors = o3d.utility.Vector3dVector(colors)
        pcd = pcd.voxel_down_sample(p.voxel_m)
        if len(pcd.points) > p.outlier_neighbors:
            pcd, _ = pcd.remove_statistical_outlier(p.outlier_neighbors, p.outlier_std)
        scene = np.asarray(pcd.points).copy()
        scene_colors = np.asarray(pcd.colors).copy()
        scene_height = scene @ plane[:3] + plane[3]

        # only where some object may be: its expected footprint grown by the search margin
        dist = np.stack([t.outside_distance(scene, scene_height) for t in targets], axis=1)
        near_any = dist.min(axis=1) <= p.search_margin_m
        cand, cand_colors, cand_dist = scene[near_any], scene_colors[near_any], dist[near_any]
        diagnostics = {"stereo_points": int(keep.size), "plane": how, "plane_inliers": int(n_inliers),
                       "table_plane": [round(float(v), 6) for v in plane], "scene_points": int(len(scene)),
                       "candidate_points": int(len(cand))}
        labels = np.full(len(cand), -1)
        if len(cand):
            cpcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cand))
            labels = np.asarray(cpcd.cluster_dbscan(p.dbscan_eps_m, p.dbscan_min_points, print_progress=False))
        objects: dict[str, list[np.ndarray]] = {t.name: [] for t in targets}
        obj_colors: dict[str, list[np.ndarray]] = {t.name: [] for t in targets}
        dropped = 0
        for lab in sorted(set(labels.tolist()) - {-1}):
            idx = np.nonzero(labels == lab)[0]
            if len(idx) < p.min_cluster_points:
                dropped += len(idx)
                continue
            inside = cand_dist[idx] <= p.search_margin_m  # (n, objects)
            frac = inside.mean(axis=0)
            best = int(np.argmax(frac))
            if frac[best] < p.min_inside_fraction:
                dropped += len(idx)  # mostly outside every object: an arm, a hand, clutter
                continue
            # a cluster spanning several objects' regions (objects touching): split by nearest region
            own = np.argmin(cand_dist[idx], axis=1)
            within = cand_dist[idx, own] <= p.search_margin_m
            for k, t in enumerate(targets):
                sel = idx[within & (own == k)]
                if len(sel):
                    objects[t.name].append(cand[sel])
                    obj_colors[t.name].append(cand_colors[sel])
            dropped += int((~within).sum())
        diagnostics["dropped_points"] = int(dropped)
        diagnostics["clusters"] = int(len(set(labels.tolist()) - {-1}))
        out, out_c = {}, {}
        for t in targets:
            if not objects[t.name]:
                raise PerceptionError(
                    f"{pair.where()}: no points of object {t.name!r} ({t.kind}, footprint "
                    f"{t.footprint_m[0] * 100:.1f} x {t.footprint_m[1] * 100:.1f} cm, height {t.height_m * 100:.1f} cm) "
                    f"within {p.search_margin_m * 100:.0f} cm of its placement xy={list(t.xy)}; is it in view "
                    f"and where the task file places it?")
            out[t.name] = np.concatenate(objects[t.name])
            out_c[t.name] = np.concatenate(obj_colors[t.name])
            diagnostics[f"points_{t.name}"] = int(len(out[t.name]))
        return Segmentation(out, out_c, scene, scene_colors, plane, diagnostics)


SEGMENTERS: dict[str, type] = {"geometric": GeometricSegmenter}


def register_segmenter(name: str, factory: type) -> None:
    """Make a segmentation backend available by name (e.g. a learned segmenter)."""
    SEGMENTERS[name] = factory


def make_segmenter(backend: str | SegmentationBackend = "geometric") -> SegmentationBackend:
    """A segmentation backend by name, or the given object if it already implements SegmentationBackend."""
    if isinstance(backend, str):
        if backend not in SEGMENTERS:
            raise PerceptionError(f"unknown segmentation backend {backend!r}; expected one of {sorted(SEGMENTERS)}")
        return SEGMENTERS[backend]()
    if not isinstance(backend, SegmentationBackend):
        raise PerceptionError(f"{backend!r} is not a segmentation backend (needs .name and .segment(pair, targets))")
    return backend

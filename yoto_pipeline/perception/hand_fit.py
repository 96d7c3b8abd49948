"""Fit the glove's articulated marker model to the markers stereo could lift in one frame.

A hand hides some of its own markers most of the time (seen from the camera, the ring tip is often
behind the index or the middle finger, the pinky behind the palm). The glove's marker layout is a
known function of the hand's pose (rotation, position) and its articulation (demo.glove.HandShape:
reach, spread, finger angle), so three or more lifted markers determine the whole hand: a robust
least-squares fit over the 9 parameters recovers the hidden markers, the centre (the layout's
origin is the mean of the fingertips) and the orientation, the way a mocap system fits its marker
model. The articulation is bounded to what a hand can do and pulled weakly toward the previous
frame's, which keeps a three-marker fit well posed. With the previous frame's fit as a prior, fewer
suffice: lifted markers and rays of markers one view shows alone (the left view's, or the right
view's where the left one is blocked), three equations per lifted marker and two per ray making
min_equations; or two lifted markers alone, the prior carried onto them (carry_fit: the roll about
the line through them, which they cannot show, held), or one, the prior translated onto it.
"""
from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..demo import glove
from ..small_linalg import clip as _clip, solve as _small_solve

# Articulation bounds: (reach m, spread m, finger angle rad); the renderer's shapes lie inside.
SHAPE_LO = np.array([0.015, 0.028, np.radians(35.0)])
SHAPE_HI = np.array([0.095, 0.07, np.radians(65.0)])
SHAPE_SCALE = np.array([0.01, 0.01, np.radians(8.0)])   # prior stiffness: one unit of residual per this much change


@dataclass(frozen=True)
class HandFitConfig:
    min_markers: int = 3
    min_equations: int = 7           # ... with 3 equations per lifted marker and 2 per ray, at least this many
                                     # (6 for the pose, one to spare: the articulation rests on the prior)
    min_lifted_with_rays: int = 2    # with the previous frame's fit as prior, this many lifted markers and
                                     # rays of left-view-only markers making min_markers in all suffice
    loss_scale_m: float = 0.003      # soft-L1 knee: residuals beyond it count linearly
    prior_weight_m: float = 0.002    # articulation prior, in metres of residual per SHAPE_SCALE
    max_rms_m: float = 0.006         # a fit whose inlier residual is worse is rejected
    outlier_m: float = 0.012         # a marker this far from the fitted model is dropped and the fit redone
    max_iterations: int = 25
    step_tol_m: float = 1e-6         # converged once a step moves the hand less than this
    step_tol_rad: float = 1e-5       # and turns it less than this
    depth_weight: float = 1.0        # a lifted marker's error along its viewing ray counts this much (with
                                     # the camera centre given): stereo depth is the least precise axis
    max_outliers: int = 2            # wrong stereo matches dropped at most, keeping >= min_markers
    # With the markers' detection quality given (the detector's confidence: 1 for a whole round blob,
    # lower as an occluder cuts it), a lifted marker's error counts quality / full_quality (at most
    # 1, at least min_quality_weight). A cut blob's centroid differs between the two views, so stereo
    # lifts it off by 12-30 mm (pour_water: the fingertips curled round the mug's handle, quality
    # 0.2-0.3) while the whole wrist blob beside them is within a millimetre; unweighted, the fit
    # follows the three cut tips and then drops the wrist as the outlier. Weighing down every marker
    # below quality 0.8 loses open_box's dip into the gap (the hands' wobble there fills the pause).
    full_quality: float = 0.4
    min_quality_weight: float = 0.25


@dataclass(frozen=True)
class HandFit:
    rotation: np.ndarray     # (3, 3) hand (TCP-equivalent) frame in world
    position: np.ndarray     # (3,) its origin: the mean of the fingertips
    shape: np.ndarray        # (3,) reach, spread, finger angle (rad)
    markers: np.ndarray      # (6, 3) the model's markers in world, glove.MARKERS order
    used: np.ndarray         # (6,) markers the fit rests on
    rms_m: float

    @property
    def params(self) -> np.ndarray:
        return np.concatenate([_rotvec(self.rotation), self.position, self.shape])


# the layout's constants as Python floats (scalar arithmetic in layout and its derivatives)
_D = [float(glove.TIP_DEPTH[f]) for f in glove.FINGERS]
_WRIST_Z = (_D[1] + _D[3]) / 2 - glove.WRIST_TO_TIPS_M
_SB = math.sin(math.radians(glove.THUMB_PINKY_ANGLE_DEG))


def layout(shape: np.ndarray, hand: str) -> np.ndarray:
    """glove.marker_layout with the angle in radians, without building a HandShape (the fit calls
    it hundreds of times a frame, so it is scalar arithmetic and one array; tests check the two agree)."""
    reach, spread, alpha = float(shape[0]), float(shape[1]), float(shape[2])
    ca, sa = math.cos(alpha), math.sin(alpha)
    sign = 1.0 if hand == "R" else -1.0
    far = sign * reach * (1 + 2 * ca) / 2
    near = -sign * reach * ca
    return np.array([[0.0, near, _WRIST_Z],
                     [-spread * _SB, far, _D[0]],
                     [-spread * sa, near, _D[1]],
                     [0.0, -sign * reach, _D[2]],
                     [spread * sa, near, _D[3]],
                     [spread * _SB, far, _D[4]]])


def _rotvec(R: np.ndarray) -> np.ndarray:
    """The rotation vector of a rotation matrix (SO(3)'s log; pinocchio's exp3, log3 and Jexp3 cost a
    tenth of scipy's per-call Rotation, which the fit calls thousands of times per demo)."""
    return pin.log3(np.asarray(R, float))


def _model(params: np.ndarray, hand: str) -> np.ndarray:
    return layout(params[6:9], hand) @ pin.exp3(params[:3]).T + params[3:6]


def _layout_derivatives(shape: np.ndarray, hand: str) -> np.ndarray:
    """(3, 6, 3): layout(shape, hand)'s derivatives by reach, spread and finger angle."""
    reach, spread, alpha = float(shape[0]), float(shape[1]), float(shape[2])
    ca, sa = math.cos(alpha), math.sin(alpha)
    sign = 1.0 if hand == "R" else -1.0
    far_r, near_r = sign * (1 + 2 * ca) / 2, -sign * ca
    far_a, near_a = -sign * reach * sa, sign * reach * sa
    return np.array([[[0.0, near_r, 0.0], [0.0, far_r, 0.0], [0.0, near_r, 0.0],
                      [0.0, -sign, 0.0], [0.0, near_r, 0.0], [0.0, far_r, 0.0]],
                     [[0.0, 0.0, 0.0], [-_SB, 0.0, 0.0], [-sa, 0.0, 0.0],
                      [0.0, 0.0, 0.0], [sa, 0.0, 0.0], [_SB, 0.0, 0.0]],
                     [[0.0, near_a, 0.0], [0.0, far_a, 0.0], [-spread * ca, near_a, 0.0],
                      [0.0, 0.0, 0.0], [spread * ca, near_a, 0.0], [0.0, far_a, 0.0]]])


_EYE3 = np.eye(3)


def _jacobian(params: np.ndarray, hand: str, R: np.ndarray | None = None, L: np.ndarray | None = None) -> np.ndarray:
    """(18, 9): the derivatives of the model markers' coordinates (M.reshape(-1) of _model) by the 9
    parameters. R, L: exp3(params[:3]) and layout(params[6:9], hand), where the caller has them."""
    R = pin.exp3(params[:3]) if R is None else R
    RL = (layout(params[6:9], hand) if L is None else L) @ R.T          # (6, 3) the markers less t
    RJ = R @ pin.Jexp3(params[:3])              # SO(3)'s right Jacobian: exp(w + d) ~ exp(w) exp(J_r d)
    J = np.empty((6, 3, 9))
    # d(R L)/dw = -R [L]x J_r(w) = -[R L]x (R J_r(w)); -[m]x c = c x m for each column c of R J_r
    J[:, 0, :3] = RL[:, 2:3] * RJ[1] - RL[:, 1:2] * RJ[2]
    J[:, 1, :3] = RL[:, 0:1] * RJ[2] - RL[:, 2:3] * RJ[0]
    J[:, 2, :3] = RL[:, 1:2] * RJ[0] - RL[:, 0:1] * RJ[1]
    J[:, :, 3:6] = _EYE3
    J[:, :, 6:9] = (_layout_derivatives(params[6:9], hand) @ R.T).transpose(1, 2, 0)
    return J.reshape(18, 9)


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cd - cs @ R.T


def _initial_guesses(points: np.ndarray, used: np.ndarray, hand: str, prior: np.ndarray | None) -> Iterator[np.ndarray]:
    """The prior (where given), then the open and the closed glove placed on the markers by Kabsch;
    lazily, since the fit mostly stops after the prior."""
    if prior is not None:
        yield prior
    for shape in (glove.OPEN, glove.CLOSED_EMPTY):
        s = np.array([shape.reach, shape.spread, np.radians(shape.alpha_deg)])
        R, t = _kabsch(layout(s, hand)[used], points[used])
        yield np.concatenate([_rotvec(R), t, s])


@dataclass(frozen=True)
class Rays:
    """Markers seen in one camera's image but not lifted: their normalized, undistorted camera
    coordinates (u, v) = (x/z, y/z), (6, 2) NaN where not seen, and the world -> camera transform
    of that camera (the left one, or the right one for markers only the right view shows). Each
    adds two equations (x - u z, y - v z: lateral metres at the marker's depth)."""
    uv: np.ndarray
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray


@dataclass(frozen=True)
class _RayTable:
    """Every ray of one or more Rays, flattened: marker index, (u, v) and its camera."""
    marker: np.ndarray       # (k,)
    uv: np.ndarray           # (k, 2)
    R: np.ndarray            # (k, 3, 3)
    t: np.ndarray            # (k, 3)

    @classmethod
    def of(cls, rays: "Rays | Sequence[Rays] | None") -> "_RayTable":
        items = [] if rays is None else ([rays] if isinstance(rays, Rays) else list(rays))
        m, uv, R, t = [], [], [], []
        for r in items:
            ok = np.flatnonzero(np.isfinite(np.asarray(r.uv, float)).all(axis=1))
            m.append(ok)
            uv.append(np.asarray(r.uv, float)[ok])
            R.append(np.broadcast_to(np.asarray(r.R_cam_world, float), (len(ok), 3, 3)))
            t.append(np.broadcast_to(np.asarray(r.t_cam_world, float), (len(ok), 3)))
        if not m:
            return cls(np.zeros(0, int), np.zeros((0, 2)), np.zeros((0, 3, 3)), np.zeros((0, 3)))
        return cls(np.concatenate(m).astype(int), np.concatenate(uv), np.concatenate(R), np.concatenate(t))

    def __len__(self) -> int:
        return len(self.marker)


def _residual_map(pts: np.ndarray, used: np.ndarray, rays: "_RayTable | None", ray_used: np.ndarray,
                  depth: tuple[np.ndarray, float] | None, weight: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with the residuals r = A @ M.reshape(-1) + b, linear in the model markers M: the lifted
    markers' 3D differences (their component along the viewing ray scaled by the depth weight, where
    depth = ((6, 3) unit viewing directions, weight) is given; each scaled by the marker's weight,
    (6,), where given), then the ray equations of the seen-only ones (x - u z, y - v z in the camera
    of the ray)."""
    idx = np.flatnonzero(used)
    k3 = 3 * len(idx)
    n_rays = 0 if rays is None else int(ray_used.sum())
    A = np.zeros((k3 + 2 * n_rays, 18))
    b = np.zeros(k3 + 2 * n_rays)
    for row, i in enumerate(idx):
        P = np.eye(3)
        if depth is not None:
            u = depth[0][i]
            P = P - (1.0 - depth[1]) * np.outer(u, u)
        if weight is not None:
            P = P * weight[i]
        A[3 * row:3 * row + 3, 3 * i:3 * i + 3] = P
        b[3 * row:3 * row + 3] = -P @ pts[i]
    if n_rays:
        for row, j in enumerate(np.flatnonzero(ray_used)):
            C = np.array([[1.0, 0.0, -rays.uv[j, 0]], [0.0, 1.0, -rays.uv[j, 1]]])
            m = int(rays.marker[j])
            A[k3 + 2 * row:k3 + 2 * row + 2, 3 * m:3 * m + 3] = C @ rays.R[j]
            b[k3 + 2 * row:k3 + 2 * row + 2] = C @ rays.t[j]
    return A, b


def _solve(pts: np.ndarray, used: np.ndarray, hand: str, x0: np.ndarray, ref_shape: np.ndarray,
           cfg: HandFitConfig, rays: _RayTable | None = None, ray_used: np.ndarray | None = None,
           depth: tuple[np.ndarray, float] | None = None, weight: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt with Huber weights (IRLS) and the articulation projected into its bounds;
    returns (parameters, robust cost). A few dozen 9x9 solves on the model's analytic Jacobian (the
    residuals are linear in the model markers: _residual_map): far cheaper than a generic solver."""
    x = x0.copy()
    ray_used = np.zeros(0 if rays is None else len(rays), bool) if ray_used is None else ray_used
    A, b = _residual_map(pts, used, rays, ray_used, depth, weight)
    n_3d = int(used.sum())
    groups = np.concatenate([np.repeat(np.arange(n_3d), 3),
                             n_3d + np.repeat(np.arange(int(ray_used.sum())), 2)])
    n_groups = n_3d + int(ray_used.sum())
    prior_w = cfg.prior_weight_m / SHAPE_SCALE
    prior_w2 = np.diag(prior_w ** 2)
    k = cfg.loss_scale_m
    lam = 1e-3

    def per_group(r: np.ndarray) -> np.ndarray:
        return np.sqrt(np.bincount(groups, weights=r ** 2, minlength=n_groups))

    def cost_of(p: np.ndarray) -> tuple[float, tuple]:
        # the rotation, layout and per-marker norms come back with the cost: the next iteration's
        # Jacobian and Huber weights at an accepted step are of the same parameters
        R, L = pin.exp3(p[:3]), layout(p[6:9], hand)
        r = A @ (L @ R.T + p[3:6]).reshape(-1) + b
        g = per_group(r)
        huber = np.where(g <= k, 0.5 * g ** 2, k * (g - 0.5 * k))
        pr = prior_w * (p[6:9] - ref_shape)
        return float(huber.sum() + 0.5 * pr @ pr), (r, g, R, L)

    prior_w_sq = prior_w ** 2
    cost, (r, g_norms, R, L) = cost_of(x)
    for _ in range(cfg.max_iterations):
        J = A @ _jacobian(x, hand, R, L)                            # (k, 9)
        w = np.minimum(1.0, k / np.maximum(g_norms, 1e-12))[groups]
        H = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        H[6:, 6:] += prior_w2
        g[6:] += prior_w_sq * (x[6:9] - ref_shape)
        damping = np.diag(np.diag(H) + 1e-12)
        improved = False
        for _ in range(6):
            dx = -_small_solve(H + lam * damping, g)
            cand = x + dx
            cand[6:9] = _clip(cand[6:9], SHAPE_LO, SHAPE_HI)
            c_cost, parts = cost_of(cand)
            if c_cost < cost:
                x, cost, (r, g_norms, R, L), lam, improved = cand, c_cost, parts, max(lam / 5, 1e-9), True
                break
            lam *= 10
        if not improved or np.abs(dx[3:6]).max() < cfg.step_tol_m and np.abs(dx[:3]).max() < cfg.step_tol_rad:
            break
    return x, cost


def carry_fit(prior: HandFit | None, points: np.ndarray, used: np.ndarray, hand: str,
              config: HandFitConfig) -> HandFit | None:
    """The previous frame's fit carried onto one or two lifted markers (one only where
    min_lifted_with_rays allows it). One: translated onto it, its orientation and articulation held. Two: its articulation kept, its
    rotation turned by the smallest rotation that takes the line between the two markers in the prior
    onto the measured one (the roll about that line, which two markers cannot show, is the prior's),
    placed on the two markers. None without a prior, for another number of markers, or when the
    measured distance between the two differs from the prior's by more than outlier_m (one of them
    is a wrong match, or the hand is another shape now)."""
    if prior is None or int(used.sum()) not in (1, 2) or int(used.sum()) < config.min_lifted_with_rays:
        return None
    if int(used.sum()) == 1:
        # one marker: the prior's pose translated onto it (its orientation held, the marker the anchor)
        i = int(np.flatnonzero(used)[0])
        local = layout(prior.shape, hand)
        t = points[i] - local[i] @ prior.rotation.T
        return HandFit(prior.rotation.copy(), t, prior.shape.copy(), local @ prior.rotation.T + t, used.copy(), 0.0)
    i, j = np.flatnonzero(used)
    v0 = prior.markers[j] - prior.markers[i]
    v1 = points[j] - points[i]
    n0, n1 = float(np.linalg.norm(v0)), float(np.linalg.norm(v1))
    if n0 < 1e-3 or n1 < 1e-3 or abs(n1 - n0) > config.outlier_m:
        return None
    a, b = v0 / n0, v1 / n1
    axis = np.cross(a, b)
    sin, cos = float(np.linalg.norm(axis)), float(a @ b)
    if sin < 1e-9:
        turn = np.eye(3) if cos > 0 else Rotation.from_rotvec(np.pi * _perpendicular(a)).as_matrix()
    else:
        turn = Rotation.from_rotvec(axis / sin * np.arctan2(sin, cos)).as_matrix()
    R = turn @ prior.rotation
    local = layout(prior.shape, hand)
    t = points[[i, j]].mean(axis=0) - (local[[i, j]] @ R.T).mean(axis=0)
    model = local @ R.T + t
    rms = float(np.sqrt(np.mean(np.sum((model[[i, j]] - points[[i, j]]) ** 2, axis=1))))
    return HandFit(R, t, prior.shape.copy(), model, used.copy(), rms)


def _perpendicular(v: np.ndarray) -> np.ndarray:
    u = np.cross(v, [1.0, 0.0, 0.0] if abs(v[0]) < 0.9 else [0.0, 1.0, 0.0])
    return u / np.linalg.norm(u)


def _marker_errors(model: np.ndarray, pts: np.ndarray, used: np.ndarray, weight: np.ndarray | None) -> np.ndarray:
    """(6,) each lifted marker's distance from the model, scaled by its weight where given (the
    outlier and fit-quality tests judge a cut marker by what the fit asked of it)."""
    err = np.linalg.norm(model - np.where(used[:, None], pts, 0.0), axis=1)
    return err if weight is None else err * weight


def _ray_errors(model: np.ndarray, rays: _RayTable, ray_used: np.ndarray) -> np.ndarray:
    """(k,) lateral error (m) of every ray of the table (0 for the rays not used)."""
    out = np.zeros(len(rays))
    if ray_used.any():
        Xc = np.einsum("kij,kj->ki", rays.R[ray_used], model[rays.marker[ray_used]]) + rays.t[ray_used]
        out[ray_used] = np.linalg.norm(Xc[:, :2] - rays.uv[ray_used] * Xc[:, 2:3], axis=1)
    return out


def quality_weights(quality: np.ndarray, cfg: HandFitConfig) -> np.ndarray:
    """(6,) how much each lifted marker's error counts, from its detection quality: quality /
    full_quality, at most 1, at least min_quality_weight (a marker of unknown quality counts fully)."""
    q = np.nan_to_num(np.asarray(quality, float), nan=cfg.full_quality)
    return np.clip(q / cfg.full_quality, cfg.min_quality_weight, 1.0)


def fit_hand(points: np.ndarray, hand: str, prior: HandFit | None = None,
             config: HandFitConfig | None = None, rays: Rays | Sequence[Rays] | None = None,
             camera_centre: np.ndarray | None = None, quality: np.ndarray | None = None) -> HandFit | None:
    """Fit the glove model to (6, 3) world markers (NaN where not lifted) and, optionally, the rays
    of markers seen in one view only (the left view's, the right view's: one Rays per camera);
    None when fewer than min_markers are lifted or no fit explains them. With a prior (the previous
    frame's fit) the fit starts there and only falls back to generic starts when that fit is poor;
    it may then rest on min_lifted_with_rays lifted markers and the rays of others (min_markers in
    all); with a prior, one or two lifted markers and no ray, the prior is carried onto them
    (carry_fit). camera_centre: the (left) camera's centre in the world, for the depth weighting of
    the lifted markers (depth_weight). quality: (6,) the markers' detection quality in [0, 1], which
    weighs each lifted marker's error (full_quality, min_quality_weight)."""
    cfg = config or HandFitConfig()
    pts = np.asarray(points, float)
    used = np.isfinite(pts).all(axis=1)
    table = _RayTable.of(rays)
    ray_used = ~used[table.marker] if len(table) else np.zeros(0, bool)
    prior_params = prior.params if prior is not None else None
    depth = None
    if camera_centre is not None and cfg.depth_weight != 1.0:
        # stereo places a marker far less precisely along its viewing ray than across it (a partly
        # hidden marker's centroid shifted by a few tenths of a pixel moves it centimetres in depth)
        u = np.where(used[:, None], pts, 0.0) - np.asarray(camera_centre, float)
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        depth = (u, float(cfg.depth_weight))
    weight = quality_weights(quality, cfg) if quality is not None and cfg.full_quality > 0 else None

    def enough() -> bool:
        if used.sum() >= cfg.min_markers:
            return True
        # fewer lifted markers leave the hand free to turn about them: rays of other markers fix it,
        # the previous fit's articulation the fingers (no prior: no such fit)
        return (prior is not None and used.sum() >= cfg.min_lifted_with_rays
                and 3 * int(used.sum()) + 2 * int(ray_used.sum()) >= cfg.min_equations)

    drops = 0
    while True:   # further passes without the marker the last one calls an outlier
        if not enough():
            return carry_fit(prior, pts, used, hand, cfg)
        best = None
        for x0 in _initial_guesses(pts, used, hand, prior_params):
            x0 = x0.copy()
            x0[6:9] = np.clip(x0[6:9], SHAPE_LO, SHAPE_HI)
            ref_shape = prior.shape if prior is not None else x0[6:9]
            x, cost = _solve(pts, used, hand, x0, ref_shape, cfg, table, ray_used, depth, weight)
            if best is None or cost < best[1]:
                best = (x, cost)
            err = _marker_errors(_model(best[0], hand), pts, used, weight)
            if prior_params is not None and np.sqrt(np.mean(err[used] ** 2)) <= cfg.max_rms_m:
                break   # the previous frame's fit was a good start: no need for the generic ones
        model = _model(best[0], hand)
        err = _marker_errors(model, pts, used, weight)
        ray_err = _ray_errors(model, table, ray_used)
        if drops < cfg.max_outliers and (ray_used & (ray_err > cfg.outlier_m)).any():
            ray_used = ray_used & ~(ray_err == ray_err[ray_used].max())
            drops += 1
            continue
        rms = float(np.sqrt(np.mean(err[used] ** 2)))
        # a marker far off the fit, or a fit too poor overall (a wrong match the articulation partly
        # absorbed): the worst marker is dropped and the fit redone, while enough remain
        if (drops < cfg.max_outliers and ((used & (err > cfg.outlier_m)).any() or rms > cfg.max_rms_m)
                and used.sum() - 1 >= max(cfg.min_lifted_with_rays, 1)
                and (used.sum() - 1 >= cfg.min_markers or prior is not None)):
            used = used & ~(err == err[used].max())
            drops += 1
            continue
        break
    rms = float(np.sqrt(np.mean(err[used] ** 2)))
    if rms > cfg.max_rms_m or (ray_used & (ray_err > cfg.outlier_m)).any():
        return None
    x = best[0]
    return HandFit(pin.exp3(x[:3]), x[3:6].copy(), x[6:9].copy(), model, used.copy(), rms)

"""The synthetic teacher's gloved hands: geometry, marker layout, and their MJCF.

Each hand is one mocap body whose frame IS the hand's TCP-equivalent frame (glove.py): z = approach
(from the wrist into the grasp), y = jaw axis, x = y cross z, origin = the mean of the five
fingertips. Everything is laid out in that frame, so by construction

* the mean of the five fingertip markers is the TCP position, and
* the paper's Algorithm 1 on (wrist, index tip, ring tip) composed with glove.HAND_TO_TCP gives the
  TCP rotation exactly, for both hands: the index and ring tips share their jaw coordinate and
  differ along x (index at -x, ring at +x), and the wrist lies on the approach line behind their
  midpoint.

Fingertips (right hand; the left hand is the mirror image across the x-z plane, y -> -y):
middle at (0, -reach), index/ring at (-/+ spread sin a, -reach cos a), thumb/pinky at
(-/+ spread sin b, +reach (1 + 2 cos a) / 2): the fingers on one side of the grasp, thumb and pinky
wrapping round to the other; the jaw coordinates sum to zero for any reach, the x ones for any
spread. A closed hand grasping an object gets reach and spread from the object's extent around the
TCP (grasp_shape), so the markers sit on the object's surface instead of inside it; a closed hand
with nothing in it clenches to a small claw (CLOSED_EMPTY); an open hand spreads wide (OPEN).

The palm is a plate edge-on to the approach on the fingers' side (right palm faces +jaw, left palm
-jaw: both face the grasp), the knuckles 10 cm ahead of the wrist, the fingers quadratic Bezier
curves from the knuckles round to the tips, the forearm (sleeve) from just behind the wrist toward
the teacher's elbow (ELBOWS, world: the teacher sits at the camera's side of the table), at
least somewhat backward along -approach and never along the camera's line of sight to the wrist.
All geoms are visual only (contype/conaffinity 0). Two invisible boxes per hand, the size of the
robot's fingers at the same TCP (closed together or open), are the hand's "probe": the interaction
engine measures contacts with them, so that the teaching (written for the robot's gripper) acts on
the objects as it does with the robot.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from . import glove
from .glove import (CLOSED_EMPTY, FINGERS, OPEN, THUMB_PINKY_ANGLE_DEG, TIP_DEPTH, WRIST_TO_TIPS_M,  # noqa: F401
                    HandShape, fingertips_local)

HANDS = ("L", "R")
SEGMENTS = 3
PALM_LENGTH_M = 0.10             # wrist to knuckles
PALM_HALF_WIDTH_M = 0.04
PALM_HALF_THICKNESS_M = 0.014
KNUCKLE_X = {"index": -0.026, "middle": -0.008, "ring": 0.010, "pinky": 0.027}
THUMB_BASE = (-0.032, 0.014, 0.035)   # x, toward the palm normal, ahead of the wrist
FINGER_RADII = (0.0095, 0.0088, 0.008)
THUMB_RADII = (0.0105, 0.0095, 0.009)
BEZIER_T = (0.0, 0.4, 0.72, 1.0)
FOREARM = (0.05, 0.22, 0.022)      # starts this far from the wrist (m), length (m), radius
ELBOWS = {"L": (-0.50, 0.28, 0.12), "R": (-0.50, -0.28, 0.12)}   # world (m): near the table edge
FOREARM_MIN_BACK = 0.15           # the forearm's direction has at least this much -approach
NECK_RADIUS_M = 0.006            # thinner than the wrist marker, which it must not hide
MARKER_STANDOFF_M = 0.016
TABLE_CLEARANCE_M = glove.MARKER_RADIUS_M + 0.004   # a marker centre at least this far above the table        # fingertip marker centre ahead of the finger's end
PROBE_PREFIX = "probe"
MARKER_RGB_SCALE = 0.6   # lights sum to ~1.6 at most: 0.6 keeps every channel below 255


SURFACE_GAP_M = 0.004


def grasp_shape(half_x: float, half_y: float) -> HandShape:
    """Closed around an object whose cross-section about the TCP has these half extents (m) along
    the TCP x (the fingers' spread) and y (the jaw): marker spheres just outside its surface."""
    r = glove.MARKER_RADIUS_M + SURFACE_GAP_M
    reach = float(np.clip(half_y + r, CLOSED_EMPTY.reach, 0.075))
    if half_x + r <= 0.06:   # short along x: index and ring reach round its ends
        alpha = 60.0
        spread = float(np.clip((half_x + r) / np.sin(np.radians(alpha)), CLOSED_EMPTY.spread, 0.06))
    else:                     # long along x (a bottle held from the side): fingers wrap the side
        alpha = 40.0
        spread = 0.045
    return HandShape(reach, spread, alpha)


@dataclass(frozen=True)
class HandPoints:
    """Every point of one hand in its TCP frame."""
    markers: dict[str, np.ndarray]             # glove.MARKERS -> (3,)
    fingers: dict[str, np.ndarray]             # finger -> (SEGMENTS + 1, 3) polyline, knuckle to tip
    palm_center: np.ndarray
    forearm: tuple[np.ndarray, np.ndarray]
    neck: tuple[np.ndarray, np.ndarray]


def _bezier(p0, p1, p2, ts) -> np.ndarray:
    t = np.asarray(ts, float)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2


def forearm_direction(T_world_tcp: np.ndarray | None, hand: str, wrist_local: np.ndarray,
                      camera: np.ndarray | None = None) -> np.ndarray:
    """Unit direction (TCP frame) from the wrist toward the teacher's elbow, at least somewhat
    backward (-approach) and, with a camera position, turned away from the camera's line of sight
    to the wrist so that the sleeve never hides the wrist marker (-z without a pose)."""
    back = np.array([0.0, 0.0, -1.0])
    if T_world_tcp is None:
        return back
    R, p = T_world_tcp[:3, :3], T_world_tcp[:3, 3]
    wrist_w = R @ wrist_local + p
    d = R.T @ (np.asarray(ELBOWS[hand]) - wrist_w)
    d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else back
    d[2] = min(d[2], -FOREARM_MIN_BACK)
    d /= np.linalg.norm(d)
    if camera is not None:
        c = R.T @ (np.asarray(camera, float) - wrist_w)
        c /= np.linalg.norm(c)
        toward = float(np.dot(d, c))
        if toward > 0:
            d = d - toward * c
            if np.linalg.norm(d) < 1e-6:
                d = np.cross(c, [1.0, 0.0, 0.0])
            d /= np.linalg.norm(d)
    return d


def table_clear_shape(shape: HandShape, hand: str, T_world_tcp: np.ndarray, table_z: float = 0.0) -> HandShape:
    """The shape itself if every marker stays TABLE_CLEARANCE_M above the table, else the widest
    shape between it and CLOSED_EMPTY that does (bisection on the blend)."""
    R, p = T_world_tcp[:3, :3], T_world_tcp[:3, 3]

    def clear(s: HandShape) -> bool:
        z = (glove.marker_layout(s, hand) @ R.T + p)[:, 2]
        return bool(z.min() >= table_z + TABLE_CLEARANCE_M)

    if clear(shape) or not clear(CLOSED_EMPTY):
        return shape
    lo, hi = 0.0, 1.0   # blend toward CLOSED_EMPTY: hi clears, lo does not
    for _ in range(12):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if clear(shape.lerp(CLOSED_EMPTY, mid)) else (mid, hi)
    return shape.lerp(CLOSED_EMPTY, hi)


def hand_points(shape: HandShape, hand: str, T_world_tcp: np.ndarray | None = None,
                camera: np.ndarray | None = None) -> HandPoints:
    """The hand's points in its TCP frame; T_world_tcp (optional) aims the forearm at the elbow,
    camera (world position, optional) keeps it off the camera's line of sight to the wrist."""
    tips = fingertips_local(shape, hand)
    sign = 1.0 if hand == "R" else -1.0
    z = np.array([0.0, 0.0, 1.0])
    wrist = (tips["index"] + tips["ring"]) / 2 - WRIST_TO_TIPS_M * z
    normal = np.array([0.0, sign, 0.0])  # palm normal: toward the grasp
    fingers = {}
    for f in FINGERS:
        if f == "thumb":
            base = wrist + np.array([THUMB_BASE[0], 0.0, THUMB_BASE[2]]) + THUMB_BASE[1] * normal
        else:
            base = wrist + np.array([KNUCKLE_X[f], 0.0, PALM_LENGTH_M])
        tip = tips[f]
        lateral = np.array([tip[0], tip[1], base[2]])
        ctrl = 0.6 * lateral + 0.4 * (base + tip) / 2
        # the finger stops short of its marker so that the marker stands out past the fingertip,
        # visible from the front and the sides instead of half-buried in the finger's end cap
        end = tip - MARKER_STANDOFF_M * (tip - ctrl) / max(float(np.linalg.norm(tip - ctrl)), 1e-9)
        fingers[f] = _bezier(base, ctrl, end, BEZIER_T)
    markers = {"wrist": wrist}
    markers.update({f"{f}_tip": tips[f] for f in FINGERS})
    palm_center = wrist + np.array([0.0, 0.0, 0.012 + PALM_LENGTH_M / 2 - 0.006])
    arm = forearm_direction(T_world_tcp, hand, wrist, camera)
    start = wrist + FOREARM[0] * arm
    forearm = (start, start + FOREARM[1] * arm)
    # the neck joins the sleeve to the palm behind the wrist marker (toward the back of the hand),
    # so the marker sits on the wrist's surface instead of around the neck
    back = -np.array([0.0, sign, 0.0]) * (glove.MARKER_RADIUS_M * 0.6)
    neck = (start + back, wrist + back + 0.014 * z)
    return HandPoints({m: markers[m] for m in glove.MARKERS}, fingers, palm_center, forearm, neck)


def _capsule(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(pos, quat wxyz, half length) of a capsule from a to b."""
    d = b - a
    length = float(np.linalg.norm(d))
    pos = (a + b) / 2
    if length < 1e-9:
        return pos, np.array([1.0, 0, 0, 0]), 1e-6
    zdir = d / length
    axis = np.cross([0.0, 0.0, 1.0], zdir)
    s = np.linalg.norm(axis)
    c = zdir[2]
    if s < 1e-12:
        quat = np.array([1.0, 0, 0, 0]) if c > 0 else np.array([0.0, 1.0, 0, 0])
    else:
        angle = np.arctan2(s, c)
        x, y, zq, w = Rotation.from_rotvec(axis / s * angle).as_quat()
        quat = np.array([w, x, y, zq])
    return pos, quat, length / 2


# --------------------------------------------------------------------------- MJCF

def _rgba(rgb, alpha: float = 1.0) -> str:
    return " ".join(f"{v:.4g}" for v in (*rgb, alpha))


def geom_names(hand: str) -> dict[str, list[str]]:
    """Names of one hand's geoms, by role."""
    p = f"glove_{hand}"
    return {
        "palm": [f"{p}/palm"],
        "forearm": [f"{p}/forearm"],
        "neck": [f"{p}/neck"],
        "fingers": [f"{p}/{f}_{i}" for f in FINGERS for i in range(SEGMENTS)],
        "markers": [f"{p}/marker_{m}" for m in glove.MARKERS],
        "probe": [f"{p}/{PROBE_PREFIX}_a", f"{p}/{PROBE_PREFIX}_b"],
    }


def body_name(hand: str) -> str:
    return f"glove_{hand}"


def marker_material(hand: str, marker: str) -> str:
    return f"glove_{hand}/{marker}_mat"


def hand_assets(hand: str) -> list[str]:
    """Matte materials for the markers: the palette colour scaled by MARKER_RGB_SCALE, no
    specular highlight, so that lit markers keep their hue (no channel clips at 255 under the
    workcell's lights, no white glints)."""
    out = []
    for m in glove.MARKERS:
        rgb = tuple(MARKER_RGB_SCALE * c for c in glove.PALETTES[hand][m])
        out.append(f'<material name="{marker_material(hand, m)}" rgba="{_rgba(rgb)}" specular="0" shininess="0" '
                   f'reflectance="0"/>')
    return out


def hand_mjcf(hand: str, probe_half: tuple[float, float, float]) -> str:
    """A mocap body with the hand's geoms (placed at zero; HandGeometry poses them per frame)."""
    names = geom_names(hand)
    vis = 'contype="0" conaffinity="0" group="1" density="0"'
    glove_rgba = _rgba(glove.GLOVE_BASE_RGB)
    out = [f'<body name="{body_name(hand)}" mocap="true" pos="0 0 -2">',
           f'<geom name="{names["palm"][0]}" type="box" size="{PALM_HALF_WIDTH_M} {PALM_HALF_THICKNESS_M} '
           f'{PALM_LENGTH_M / 2 - 0.006}" rgba="{glove_rgba}" {vis}/>',
           f'<geom name="{names["forearm"][0]}" type="capsule" size="{FOREARM[2]} {FOREARM[1] / 2}" '
           f'rgba="{_rgba(glove.SLEEVE_RGB)}" {vis}/>',
           f'<geom name="{names["neck"][0]}" type="capsule" size="{NECK_RADIUS_M} 0.01" rgba="{glove_rgba}" {vis}/>']
    for f in FINGERS:
        radii = THUMB_RADII if f == "thumb" else FINGER_RADII
        for i in range(SEGMENTS):
            out.append(f'<geom name="glove_{hand}/{f}_{i}" type="capsule" size="{radii[i]} 0.01" '
                       f'rgba="{glove_rgba}" {vis}/>')
    for m in glove.MARKERS:
        out.append(f'<geom name="glove_{hand}/marker_{m}" type="sphere" size="{glove.MARKER_RADIUS_M}" '
                   f'material="{marker_material(hand, m)}" {vis}/>')
    hx, hy, hz = probe_half
    for name in names["probe"]:
        out.append(f'<geom name="{name}" type="box" size="{hx} {hy} {hz}" rgba="1 0 0 0" contype="0" '
                   f'conaffinity="0" group="5" density="0"/>')
    out.append("</body>")
    return "\n".join(out)


class HandGeometry:
    """Writes one hand's shape into a compiled model (geom_pos/quat/size of its geoms) each frame."""

    def __init__(self, model, hand: str, probe_half: tuple[float, float, float], tcp_depth: float,
                 camera: np.ndarray | None = None):
        import mujoco
        self.camera = None if camera is None else np.asarray(camera, float)
        self.model = model
        self.hand = hand
        names = geom_names(hand)
        gid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        self.ids = {role: [gid(n) for n in ns] for role, ns in names.items()}
        missing = [n for ns in names.values() for n in ns if gid(n) < 0]
        if missing:
            raise ValueError(f"the demo model lacks hand geoms {missing[:3]}")
        # geoms compiled at the body origin are flagged "same frame" and skipped by the kinematics;
        # these move every frame
        for ids in self.ids.values():
            model.geom_sameframe[ids] = 0
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name(hand))
        self.mocap = int(model.body_mocapid[self.body])
        self.marker_geoms = dict(zip(glove.MARKERS, self.ids["markers"]))
        self.probe_half = probe_half
        self.tcp_depth = tcp_depth
        self.points: HandPoints | None = None

    def _set_capsule(self, g: int, a, b) -> None:
        pos, quat, half = _capsule(np.asarray(a, float), np.asarray(b, float))
        self.model.geom_pos[g] = pos
        self.model.geom_quat[g] = quat
        self.model.geom_size[g, 1] = half
        self.model.geom_rbound[g] = half + self.model.geom_size[g, 0]

    def set_shape(self, shape: HandShape, opening: float, T_world_tcp: np.ndarray | None = None) -> HandPoints:
        """Pose every geom for a hand shape; opening (m) is the probe's jaw opening (robot fingers);
        T_world_tcp, the hand's pose, aims the forearm at the teacher's elbow and keeps the fingers
        above the table (an open hand near the table opens only as far as the table lets it)."""
        if T_world_tcp is not None:
            shape = table_clear_shape(shape, self.hand, T_world_tcp)
        pts = hand_points(shape, self.hand, T_world_tcp, self.camera)
        m = self.model
        m.geom_pos[self.ids["palm"][0]] = pts.palm_center
        m.geom_quat[self.ids["palm"][0]] = (1.0, 0.0, 0.0, 0.0)
        self._set_capsule(self.ids["forearm"][0], *pts.forearm)
        self._set_capsule(self.ids["neck"][0], *pts.neck)
        k = 0
        for f in FINGERS:
            line = pts.fingers[f]
            for i in range(SEGMENTS):
                self._set_capsule(self.ids["fingers"][k], line[i], line[i + 1])
                k += 1
        for mk, g in self.marker_geoms.items():
            m.geom_pos[g] = pts.markers[mk]
        _, hy, hz = self.probe_half
        zc = self.tcp_depth - hz
        for g, s in zip(self.ids["probe"], (-1.0, 1.0)):
            m.geom_pos[g] = (0.0, s * (opening / 2 + hy), zc)
        self.points = pts
        return pts

    def set_pose(self, data, T: np.ndarray) -> None:
        data.mocap_pos[self.mocap] = T[:3, 3]
        x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
        data.mocap_quat[self.mocap] = (w, x, y, z)

    def markers_world(self, T: np.ndarray) -> dict[str, np.ndarray]:
        assert self.points is not None, "set_shape first"
        return {mk: T[:3, :3] @ p + T[:3, 3] for mk, p in self.points.markers.items()}

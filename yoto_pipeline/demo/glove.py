"""The marker gloves of the synthetic teacher: one palette per hand, shared by the renderer
(which paints them) and the glove detector backend (which looks for them).

Markers: the wrist and the five fingertips, in the order of MARKERS. The palettes are chosen so
that every marker differs from every other (and from the scene's table, floor and robot greys) in
hue, so a detector can classify pixels by hue alone. Colours are RGB in [0, 1].

Hand -> TCP convention (one matrix for both hands)
--------------------------------------------------
Algorithm 1 of the paper (alg1_rotation below) takes the wrist, index-tip and ring-tip markers:
y = the mid line of wrist->index and wrist->ring, z = cross(index - wrist, ring - wrist), x = y x z;
the rotation has columns [x, y, z]. For a right hand z points out of the palm, for a left hand out
of the back of the hand (the same formula on a mirrored hand). The gripper (TCP) rotation is

    R_world_tcp = alg1_rotation(wrist, index, ring) @ HAND_TO_TCP        (both hands)

that is: TCP approach (z) = Alg.1 y (wrist -> fingers), TCP jaw axis (y) = Alg.1 z, TCP x = -Alg.1 x.
The TCP position is the mean of the five fingertips (tcp_position). The synthetic renderer
(demo/hand_model.py) lays the fingertips out so that both hold EXACTLY for the teaching's TCP poses
of either hand: the index and ring tips sit at the same jaw coordinate, spread along the TCP's -x /
+x, and the wrist lies on the approach line behind their midpoint. Its right hand's palm faces +jaw
and its left hand (mirrored) faces -jaw, so that both palms face the grasped object.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MARKERS = ("wrist", "thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")
FINGERTIPS = MARKERS[1:]

# Left hand: warm hues; right hand: cool hues. Hue in degrees is what matters for detection.
PALETTES: dict[str, dict[str, tuple[float, float, float]]] = {
    "L": {
        "wrist": (1.00, 0.00, 0.00),       # red, 0 deg
        "thumb_tip": (1.00, 0.50, 0.00),   # orange, 30
        "index_tip": (1.00, 1.00, 0.00),   # yellow, 60
        "middle_tip": (0.50, 1.00, 0.00),  # chartreuse, 90
        "ring_tip": (1.00, 0.00, 0.50),    # rose, 330
        "pinky_tip": (1.00, 0.00, 1.00),   # magenta, 300
    },
    "R": {
        "wrist": (0.00, 0.00, 1.00),       # blue, 240
        "thumb_tip": (0.00, 1.00, 1.00),   # cyan, 180
        "index_tip": (0.00, 1.00, 0.00),   # green, 120
        "middle_tip": (0.00, 1.00, 0.50),  # spring green, 150
        "ring_tip": (0.00, 0.50, 1.00),    # azure, 210
        "pinky_tip": (0.50, 0.00, 1.00),   # violet, 270
    },
}
GLOVE_BASE_RGB = (0.93, 0.93, 0.90)  # the glove fabric: near-white, low saturation
SLEEVE_RGB = (0.16, 0.18, 0.24)      # the teacher's sleeves: dark, low saturation
MARKER_RADIUS_M = 0.011

# Hand frame (Alg. 1) -> gripper (TCP) frame, for both hands: columns are the TCP axes in Alg. 1
# coordinates (x_tcp = -x_alg, y_tcp = z_alg, z_tcp = y_alg). R_world_tcp = R_world_alg1 @ HAND_TO_TCP.
HAND_TO_TCP = ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0))


def alg1_rotation(wrist, index_tip, ring_tip) -> np.ndarray:
    """Paper Alg. 1: the hand rotation (columns x, y, z) from three markers (world or camera)."""
    w, i, r = (np.asarray(p, float) for p in (wrist, index_tip, ring_tip))
    l_iw, l_rw = i - w, r - w
    z = np.cross(l_iw, l_rw)
    z = z / (np.linalg.norm(z) + 1e-12)
    y = (l_iw + l_rw) / 2.0
    y = y / (np.linalg.norm(y) + 1e-12)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def tcp_rotation(wrist, index_tip, ring_tip) -> np.ndarray:
    """The TCP-equivalent rotation of a hand (either chirality): alg1_rotation @ HAND_TO_TCP."""
    return alg1_rotation(wrist, index_tip, ring_tip) @ np.asarray(HAND_TO_TCP)


def tcp_position(fingertips) -> np.ndarray:
    """The TCP-equivalent position: the mean of the five fingertips ((5, 3) in FINGERTIPS order)."""
    tips = np.asarray(fingertips, float)
    return tips.reshape(-1, 3).mean(axis=0)


# --------------------------------------------------------------------------- marker layout
# The glove's marker positions in the hand (TCP-equivalent) frame as a function of the hand's
# articulation (HandShape): the renderer poses the markers with it and the tracker fits it to the
# markers it sees, so that markers hidden by the hand's own fingers are recovered from the others.
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
TIP_DEPTH = {"thumb": -0.006, "index": 0.002, "middle": 0.006, "ring": 0.002, "pinky": -0.004}  # sums to 0
THUMB_PINKY_ANGLE_DEG = 30.0
WRIST_TO_TIPS_M = 0.175          # along the approach, wrist marker to the index/ring tips' plane


@dataclass(frozen=True)
class HandShape:
    """Where the fingertips go: reach (m, jaw distance of the middle tip), spread (m, x scale) and
    alpha (deg, index/ring angle from the -jaw axis)."""
    reach: float
    spread: float
    alpha_deg: float

    def lerp(self, other: "HandShape", s: float) -> "HandShape":
        s = float(np.clip(s, 0.0, 1.0))
        return HandShape(self.reach + s * (other.reach - self.reach),
                         self.spread + s * (other.spread - self.spread),
                         self.alpha_deg + s * (other.alpha_deg - self.alpha_deg))


# An open hand spreads clearly wider than any grasp (grasp_shape reaches at most 0.075 m), so
# opening and closing show in the fitted articulation.
OPEN = HandShape(reach=0.085, spread=0.065, alpha_deg=40.0)
CLOSED_EMPTY = HandShape(reach=0.02, spread=0.032, alpha_deg=50.0)


def fingertips_local(shape: HandShape, hand: str) -> dict[str, np.ndarray]:
    """Fingertip positions in the hand (TCP) frame; their mean is exactly the origin."""
    a, b = np.radians(shape.alpha_deg), np.radians(THUMB_PINKY_ANGLE_DEG)
    R, S = shape.reach, shape.spread
    far = R * (1 + 2 * np.cos(a)) / 2
    xy = {"thumb": (-S * np.sin(b), far), "index": (-S * np.sin(a), -R * np.cos(a)), "middle": (0.0, -R),
          "ring": (S * np.sin(a), -R * np.cos(a)), "pinky": (S * np.sin(b), far)}
    sign = 1.0 if hand == "R" else -1.0
    return {f: np.array([x, sign * y, TIP_DEPTH[f]]) for f, (x, y) in xy.items()}


def marker_layout(shape: HandShape, hand: str) -> np.ndarray:
    """(6, 3) markers in MARKERS order in the hand frame: the wrist lies on the approach line,
    WRIST_TO_TIPS_M behind the midpoint of the index and ring tips; the fingertips average to
    the origin (the TCP position)."""
    tips = fingertips_local(shape, hand)
    wrist = (tips["index"] + tips["ring"]) / 2 - np.array([0.0, 0.0, WRIST_TO_TIPS_M])
    return np.stack([wrist] + [tips[f] for f in FINGERS])

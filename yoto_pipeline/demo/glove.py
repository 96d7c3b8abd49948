"""The marker gloves of the synthetic teacher: one palette per hand, shared by the renderer
(which paints them) and the glove detector backend (which looks for them).

Markers: the wrist and the five fingertips, in the order of MARKERS. The palettes are chosen so
that every marker differs from every other (and from the scene's table, floor and robot greys) in
hue, so a detector can classify pixels by hue alone. Colours are RGB in [0, 1].
"""
from __future__ import annotations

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
MARKER_RADIUS_M = 0.011

# Hand frame -> gripper (TCP) frame. Algorithm 1 of the paper gives, from wrist, index tip and ring
# tip, a frame whose y is the wrist-to-fingers mid line and z the palm normal. The teacher's hand
# maps onto the gripper as: TCP approach (z) = finger direction (Alg.1 y); TCP jaw axis (y) = palm
# normal (Alg.1 z); TCP x = -Alg.1 x. So R_world_tcp = R_world_alg1 @ HAND_TO_TCP. The renderer
# poses the hand so that this holds exactly (with the chirality-dependent sign of the palm normal
# folded in), and the mean of the five fingertips is the TCP position.
HAND_TO_TCP = ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0))

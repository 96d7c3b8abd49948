"""A two-hand press hold: both hands, fingers already closed, squeeze one part between them (a lid
by its skirts, a basket by its walls) and carry it by friction alone.

Nothing closes on the part, so the hold is only as good as the squeeze, and the squeeze is set by
how far apart the two commanded poses are: a few millimetres decide between a part that slips out
and one squeezed so hard that it drags what it rests on (uncover_lid's box; the paper's failure of
"squeezing too hard"). Keyposes read from a video or predicted by a policy are not that precise, so
the executor treats such a hold the way a robot with force sensing would:

- at the keyframe that ends with both grippers touching the part (a contact goal for each arm,
  world.predicates.contact_goals), it moves both hands along the line between them, a step at a
  time, until each presses the part with a normal force inside SQUEEZE_FORCE_N
  (BimanualExecutor._regulate_squeeze);
- from there on the squeeze stays what it was: every later keyframe that targets both arms keeps its
  rotations and its midpoint, and its two positions are set the squeeze's distance apart along the
  line between them (held_pair_targets);
- the hold ends when a keyframe's targets open the hands more than RELEASE_OPENING_M wider than at
  the squeeze (the put-down's release), when a keyframe moves only one arm, or when either gripper
  opens.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SQUEEZE_FORCE_N = (10.0, 28.0)   # each hand's normal force on the part: below, parts slipped; above, a lidded box was dragged
SQUEEZE_STEP_M = 0.001           # each hand's step along the line between the hands
SQUEEZE_MAX_STEPS = 8
SQUEEZE_DWELL_S = 0.06           # after a step, for the servos and the contact force to settle
RELEASE_OPENING_M = 0.025        # targets this much wider apart than at the squeeze: the hands let go


@dataclass(frozen=True)
class PressHold:
    """An established hold: the part and both TCP poses (world, 4x4) right after the squeeze."""
    part: str
    pose_L: np.ndarray
    pose_R: np.ndarray

    @property
    def opening_m(self) -> float:
        return float(np.linalg.norm(self.pose_R[:3, 3] - self.pose_L[:3, 3]))

    def releases(self, target_L: np.ndarray, target_R: np.ndarray) -> bool:
        """Whether targets this far apart let go of the part."""
        return float(np.linalg.norm(target_R[:3, 3] - target_L[:3, 3])) - self.opening_m > RELEASE_OPENING_M

    def held_pair_targets(self, target_L: np.ndarray, target_R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The targets with the squeeze's opening: each hand keeps its own target rotation, and the
        two positions are moved symmetrically along the line between them, about their midpoint, to
        the distance they had right after the squeeze. (A turn of the pair as a whole about its
        midpoint would tilt the part too: two fingertip contacts let a squeezed part pivot about
        the line between them, so the targets' own rotations are what carries it.)"""
        mid = (target_L[:3, 3] + target_R[:3, 3]) / 2
        line = target_R[:3, 3] - target_L[:3, 3]
        line /= np.linalg.norm(line)
        half = 0.5 * self.opening_m * line
        pose_L, pose_R = target_L.copy(), target_R.copy()
        pose_L[:3, 3], pose_R[:3, 3] = mid - half, mid + half
        return pose_L, pose_R


def press_part(goals: dict[str, str], closed_before: dict[str, bool], grips: dict[str, str]) -> str | None:
    """The part a keyframe's contact goals make a press hold of: both arms must touch the same part
    with fingers that were closed before the keyframe and stay closed (a grasp closing on arrival
    holds the part in its jaws and is no press hold)."""
    if set(goals) != {"L", "R"} or goals["L"] != goals["R"]:
        return None
    if not all(closed_before.get(a) and grips.get(a) == "closed" for a in ("L", "R")):
        return None
    return goals["L"]

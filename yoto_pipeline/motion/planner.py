"""Collision-free joint paths for the moving arms when the straight joint-space move collides.

RRT-connect in the joint space of the arms that move (6-D for one arm, 12-D for a synchronous
keyframe), every edge checked with the MuJoCo collision checker at a fine joint step, then
shortcut. The result is a list of waypoints; the executor moves through them with rest-to-rest
ruckig segments, so the checked path is the executed path. Seeded: the same query gives the
same path.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .collision import CollisionChecker, HeldObject
from .trajectory import JointLimits


@dataclass
class PlanQuery:
    """The moving arms (in order), their start and goal, and the scene context of the checks."""
    arms: tuple[str, ...]
    start: np.ndarray           # concatenated joint vector of the moving arms
    goal: np.ndarray
    q_hold: dict[str, np.ndarray]
    base_qpos: np.ndarray | None
    allowed: dict[str, set[str]]
    held: dict[str, HeldObject]
    gripper_allowed: dict[str, set[str]] | None = None
    arriving: dict[str, set[str]] | None = None   # allowed only close to the goal
    held_ref: dict[str, set[str]] | None = None   # objects a held object may touch only close to the start or goal


class JointPathPlanner:
    def __init__(self, checker: CollisionChecker, limits: JointLimits, *, step_rad: float = 0.15,
                 check_step_rad: float = 0.02, max_nodes: int = 3000, shortcut_rounds: int = 60,
                 goal_bias: float = 0.1):
        self.checker = checker
        self.limits = limits
        self.step = step_rad
        self.check_step = check_step_rad
        self.max_nodes = max_nodes
        self.shortcut_rounds = shortcut_rounds
        self.goal_bias = goal_bias
        self.near_goal_rad = 0.15  # where the contact the keypose makes may already exist
        self.checks = 0

    # ------------------------------------------------------------------ validity
    def _split(self, query: PlanQuery, x: np.ndarray) -> dict[str, np.ndarray]:
        q = dict(query.q_hold)
        for i, arm in enumerate(query.arms):
            q[arm] = x[6 * i:6 * i + 6]
        return q

    def config_free(self, query: PlanQuery, x: np.ndarray) -> bool:
        self.checks += 1
        allowed = query.allowed
        if query.arriving and np.abs(x - query.goal).max() <= self.near_goal_rad:
            allowed = {a: set(allowed.get(a, ())) | set(query.arriving.get(a, ())) for a in set(allowed) | set(query.arriving)}
        held_ref = None
        if (query.held_ref and np.abs(x - query.goal).max() > self.near_goal_rad
                and np.abs(x - query.start).max() > self.near_goal_rad):
            held_ref = query.held_ref
        return not self.checker.check(self._split(query, x), query.base_qpos, allowed, query.held,
                                      gripper_allowed=query.gripper_allowed, held_ref=held_ref)

    def edge_free(self, query: PlanQuery, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(1, int(np.ceil(np.abs(b - a).max() / self.check_step)))
        for f in np.linspace(0.0, 1.0, n + 1)[1:]:
            if not self.config_free(query, a + f * (b - a)):
                return False
        return True

    # ------------------------------------------------------------------ RRT-connect
    def _steer(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = b - a
        n = np.abs(d).max()
        return b.copy() if n <= self.step else a + d * (self.step / n)

    def _extend(self, query, nodes, parents, target) -> tuple[str, int]:
        arr = np.asarray(nodes)
        i = int(np.argmin(np.abs(arr - target).max(axis=1)))
        new = self._steer(nodes[i], target)
        if not self.edge_free(query, nodes[i], new):
            return "trapped", i
        nodes.append(new)
        parents.append(i)
        return ("reached" if np.abs(new - target).max() < 1e-9 else "advanced"), len(nodes) - 1

    def _connect(self, query, nodes, parents, target) -> tuple[str, int]:
        while True:
            state, idx = self._extend(query, nodes, parents, target)
            if state != "advanced":
                return state, idx

    @staticmethod
    def _trace(nodes, parents, idx) -> list[np.ndarray]:
        out = []
        while idx >= 0:
            out.append(nodes[idx])
            idx = parents[idx]
        return out[::-1]

    def plan(self, query: PlanQuery, rng: np.random.Generator) -> list[np.ndarray] | None:
        """Waypoints from start to goal (both included), or None when none was found."""
        if self.edge_free(query, query.start, query.goal):
            return [query.start, query.goal]
        if not self.config_free(query, query.goal):
            return None
        lo = np.concatenate([self.limits.lower] * len(query.arms))
        hi = np.concatenate([self.limits.upper] * len(query.arms))
        trees = [([query.start.copy()], [-1]), ([query.goal.copy()], [-1])]
        start_tree = trees[0]
        while len(trees[0][0]) + len(trees[1][0]) < self.max_nodes:
            target = query.goal if rng.random() < self.goal_bias else rng.uniform(lo, hi)
            a, b = trees
            state, idx = self._extend(query, a[0], a[1], target)
            if state != "trapped":
                state_b, idx_b = self._connect(query, b[0], b[1], a[0][idx])
                if state_b == "reached":
                    path_a = self._trace(a[0], a[1], idx)
                    path_b = self._trace(b[0], b[1], idx_b)[::-1]
                    path = path_a + path_b[1:]
                    if a is not start_tree:
                        path = path[::-1]
                    return self.shortcut(query, path, rng)
            trees = [trees[1], trees[0]]
        return None

    def shortcut(self, query: PlanQuery, path: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
        path = [p.copy() for p in path]
        for _ in range(self.shortcut_rounds):
            if len(path) <= 2:
                break
            i, j = sorted(rng.choice(len(path), 2, replace=False))
            if j - i < 2:
                continue
            if self.edge_free(query, path[i], path[j]):
                path = path[:i + 1] + path[j:]
        # drop waypoints whose neighbours see each other, greedily from the start
        out = [path[0]]
        k = 0
        while k < len(path) - 1:
            far = len(path) - 1
            while far > k + 1 and not self.edge_free(query, path[k], path[far]):
                far -= 1
            out.append(path[far])
            k = far
        return out

"""Straight-line TCP moves (the industrial "move linear"), used when an arm carries or pulls
something: the TCP follows the segment between its start and goal pose (position linear,
rotation slerp), joint configurations come from IK continued along the line from the start, and
one ruckig profile on the path parameter s in [0, 1] times the move within the joint velocity,
acceleration and jerk limits. Arms moving together share the profile, so they stay at the same
fraction of their lines; two arms holding one object keep their relative pose (interpolated
between its start and end values) while the object moves.
"""
from __future__ import annotations

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline

from .ik import ArmIK
from .trajectory import JointLimits, JointTrajectory, plan_joint_trajectory

POSITION_STEP_M = 0.01
ROTATION_STEP_RAD = np.radians(3.0)
MAX_JOINT_JUMP_RAD = 0.3   # a larger change between neighbouring waypoints: a singularity or a branch switch


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).reshape(-1))
    return q  # w, x, y, z


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


class PoseInterpolator:
    """T(s) = (lerp of the positions, slerp of the rotations), s in [0, 1]."""

    def __init__(self, T0: np.ndarray, T1: np.ndarray):
        T0, T1 = np.asarray(T0, float), np.asarray(T1, float)
        self.p0, self.p1 = T0[:3, 3].copy(), T1[:3, 3].copy()
        self.q0, q1 = _quat(T0[:3, :3]), _quat(T1[:3, :3])
        if np.dot(self.q0, q1) < 0:
            q1 = -q1  # the short way round
        self.q1 = q1
        self.angle = float(2.0 * np.arccos(np.clip(abs(np.dot(self.q0, self.q1)), -1.0, 1.0)))
        self.length = float(np.linalg.norm(self.p1 - self.p0))

    def __call__(self, s: float) -> np.ndarray:
        half = 0.5 * self.angle
        if half < 1e-9:
            q = self.q0
        else:
            q = (np.sin((1 - s) * half) * self.q0 + np.sin(s * half) * self.q1) / np.sin(half)
            q = q / np.linalg.norm(q)
        T = np.eye(4)
        T[:3, :3] = _quat_matrix(q)
        T[:3, 3] = (1 - s) * self.p0 + s * self.p1
        return T


class CartesianTrajectory:
    """q(t) = spline(s(t)) with s(t) a 1-DoF ruckig profile; same interface as JointTrajectory."""

    def __init__(self, s_knots: np.ndarray, Q: np.ndarray, s_profile: JointTrajectory, limits: JointLimits,
                 _splines: tuple | None = None):
        self.s_knots = np.asarray(s_knots, float)
        self.Q = np.asarray(Q, float)
        if _splines is None:
            spline = CubicSpline(self.s_knots, self.Q, axis=0)
            _splines = (spline, spline.derivative(1), spline.derivative(2))
        self.spline, self.d1, self.d2 = _splines
        self.s_profile = s_profile
        self.limits = limits
        self.q_start = self.Q[0].copy()
        self.q_goal = self.Q[-1].copy()

    @property
    def duration(self) -> float:
        return self.s_profile.duration

    def scaled_to(self, duration: float) -> "CartesianTrajectory":
        return CartesianTrajectory(self.s_knots, self.Q, self.s_profile.scaled_to(duration), self.limits,
                                   (self.spline, self.d1, self.d2))

    def with_profile(self, s_profile: JointTrajectory) -> "CartesianTrajectory":
        return CartesianTrajectory(self.s_knots, self.Q, s_profile, self.limits, (self.spline, self.d1, self.d2))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sv, sd, sa = self.s_profile.at(t)
        s = float(np.clip(sv[0], 0.0, 1.0))
        if s >= 1.0:
            q = self.q_goal.copy()
        elif s <= 0.0:
            q = self.q_start.copy()
        else:
            q = np.clip(self.spline(s), self.limits.lower, self.limits.upper)
        d1 = self.d1(s)
        return q, d1 * sd[0], self.d2(s) * sd[0] ** 2 + d1 * sa[0]

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # the profile at every step (JointTrajectory.sample: the same times, at()'s arithmetic)
        times, P, SD = self.s_profile.sample(dt)
        s, sd = np.clip(P[:, 0], 0.0, 1.0), SD[:, 0]
        Q = np.clip(self.spline(s), self.limits.lower, self.limits.upper)
        Q[s >= 1.0] = self.q_goal
        V = self.d1(s) * sd[:, None]
        return times, Q, V

    def path_sample_count(self, max_joint_step_rad: float) -> int:
        steps = np.abs(np.diff(self.Q, axis=0)).max(axis=1) if len(self.Q) > 1 else np.zeros(1)
        return max(1, int(np.ceil(steps.sum() / max_joint_step_rad)), len(self.Q) - 1)

    def s_bounds(self) -> tuple[float, float, float]:
        """Largest ds/dt, d2s/dt2, d3s/dt3 that keep every joint within its limits along the path
        (the curvature term q'' sdot^2 gets half the acceleration budget)."""
        s = np.linspace(0.0, 1.0, 8 * len(self.s_knots) + 1)
        d1 = np.abs(self.d1(s)).max(axis=0) + 1e-9
        d2 = np.abs(self.d2(s)).max(axis=0) + 1e-9
        L = self.limits
        v = min(float((L.velocity / d1).min()), float(np.sqrt(0.5 * L.acceleration / d2).min()))
        a = 0.5 * float((L.acceleration / d1).min())
        j = 0.3 * float((L.jerk / d1).min())
        return v, a, j


def _s_profile(v: float, a: float, j: float) -> JointTrajectory:
    limits = JointLimits(np.array([-0.1]), np.array([1.1]), np.array([v]), np.array([a]), np.array([j]))
    return plan_joint_trajectory(np.array([0.0]), np.array([1.0]), limits)


def follow_line(ik: ArmIK, path, q0: np.ndarray, n: int) -> np.ndarray | None:
    """IK at n+1 evenly spaced poses of path(s), each seeded from the previous; None when a pose
    fails or the joints jump (singularity, limit, branch switch)."""
    Q = [np.asarray(q0, float)]
    for s in np.linspace(0.0, 1.0, n + 1)[1:]:
        T = path(float(s))
        q, ep, er, _ = ik._descend(T, Q[-1])
        if ep > ik.position_tol or er > ik.rotation_tol_rad or not ik.within_limits(q):
            return None
        if np.abs(q - Q[-1]).max() > MAX_JOINT_JUMP_RAD:
            return None
        Q.append(q)
    return np.array(Q)


def plan_linear(moves: dict[str, tuple[ArmIK, np.ndarray, np.ndarray, np.ndarray]], limits: JointLimits,
                coupled: tuple[str, str] | None = None) -> dict[str, CartesianTrajectory] | None:
    """Straight-line moves for one or more arms sharing one time profile.

    moves: arm -> (ik, T_start, T_goal, q_start). coupled = (leader, follower): the follower's TCP
    keeps its pose relative to the leader's, interpolated from its start to its end value (two
    grippers holding one object). None when some line cannot be followed (IK fails or jumps).
    """
    paths = {a: PoseInterpolator(T0, T1) for a, (_, T0, T1, _) in moves.items()}
    if coupled is not None:
        lead, follow = coupled
        _, L0, L1, _ = moves[lead]
        _, F0, F1, _ = moves[follow]
        rel = PoseInterpolator(np.linalg.inv(L0) @ F0, np.linalg.inv(L1) @ F1)
        lead_path = paths[lead]
        paths[follow] = lambda s, lp=lead_path, r=rel: lp(s) @ r(s)  # type: ignore[assignment]
    n = 2
    for a, p in paths.items():
        if isinstance(p, PoseInterpolator):
            n = max(n, int(np.ceil(p.length / POSITION_STEP_M)), int(np.ceil(p.angle / ROTATION_STEP_RAD)))
    if coupled is not None:
        n = max(n, int(np.ceil(rel.length / POSITION_STEP_M)), int(np.ceil(rel.angle / ROTATION_STEP_RAD)))
    s_knots = np.linspace(0.0, 1.0, n + 1)
    trajs = {}
    bounds = []
    for a, (ik, _, _, q0) in moves.items():
        Q = follow_line(ik, paths[a], q0, n)
        if Q is None:
            return None
        placeholder = _s_profile(1.0, 1.0, 1.0)
        trajs[a] = CartesianTrajectory(s_knots, Q, placeholder, limits)
        bounds.append(trajs[a].s_bounds())
    v, acc, jerk = (min(b[i] for b in bounds) for i in range(3))
    profile = _s_profile(v, acc, jerk)
    return {a: t.with_profile(profile) for a, t in trajs.items()}

"""Time-optimal joint trajectories between keyposes with ruckig.

Each move is rest-to-rest and planned offline as a whole (Ruckig without a control cycle), with
phase synchronization so that the path is the straight line between the two configurations in
joint space -- it stays inside the joint limits and the collision check sees the path that is
executed. Velocity, acceleration and jerk limits are the workcell's joint maxima times
motion.velocity_scale / acceleration_scale / jerk_scale. Moves that must arrive together (a
synchronous keyframe) are time-scaled to the slowest one's duration: the faster trajectory is
replayed slower, which keeps its path and scales its velocity, acceleration and jerk down.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig

from ..spec.workcell import WorkcellSpec
from .errors import MotionError


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of one arm in SI units (rad, rad/s, rad/s^2, rad/s^3)."""
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @classmethod
    def from_workcell(cls, workcell: WorkcellSpec) -> "JointLimits":
        joints = workcell.robot.joints
        m = workcell.motion
        rad = np.radians
        return cls(
            lower=rad([j.limit_deg[0] for j in joints]),
            upper=rad([j.limit_deg[1] for j in joints]),
            velocity=rad([j.max_velocity_deg_s for j in joints]) * m.velocity_scale,
            acceleration=rad([j.max_acceleration_deg_s2 for j in joints]) * m.acceleration_scale,
            jerk=rad([j.max_jerk_deg_s3 for j in joints]) * m.jerk_scale,
        )

    @property
    def dof(self) -> int:
        return len(self.lower)


class JointTrajectory:
    """A rest-to-rest joint trajectory q(t), t in [0, duration]; time_scale >= 1 replays the
    ruckig profile slower (t_profile = t / time_scale)."""

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, profile: ruckig.Trajectory | None,
                 profile_duration: float, time_scale: float = 1.0, peak_speed: float = 0.0):
        self.peak_speed = float(peak_speed)  # an upper bound of |qd| of the unscaled profile, rad/s
        self.q_start = np.asarray(q_start, float)
        self.q_goal = np.asarray(q_goal, float)
        self._profile = profile
        self.profile_duration = float(profile_duration)
        self.time_scale = float(time_scale)

    @property
    def duration(self) -> float:
        return self.profile_duration * self.time_scale

    def scaled_to(self, duration: float) -> "JointTrajectory":
        """The same path, replayed so that it lasts `duration` (>= this one's duration)."""
        if duration < self.duration - 1e-12:
            raise MotionError(f"cannot speed a trajectory up from {self.duration:.4f} s to {duration:.4f} s",
                              reason="invalid_time_scale")
        if self.profile_duration <= 0.0:
            return JointTrajectory(self.q_start, self.q_goal, None, duration, 1.0)
        return JointTrajectory(self.q_start, self.q_goal, self._profile, self.profile_duration,
                               duration / self.profile_duration, self.peak_speed)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time t (clamped to [0, duration])."""
        if self._profile is None or self.profile_duration <= 0.0:
            z = np.zeros_like(self.q_goal)
            return (self.q_goal.copy() if t > 0 or self.duration <= 0 else self.q_start.copy()), z, z.copy()
        s = self.time_scale
        tp = min(max(t / s, 0.0), self.profile_duration)
        p, v, a = self._profile.at_time(tp)
        return np.asarray(p), np.asarray(v) / s, np.asarray(a) / (s * s)

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Times (dt, 2 dt, ..., ending exactly at the duration), positions and velocities there:
        one row per simulation step of the move."""
        n = max(1, int(np.ceil(self.duration / dt - 1e-9)))
        times = np.minimum(np.arange(1, n + 1) * dt, self.duration)
        Q = np.empty((n, len(self.q_goal)))
        V = np.empty_like(Q)
        if self._profile is None or self.profile_duration <= 0.0:
            for i, t in enumerate(times):
                Q[i], V[i], _ = self.at(float(t))
            return times, Q, V
        # at(t) for every t, its clamp and scaling done once for all (the same arithmetic)
        s = self.time_scale
        tp = np.minimum(np.maximum(times / s, 0.0), self.profile_duration)
        at_time = self._profile.at_time
        for i, t in enumerate(tp.tolist()):
            p, v, _ = at_time(t)
            Q[i] = p
            V[i] = v
        V /= s
        return times, Q, V

    def path_sample_count(self, max_joint_step_rad: float) -> int:
        """Intervals needed so that no joint moves more than max_joint_step_rad between samples
        (from the peak joint speed bound)."""
        span = float(np.abs(self.q_goal - self.q_start).max())
        if self._profile is None or self.duration <= 0 or span <= 0:
            return 1
        speed = float(self.peak_speed) / self.time_scale
        return max(1, int(np.ceil(self.duration * speed / max_joint_step_rad)),
                   int(np.ceil(span / max_joint_step_rad)))

    def path_samples(self, max_joint_step_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Times and configurations along the move, consecutive ones at most max_joint_step_rad
        apart in every joint."""
        n = self.path_sample_count(max_joint_step_rad)
        times = np.linspace(0.0, self.duration, n + 1)
        if self._profile is None or self.profile_duration <= 0.0:
            return times, np.array([self.at(float(t))[0] for t in times])
        tp = np.minimum(np.maximum(times / self.time_scale, 0.0), self.profile_duration)   # at()'s clamp
        at_time = self._profile.at_time
        return times, np.array([at_time(t)[0] for t in tp.tolist()])


def plan_joint_trajectory(q_start: np.ndarray, q_goal: np.ndarray, limits: JointLimits) -> JointTrajectory:
    """The time-optimal rest-to-rest move from q_start to q_goal within the limits."""
    q0 = np.asarray(q_start, float)
    q1 = np.asarray(q_goal, float)
    if q0.shape != (limits.dof,) or q1.shape != (limits.dof,):
        raise MotionError(f"configurations must have {limits.dof} joints, got {q0.shape} and {q1.shape}",
                          reason="invalid_configuration")
    for name, q in (("start", q0), ("goal", q1)):
        if np.any(q < limits.lower - 1e-9) or np.any(q > limits.upper + 1e-9):
            raise MotionError(f"{name} configuration {np.degrees(q).round(2).tolist()} deg violates the joint limits",
                              reason="joint_limits")
    if np.abs(q1 - q0).max() < 1e-12:
        return JointTrajectory(q0, q1, None, 0.0)
    inp = ruckig.InputParameter(limits.dof)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * limits.dof
    inp.current_acceleration = [0.0] * limits.dof
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * limits.dof
    inp.target_acceleration = [0.0] * limits.dof
    inp.max_velocity = limits.velocity.tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    inp.synchronization = ruckig.Synchronization.Phase
    traj = ruckig.Trajectory(limits.dof)
    result = ruckig.Ruckig(limits.dof).calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise MotionError(f"ruckig could not plan the move: {result}", reason="trajectory")
    return JointTrajectory(q0, q1, traj, traj.duration, peak_speed=float(limits.velocity.max()))


def synchronize(trajectories: dict[str, JointTrajectory]) -> dict[str, JointTrajectory]:
    """Time-scale every trajectory to the slowest one's duration so that all arrive together."""
    if not trajectories:
        return {}
    duration = max(t.duration for t in trajectories.values())
    return {k: t.scaled_to(duration) for k, t in trajectories.items()}

"""Run a bimanual keypose sequence in MuJoCo under the motion mask.

For each keyframe: IK for the arms that move (seeded from each arm's previous solution), ruckig
trajectories from the arms' commanded configurations (synchronous keyframes time-scaled to the
slower arm so both arrive together), a collision check along the planned path, then the moving
arms' position servos follow the trajectory step by step while the holding arm's servo targets
stay where they are. On arrival the grippers take the keyframe's state (open: the servo target
jumps to the full opening; closed: the target ramps to zero over gripper.close_time_s, squeezing
with at most the actuator's force limit -- a physical friction grasp, no weld), and the scene
settles for motion.settle_s. A callback at the end of every keyframe can score the state and
stop the run.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np

from ..world.robot import ARMS
from .collision import Collision, CollisionChecker
from .errors import MotionError
from .ik import ArmIK, IKResult, arm_solvers, pose_error
from .keyposes import BimanualKeyframe
from .trajectory import JointLimits, JointTrajectory, plan_joint_trajectory, synchronize

KeyframeCallback = Callable[[int, mujoco.MjData], "bool | None"]
FrameCallback = Callable[[int, mujoco.MjData], None]

FLIP_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # half turn about the approach axis


@dataclass(frozen=True)
class Failure:
    keyframe: int
    arm: str
    reason: str   # "ik_unreachable", "ik_not_converged", "collision", "trajectory"
    detail: str

    def __str__(self) -> str:
        return f"keyframe {self.keyframe}, arm {self.arm}: {self.reason}: {self.detail}"


@dataclass
class KeyframeReport:
    index: int
    arms: str
    q_start: dict[str, np.ndarray]
    q_target: dict[str, np.ndarray]
    ik: dict[str, IKResult]
    jaw_flipped: dict[str, bool]
    targets: dict[str, np.ndarray]          # the TCP poses commanded (after a jaw flip)
    planned_duration_s: float
    grip: dict[str, str]
    arm_durations_s: dict[str, float] = field(default_factory=dict)  # each arm's own time-optimal duration
    tcp_position_error_m: dict[str, float] = field(default_factory=dict)
    tcp_rotation_error_deg: dict[str, float] = field(default_factory=dict)
    planned_collisions: list[Collision] = field(default_factory=list)
    live_contacts: list[Collision] = field(default_factory=list)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0


@dataclass
class ExecutionResult:
    keyframes: list[KeyframeReport]
    failures: list[Failure]
    n_keyframes: int
    stopped_by_callback: bool
    sim_time_s: float
    wall_time_s: float
    sim_steps: int
    stepping_wall_time_s: float

    @property
    def completed(self) -> bool:
        """Every keyframe was executed (and no callback stopped the run)."""
        return len(self.keyframes) == self.n_keyframes and not self.failures and not self.stopped_by_callback

    @property
    def steps_per_second(self) -> float:
        return self.sim_steps / self.stepping_wall_time_s if self.stepping_wall_time_s > 0 else 0.0

    def summary(self) -> str:
        state = "completed" if self.completed else (
            "stopped by callback" if self.stopped_by_callback else f"failed: {self.failures[0]}")
        return (f"{len(self.keyframes)}/{self.n_keyframes} keyframes, {state}; sim {self.sim_time_s:.2f} s, "
                f"wall {self.wall_time_s:.2f} s")


class BimanualExecutor:
    """Executes BimanualKeyframe sequences on a scene's MjData."""

    def __init__(self, scene, solvers: dict[str, ArmIK] | None = None, limits: JointLimits | None = None,
                 checker: CollisionChecker | None = None, *, check_collisions: bool = True,
                 stop_on_collision: bool = True, velocity_feedforward: bool = True,
                 jaw_symmetric: bool = True, collision_step_rad: float = 0.01,
                 monitor_every: int = 10, seed: int = 0):
        self.scene = scene
        cell = scene.task.workcell
        self.cell = cell
        self.solvers = solvers or arm_solvers(cell)
        self.limits = limits or JointLimits.from_workcell(cell)
        self.check_collisions = check_collisions
        self.checker = checker or (CollisionChecker(scene) if check_collisions or monitor_every else None)
        self.stop_on_collision = stop_on_collision
        self.jaw_symmetric = jaw_symmetric
        self.collision_step_rad = collision_step_rad
        self.monitor_every = int(monitor_every)
        self.seed = int(seed)
        robot = cell.robot
        kp = robot.position_kp
        damping = np.array([j.damping for j in robot.joints])
        # ctrl = q_ref + (kv + b)/kp * qd_ref cancels the servo's velocity lag along the path.
        self.ff_gain = (robot.position_kv + damping) / kp if velocity_feedforward else np.zeros(len(damping))
        self.dt = float(scene.model.opt.timestep)
        self.max_opening = robot.gripper.max_opening_m
        self.close_steps = max(1, int(round(robot.gripper.close_time_s / self.dt)))
        self.settle_steps = int(round(cell.motion.settle_s / self.dt))

    # ------------------------------------------------------------------ planning
    def solve_target(self, k: int, arm: str, target: np.ndarray, seed_q: np.ndarray
                     ) -> tuple[IKResult, np.ndarray, bool]:
        """IK for one arm's target; with a symmetric jaw the target turned half a turn about the
        approach is the same grasp, and of the two the solution closer to seed_q wins."""
        rng = np.random.default_rng([self.seed, k, ARMS.index(arm)])
        res = self.solvers[arm].solve(target, q_seed=seed_q, rng=rng)
        best = (res, target, False)
        if self.jaw_symmetric:
            flipped = target @ FLIP_Z
            rf = self.solvers[arm].solve(flipped, q_seed=seed_q, rng=np.random.default_rng([self.seed, k, ARMS.index(arm), 1]))
            if rf.success and (not res.success or
                               np.linalg.norm(rf.q - seed_q) < np.linalg.norm(res.q - seed_q) - 1e-9):
                best = (rf, flipped, True)
        return best

    # ------------------------------------------------------------------ stepping
    def _step(self, data: mujoco.MjData, n: int, counters: dict, on_frame: FrameCallback | None,
              frame_every: int) -> None:
        """n physics steps with the current ctrl, emitting frames every frame_every steps."""
        m = self.scene.model
        while n > 0:
            chunk = n
            if on_frame is not None and frame_every > 0:
                chunk = min(n, frame_every - counters["steps"] % frame_every)
            t0 = time.perf_counter()
            mujoco.mj_step(m, data, nstep=chunk)
            counters["step_wall"] += time.perf_counter() - t0
            counters["steps"] += chunk
            n -= chunk
            if on_frame is not None and frame_every > 0 and counters["steps"] % frame_every == 0:
                on_frame(counters["steps"], data)

    def _monitor(self, data, report: KeyframeReport, allowed, holding) -> None:
        """Record unintended arm contacts of the live state (called every monitor_every steps)."""
        if self.checker is None or not self.monitor_every:
            return
        seen = {(c.geom1, c.geom2) for c in report.live_contacts}
        for c in self.checker.contacts_in(data, allowed, holding, float(data.time)):
            if (c.geom1, c.geom2) not in seen:
                report.live_contacts.append(c)

    # ------------------------------------------------------------------ the run
    def run(self, keyframes: list[BimanualKeyframe], data: mujoco.MjData | None = None,
            on_keyframe: KeyframeCallback | None = None, on_frame: FrameCallback | None = None,
            frame_every: int = 0) -> ExecutionResult:
        """Execute the keyframes on data (default: a fresh initial state). on_keyframe(k, data) is
        called after keyframe k settled; returning True stops the run. on_frame(step, data) is
        called every frame_every physics steps (for videos)."""
        scene, m = self.scene, self.scene.model
        if data is None:
            data = scene.make_data()
        wall0 = time.perf_counter()
        sim0 = float(data.time)
        act = scene.arm_actuators
        grip_act = scene.gripper_actuator
        q_cmd = {a: np.array(data.ctrl[act[a]], float) for a in ARMS}
        grip_state = {a: "open" if data.ctrl[grip_act[a]] >= 0.5 * self.max_opening else "closed" for a in ARMS}
        holding: dict[str, str | None] = {a: None for a in ARMS}
        counters = {"steps": 0, "step_wall": 0.0}
        reports: list[KeyframeReport] = []
        failures: list[Failure] = []
        stopped = False

        for kf in keyframes:
            k = kf.index
            kwall = time.perf_counter()
            # --- IK for the moving arms
            ik, q_goal, targets, flipped = {}, {}, {}, {}
            for arm, target in kf.targets.items():
                res, T, flip = self.solve_target(k, arm, target.pose, q_cmd[arm])
                ik[arm] = res
                if not res.success:
                    failures.append(Failure(k, arm, f"ik_{res.reason}", res.describe()))
                    continue
                q_goal[arm], targets[arm], flipped[arm] = res.q, T, flip
            if failures:
                reports.append(KeyframeReport(k, kf.arms, {a: q_cmd[a].copy() for a in kf.targets}, q_goal, ik,
                                              flipped, targets, 0.0, {a: t.grip for a, t in kf.targets.items()},
                                              sim_time_s=float(data.time), wall_time_s=time.perf_counter() - kwall))
                break
            # --- trajectories
            try:
                own = {a: plan_joint_trajectory(q_cmd[a], q_goal[a], self.limits) for a in q_goal}
                trajs = synchronize(own)
            except MotionError as exc:
                failures.append(Failure(k, kf.arms, "trajectory", str(exc)))
                break
            duration = max((t.duration for t in trajs.values()), default=0.0)
            report = KeyframeReport(k, kf.arms, {a: q_cmd[a].copy() for a in kf.targets}, q_goal, ik, flipped,
                                    targets, duration, {a: t.grip for a, t in kf.targets.items()},
                                    {a: t.duration for a, t in own.items()})
            reports.append(report)
            # Fingers may touch the object they are going to close on; held objects ride along.
            allowed = {a: {t.object} for a, t in kf.targets.items() if t.grip == "closed" and t.object}
            for a, obj in holding.items():
                if obj is not None:
                    allowed.setdefault(a, set()).add(obj)
            # --- collision check along the plan
            if self.check_collisions and self.checker is not None:
                held = self.checker.held_from_state(data, holding)
                q_hold = {a: np.array(data.qpos[scene.arm_qpos_adr[a]]) for a in ARMS if a not in trajs}
                cols = self.checker.check_trajectory(trajs, q_hold, np.array(data.qpos), allowed, held,
                                                     self.collision_step_rad)
                report.planned_collisions = cols
                if cols:
                    for c in cols[:3]:
                        failures.append(Failure(k, c.arm, "collision", c.describe()))
                    if self.stop_on_collision:
                        report.sim_time_s = float(data.time)
                        report.wall_time_s = time.perf_counter() - kwall
                        break
            # --- follow the trajectories
            samples = {a: t.sample(self.dt) for a, t in trajs.items()}
            n = max((len(s[0]) for s in samples.values()), default=0)
            for i in range(n):
                for a, (_, Q, V) in samples.items():
                    j = min(i, len(Q) - 1)
                    data.ctrl[act[a]] = Q[j] + self.ff_gain * V[j]
                self._step(data, 1, counters, on_frame, frame_every)
                if self.monitor_every and i % self.monitor_every == self.monitor_every - 1:
                    self._monitor(data, report, allowed, holding)
            for a in trajs:
                data.ctrl[act[a]] = q_goal[a]
                q_cmd[a] = q_goal[a].copy()
            # --- gripper actions
            closing = [a for a, t in kf.targets.items() if t.grip == "closed" and grip_state[a] == "open"]
            opening = [a for a, t in kf.targets.items() if t.grip == "open" and grip_state[a] == "closed"]
            for a in opening:
                data.ctrl[grip_act[a]] = self.max_opening
                grip_state[a] = "open"
                holding[a] = None
            if closing:
                start = {a: float(data.ctrl[grip_act[a]]) for a in closing}
                for i in range(self.close_steps):
                    f = 1.0 - (i + 1) / self.close_steps
                    for a in closing:
                        data.ctrl[grip_act[a]] = start[a] * f
                    self._step(data, 1, counters, on_frame, frame_every)
                    if self.monitor_every and i % self.monitor_every == self.monitor_every - 1:
                        self._monitor(data, report, allowed, holding)
                for a in closing:
                    grip_state[a] = "closed"
                    holding[a] = kf.targets[a].object
            elif opening:
                self._step(data, self.close_steps, counters, on_frame, frame_every)
            # --- settle
            remaining = self.settle_steps
            while remaining > 0:
                chunk = min(remaining, self.monitor_every or remaining)
                self._step(data, chunk, counters, on_frame, frame_every)
                remaining -= chunk
                self._monitor(data, report, allowed, holding)
            mujoco.mj_forward(m, data)
            for a, T in targets.items():
                ep, er = pose_error(self.checker.tcp_pose(data, a) if self.checker else _site_pose(data, a), T)
                report.tcp_position_error_m[a] = ep
                report.tcp_rotation_error_deg[a] = er
            report.sim_time_s = float(data.time)
            report.wall_time_s = time.perf_counter() - kwall
            if on_keyframe is not None and on_keyframe(k, data):
                stopped = True
                break

        return ExecutionResult(reports, failures, len(keyframes), stopped, float(data.time) - sim0,
                               time.perf_counter() - wall0, counters["steps"], counters["step_wall"])


def _site_pose(data: mujoco.MjData, arm: str) -> np.ndarray:
    site = data.site(f"{arm}/tcp")
    T = np.eye(4)
    T[:3, :3] = np.asarray(site.xmat).reshape(3, 3)
    T[:3, 3] = site.xpos
    return T


def execute(scene, keyframes: list[BimanualKeyframe], data: mujoco.MjData | None = None, **kwargs) -> ExecutionResult:
    """One-shot convenience: a BimanualExecutor with default settings runs the keyframes."""
    run_keys = {k: kwargs.pop(k) for k in ("on_keyframe", "on_frame", "frame_every") if k in kwargs}
    return BimanualExecutor(scene, **kwargs).run(keyframes, data, **run_keys)

"""Run a bimanual keypose sequence in MuJoCo under the motion mask.

For each keyframe: IK for the arms that move (seeded from each arm's previous solution), then a
motion plan from the arms' commanded configurations:

- an arm whose gripper is closed during the move (it carries or pulls something) moves its TCP
  along a straight line (linear.py); two arms holding one object keep their relative pose;
- otherwise a time-optimal ruckig joint trajectory;
- synchronous keyframes time-scale the arms' trajectories to the slowest one's duration (or share
  one profile on the straight lines), so both arrive together;
- the plan is collision-checked along its path; when it collides, a collision-free joint path is
  searched (planner.py, RRT-connect) and executed as rest-to-rest ruckig segments.

The moving arms' position servos then follow the plan step by step while the holding arm's servo
targets stay where they are. On arrival the grippers take the keyframe's state (open: the servo
target jumps to the full opening; closed: the target ramps to zero over gripper.close_time_s and
the jaws squeeze with at most the actuator's force limit -- a physical friction grasp, no weld),
and the scene settles for motion.settle_s. Where both hands, fingers already closed, must end a
keyframe touching one part, they squeeze it with a regulated force and keep that opening until they
let go (press_hold.py). The scene's runtime rules (world/runtime.py) are
applied every 10 steps. A callback at the end of every keyframe can score the state and stop the
run; another receives frames every N steps for videos.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import mujoco
import numpy as np

from ..world import state as world_state
from ..world.robot import ARMS
from ..world.runtime import scene_rules
from .collision import Collision, CollisionChecker
from .errors import MotionError
from .ik import ArmIK, IKResult, arm_solvers, pose_error
from .keyposes import BimanualKeyframe
from .linear import plan_linear
from .planner import JointPathPlanner, PlanQuery
from .press_hold import (SQUEEZE_DWELL_S, SQUEEZE_FORCE_N, SQUEEZE_MAX_STEPS, SQUEEZE_STEP_M, PressHold,
                         press_part)
from .table_clearance import keep_above_table
from .trajectory import JointLimits, plan_joint_trajectory, synchronize

KeyframeCallback = Callable[[int, mujoco.MjData], "bool | None"]
FrameCallback = Callable[[int, mujoco.MjData], None]

FLIP_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # half turn about the approach axis
RULE_EVERY = 10  # physics steps between runtime-rule applications
HELD_REF_FREE_M = 0.03   # a held object may touch its keypose's object only this close to the move's start / end
HELD_LINE_TOL_M = 0.01   # a held joint move may leave the straight TCP line by at most this
HELD_LINE_TOL_RAD = np.radians(10.0)
# Guarded moves (BimanualExecutor.run's contact_goals): a keyframe that must end touching a part
# and stops short continues along its move this far at most, in steps of GUARD_STEP_M, dwelling
# GUARD_DWELL_S after each for the contact to show. 12 mm is what a keypose read from a video can
# be off where the fingers hide (open_box's short flaps); a part farther than that was not meant.
GUARD_TRAVEL_M = 0.012
GUARD_STEP_M = 0.002
GUARD_DWELL_S = 0.04


@dataclass(frozen=True)
class Failure:
    keyframe: int
    arm: str
    reason: str   # "ik_unreachable", "ik_not_converged", "collision", "trajectory", "held_branch_switch"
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
    method: str = "joint"                   # "joint", "linear" or "planned" (collision-free waypoints)
    segments: int = 1
    tcp_position_error_m: dict[str, float] = field(default_factory=dict)
    tcp_rotation_error_deg: dict[str, float] = field(default_factory=dict)
    planned_collisions: list[Collision] = field(default_factory=list)   # of the executed plan (or the failed one)
    avoided_collisions: list[Collision] = field(default_factory=list)   # of the direct move the planner avoided
    live_contacts: list[Collision] = field(default_factory=list)
    guard_travel_m: dict[str, float] = field(default_factory=dict)   # a guarded move's travel past the target
    press_hold: str | None = None           # the part both hands held at the squeeze's opening (press_hold.py)
    squeeze_travel_m: float = 0.0           # each hand's travel toward the other while regulating the squeeze
    squeeze_force_n: dict[str, dict[str, float]] = field(default_factory=dict)  # "before" / "after": arm -> N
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
    final_holding: dict[str, str | None] = field(default_factory=dict)
    final_flips: dict[str, bool] = field(default_factory=dict)
    executed: list[BimanualKeyframe] = field(default_factory=list)   # the keyframes as run (virtual floor applied)
    raised: list[list] = field(default_factory=list)   # [keyframe, arm, raised mm] per target the floor raised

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


@dataclass
class _Contacts:
    """What the collision checks of one move accept as intended."""
    allowed: dict[str, set[str]]           # fingers of the arm on these objects, all along
    arriving: dict[str, set[str]]          # fingers on these, from first contact to the end
    gripper_allowed: dict[str, set[str]]   # any gripper part on these (leaving a contact)
    held: dict                             # arm -> HeldObject, riding along with the gripper
    held_ref: dict[str, set[str]] = field(default_factory=dict)  # objects the held object may touch only near the ends

    def union(self) -> dict[str, set[str]]:
        return {a: self.allowed.get(a, set()) | self.arriving.get(a, set()) | self.gripper_allowed.get(a, set())
                for a in ARMS}


@dataclass
class _Plan:
    segments: list[dict]            # each: arm -> trajectory, all of one duration
    q_goal: dict[str, np.ndarray]
    method: str
    own: dict[str, float]
    collisions: list[Collision]
    avoided: list[Collision]


class BimanualExecutor:
    """Executes BimanualKeyframe sequences on a scene's MjData."""

    def __init__(self, scene, solvers: dict[str, ArmIK] | None = None, limits: JointLimits | None = None,
                 checker: CollisionChecker | None = None, *, check_collisions: bool = True,
                 stop_on_collision: bool = True, plan_around_collisions: bool = True,
                 linear_when_holding: bool = True, velocity_feedforward: bool = True,
                 jaw_symmetric: bool = True, collision_step_rad: float = 0.01,
                 retreat_m: float = 0.04, approach_m: float = 0.04, monitor_every: int = 10, seed: int = 0,
                 virtual_floor: bool = False, press_holds: bool = True):
        self.scene = scene
        # two hands squeezing one part with closed fingers: the squeeze is regulated by force and the
        # hands then keep that opening until they let go (press_hold.py)
        self.press_holds = bool(press_holds)
        # keyposes that would bring a gripper within a few mm of the table are raised before they are
        # run (motion.table_clearance): for keyposes read from a video, carried to a new placement
        # or predicted by a policy; the teaching's own are run as given
        self.virtual_floor = bool(virtual_floor)
        cell = scene.task.workcell
        self.cell = cell
        self.solvers = solvers or arm_solvers(cell)
        self.limits = limits or JointLimits.from_workcell(cell)
        self.check_collisions = check_collisions
        self.checker = checker or CollisionChecker(scene)
        self.stop_on_collision = stop_on_collision
        self.plan_around_collisions = plan_around_collisions
        self.linear_when_holding = linear_when_holding
        self.jaw_symmetric = jaw_symmetric
        self.collision_step_rad = collision_step_rad
        self.retreat_m = float(retreat_m)
        self.approach_m = float(approach_m)
        self.near_checker = CollisionChecker(scene, clearance_m=0.02)
        self.monitor_every = int(monitor_every)
        self.seed = int(seed)
        self.planner = JointPathPlanner(self.checker, self.limits)
        self.rules = scene_rules(scene)
        robot = cell.robot
        kp = robot.position_kp
        damping = np.array([j.damping for j in robot.joints])
        # ctrl = q_ref + (kv + b)/kp * qd_ref cancels the servo's velocity lag along the path.
        self.ff_gain = (robot.position_kv + damping) / kp if velocity_feedforward else np.zeros(len(damping))
        self.dt = float(scene.model.opt.timestep)
        self.max_opening = robot.gripper.max_opening_m
        self.close_steps = max(1, int(round(robot.gripper.close_time_s / self.dt)))
        self.settle_steps = int(round(cell.motion.settle_s / self.dt))

    # ------------------------------------------------------------------ IK
    def solve_target(self, k: int, arm: str, target: np.ndarray, seed_q: np.ndarray,
                     flip: bool | None = None) -> tuple[IKResult, np.ndarray, bool]:
        """IK for one arm's target. With a symmetric jaw the target turned half a turn about the
        approach is the same grasp, and of the two the solution closer to seed_q wins -- unless
        flip is given: an arm holding an object must keep the turn it grasped with (turning the
        TCP half a turn would turn the object with it)."""
        if flip is not None:
            T = target @ FLIP_Z if flip else target
            rng = np.random.default_rng([self.seed, k, ARMS.index(arm), int(flip)])
            return self.solvers[arm].solve(T, q_seed=seed_q, rng=rng), T, flip
        rng = np.random.default_rng([self.seed, k, ARMS.index(arm), 0])
        res = self.solvers[arm].solve(target, q_seed=seed_q, rng=rng)
        best = (res, target, False)
        if self.jaw_symmetric:
            flipped = target @ FLIP_Z
            rf = self.solvers[arm].solve(flipped, q_seed=seed_q,
                                         rng=np.random.default_rng([self.seed, k, ARMS.index(arm), 1]))
            if rf.success and (not res.success or
                               np.linalg.norm(rf.q - seed_q) < np.linalg.norm(res.q - seed_q) - 1e-9):
                best = (rf, flipped, True)
        return best

    def _held_chain(self, keyframes: list[BimanualKeyframe], pos: int, arm: str):
        """The arm's targets from keyframes[pos] to its next release, or None without a grasp ahead."""
        chain = []
        closed = False
        for kf in keyframes[pos:]:
            t = kf.targets.get(arm)
            if t is None:
                continue
            chain.append((kf.index, t))
            if t.grip == "closed":
                closed = True
            elif closed:
                break  # the release
        return chain if closed else None

    def _score_chain(self, arm: str, chain, flip: bool, q_seed: np.ndarray,
                     q_first: np.ndarray | None = None, is_free=None) -> tuple[bool, bool, float]:
        """(some target unreachable, some held move not straight, joint travel) of the chain with
        one jaw turn; q_first: the configuration taken for the chain's first target (else IK
        nearest to q_seed). is_free(q, object): whether the arm at q collides with nothing but
        that object; a colliding configuration counts as unreachable."""
        q, travel, linear_ok, ok = np.asarray(q_seed, float), 0.0, True, True
        grip = "open"
        for i, (k, t) in enumerate(chain):
            T = t.pose @ FLIP_Z if flip else t.pose
            if i == 0 and q_first is not None:
                q_next = np.asarray(q_first, float)
            else:
                res = self.solvers[arm].solve(T, q_seed=q, n_seeds=3,
                                              rng=np.random.default_rng([self.seed, k, ARMS.index(arm), int(flip), 9]))
                if not res.success:
                    ok = False
                    break
                q_next = res.q
            if is_free is not None and grip == "open" and not is_free(q_next, t.object):
                ok = False
                break
            if grip == "closed" and self.linear_when_holding:
                lin = plan_linear({arm: (self.solvers[arm], self.solvers[arm].fk(q), T, q)}, self.limits)
                if lin is None:
                    linear_ok = False
                else:
                    res_q = lin[arm].q_goal
                    travel += float(np.abs(res_q - q).sum())
                    q, grip = res_q, t.grip
                    continue
            travel += float(np.abs(q_next - q).sum())
            q, grip = q_next, t.grip
        return not ok, not linear_ok, travel

    def choose_flip(self, keyframes: list[BimanualKeyframe], pos: int, arm: str, q_seed: np.ndarray) -> bool | None:
        """The jaw half-turn for an open arm's move at keyframes[pos], looking ahead: the turn is
        kept through the arm's coming grasp and hold (turning it while holding would turn the
        object), so prefer the turn with which every target up to the release is reachable, every
        held move can go in a straight line, and the joints travel least. None: no preference."""
        return self.choose_branch(keyframes, pos, arm, q_seed, branches=False)[0]

    def choose_branch(self, keyframes: list[BimanualKeyframe], pos: int, arm: str, q_seed: np.ndarray,
                      branches: bool = True, is_free=None, path_free=None) -> tuple[bool | None, np.ndarray | None]:
        """choose_flip, and the IK branch for keyframes[pos]: (jaw turn or None, configuration or
        None). When from the nearest solution some held move of the coming grasp cannot go in a
        straight line (a joint would have to pass its limit), the other IK branches of this
        (still open) keyframe's target are tried and the one from which every held move is
        straight, travelling least, is returned -- switching branch while holding would swing
        the object round. None for the configuration: the nearest solution is fine (or nothing
        better exists). is_free(q, object): see _score_chain (each turn's nearest solution and the
        other branches must be collision-free where the arm arrives open: a turn whose grasp
        configuration collides would be switched to another branch by the collision-free goal search,
        and its look-ahead would no longer hold). path_free(q_from, q_to, object): whether the joint
        move into another branch is collision-free; of the branches that qualify, the one travelling
        least whose move is free wins (pour_water: the elbow-down branch of the bottle's grasp travels
        least and sweeps the forearm through the table)."""
        chain = self._held_chain(keyframes, pos, arm)
        if chain is None:
            return None, None  # no grasp ahead: the nearest solution of either turn
        flips = (False, True) if self.jaw_symmetric else (False,)
        scores = {f: self._score_chain(arm, chain, f, q_seed, is_free=is_free) for f in flips}
        best = min(scores, key=scores.get)
        if not branches or not scores[best][1] or scores[best][0]:
            return (best if self.jaw_symmetric else False), None
        qualified: list[tuple[tuple, bool, np.ndarray]] = []
        k0, t0 = chain[0]
        for f in flips:
            T = t0.pose @ FLIP_Z if f else t0.pose
            res = self.solvers[arm].solve(T, q_seed=q_seed, n_seeds=16,
                                          rng=np.random.default_rng([self.seed, k0, ARMS.index(arm), int(f), 11]))
            if not res.success:
                continue
            for q0 in res.alternatives:
                sc = self._score_chain(arm, chain, f, q_seed, q0, is_free)
                if not sc[0] and not sc[1]:
                    qualified.append((sc, f, q0))
        if not qualified:
            return (best if self.jaw_symmetric else False), None
        qualified.sort(key=lambda c: c[0])
        found = next((c for c in qualified if path_free is None or path_free(q_seed, c[2], t0.object)), qualified[0])
        return (found[1] if self.jaw_symmetric else False), found[2].copy()

    def _collision_free_goal(self, kf, q_cmd, keeps, data, ctx: "_Contacts", holding, q_goal, targets, flipped,
                             grip_state) -> None:
        """When the preferred IK goals collide (arm with arm, table or itself), switch to other
        IK branches (and the other jaw turn where it is free), nearest to the start first.
        Updates q_goal / targets / flipped in place; leaves them when nothing better exists."""
        q_hold = {a: np.array(data.qpos[self.scene.arm_qpos_adr[a]]) for a in ARMS if a not in q_goal}
        base_qpos = np.array(data.qpos)
        permissive = ctx.union()

        def free(q: dict[str, np.ndarray]) -> bool:
            return not self.checker.check({**q_hold, **q}, base_qpos, permissive, ctx.held)

        if free(q_goal):
            return
        options: dict[str, list[tuple[float, np.ndarray, np.ndarray, bool]]] = {}
        for a, target in kf.targets.items():
            flips = [keeps[a]] if keeps[a] is not None and grip_state[a] == "closed" else (
                [False, True] if self.jaw_symmetric else [False])
            opts = []
            for f in flips:
                T = target.pose @ FLIP_Z if f else target.pose
                res = self.solvers[a].solve(T, q_seed=q_cmd[a], n_seeds=24,
                                            rng=np.random.default_rng([self.seed, kf.index, ARMS.index(a), int(f), 5]))
                if not res.success:
                    continue
                for q in res.alternatives:
                    # the look-ahead's jaw turn first, then joint distance
                    cost = float(np.linalg.norm(q - q_cmd[a])) + (10.0 if keeps[a] is not None and f != keeps[a] else 0.0)
                    opts.append((cost, q, T, f))
            options[a] = sorted(opts, key=lambda o: o[0])[:8]
        arms = list(options)
        combos = sorted(itertools.product(*[options[a] for a in arms]), key=lambda c: sum(o[0] for o in c))
        for combo in combos[:40]:
            q = {a: o[1] for a, o in zip(arms, combo)}
            if free(q):
                for a, o in zip(arms, combo):
                    q_goal[a], targets[a], flipped[a] = o[1], o[2], o[3]
                return

    # ------------------------------------------------------------------ planning
    def _check(self, segments, q_hold, base_qpos, ctx: "_Contacts", t_offset: float = 0.0) -> list[Collision]:
        out: list[Collision] = []
        t0 = t_offset
        for i, seg in enumerate(segments):
            # the arriving contact may only be made on the last segment
            arriving = ctx.arriving if i == len(segments) - 1 else {}
            free_m = (HELD_REF_FREE_M if i == 0 else -1.0, HELD_REF_FREE_M if i == len(segments) - 1 else -1.0)
            for c in self.checker.check_trajectory(seg, q_hold, base_qpos, ctx.allowed, ctx.held,
                                                   self.collision_step_rad, arriving, ctx.gripper_allowed,
                                                   ctx.held_ref, free_m):
                out.append(Collision(c.kind, c.arm, c.geom1, c.geom2, c.body1, c.body2, c.distance_m,
                                     (c.time_s or 0.0) + t0))
            t0 += max(t.duration for t in seg.values())
        return out

    def plan_keyframe(self, k: int, q_cmd: dict[str, np.ndarray], q_goal: dict[str, np.ndarray],
                      targets: dict[str, np.ndarray], data: mujoco.MjData, grip_state: dict[str, str],
                      holding: dict[str, str | None], ctx: "_Contacts", final_approach=None) -> _Plan:
        """Trajectories from q_cmd (the moving arms' start) to their IK goals, collision-checked.

        An arm holding an object moves its TCP in a straight line; a joint move (into whatever IK
        branch the goal is in) is only taken for it when its TCP path stays within HELD_LINE_TOL_*
        of that line -- a branch switch swings the held object round (MotionError with reason
        "held_branch_switch" otherwise). final_approach = (approach segment, its contacts context,
        the goals it starts from): a collision-free detour then ends at those goals and the
        head-on approach follows it."""
        moving = [a for a in ARMS if a in q_goal]
        own = {a: plan_joint_trajectory(q_cmd[a], q_goal[a], self.limits) for a in moving}
        joint = synchronize(own)
        candidates: list[tuple[str, dict]] = []
        linear_arms = [a for a in moving if self.linear_when_holding and grip_state[a] == "closed"
                       and np.abs(q_goal[a] - q_cmd[a]).max() > 1e-9]
        joint_ok = True
        rrt_goal = dict(q_goal)
        if linear_arms:
            T_now = {a: self.solvers[a].fk(q_cmd[a]) for a in linear_arms}  # the commanded pose
            coupled = None
            if (len(linear_arms) == 2 and holding["L"] is not None and holding["L"] == holding["R"]):
                coupled = ("L", "R")
            lin = plan_linear({a: (self.solvers[a], T_now[a], targets[a], q_cmd[a]) for a in linear_arms},
                              self.limits, coupled)
            if lin is not None:
                own_lin = {**own, **lin}
                candidates.append(("linear", synchronize(own_lin)))
                for a in lin:
                    rrt_goal[a] = lin[a].q_goal.copy()  # a detour keeps the line's IK branch
            swings = {a: self._line_deviation(a, own[a], T_now[a], targets[a]) for a in linear_arms}
            bad = {a: d for a, d in swings.items() if d[0] > HELD_LINE_TOL_M or d[1] > HELD_LINE_TOL_RAD}
            if bad:
                joint_ok = False
                if lin is None:
                    a, (dp, dr) = next(iter(bad.items()))
                    raise MotionError(
                        f"arm {a} holds {holding.get(a)!r}: no straight-line move to the keyframe's pose from the "
                        f"current IK branch (a joint or the path leaves its limits), and the joint move into the "
                        f"goal's branch {np.round(np.degrees(q_goal[a]), 1).tolist()} deg swings the TCP "
                        f"{dp * 1e3:.0f} mm / {np.degrees(dr):.0f} deg off the line", keyframe=k, arm=a,
                        reason="held_branch_switch")
            if lin is not None:
                own = {**own, **lin}
        if joint_ok:
            candidates.append(("joint", joint))
        q_hold = {a: np.array(data.qpos[self.scene.arm_qpos_adr[a]]) for a in ARMS if a not in q_goal}
        base_qpos = np.array(data.qpos)
        first_cols: list[Collision] | None = None
        for method, trajs in candidates:
            goal = {a: t.q_goal.copy() for a, t in trajs.items()}
            if not self.check_collisions:
                return _Plan([trajs], goal, method, {a: o.duration for a, o in own.items()}, [], [])
            cols = self._check([trajs], q_hold, base_qpos, ctx)
            if not cols:
                return _Plan([trajs], goal, method, {a: o.duration for a, o in own.items()}, [], first_cols or [])
            if first_cols is None:
                first_cols = cols
        assert first_cols is not None
        if self.plan_around_collisions and moving:
            query = PlanQuery(tuple(moving), np.concatenate([q_cmd[a] for a in moving]),
                              np.concatenate([rrt_goal[a] for a in moving]), q_hold, base_qpos, ctx.allowed,
                              ctx.held, ctx.gripper_allowed, ctx.arriving, ctx.held_ref)
            path = self.planner.plan(query, np.random.default_rng([self.seed, k, 7]))
            if path is not None:
                def joint_segments(waypoints):
                    out = []
                    for a_q, b_q in zip(waypoints[:-1], waypoints[1:]):
                        seg = {arm: plan_joint_trajectory(a_q[6 * i:6 * i + 6], b_q[6 * i:6 * i + 6], self.limits)
                               for i, arm in enumerate(moving)}
                        out.append(synchronize(seg))
                    return out
                own_d = {a: o.duration for a, o in own.items()}
                if final_approach is not None:
                    # the detour's last leg goes to the pre-approach goals; the head-on approach ends the move
                    seg_a, actx, q_pre = final_approach
                    pre = np.concatenate([q_pre[a] if a in seg_a else rrt_goal[a] for a in moving])
                    waypoints = [w for w in path[:-1]] + [pre]
                    segments = joint_segments(waypoints)
                    cols = self._check(segments, q_hold, base_qpos,
                                       _Contacts(ctx.allowed, {a: v for a, v in ctx.arriving.items() if a not in seg_a},
                                                 ctx.gripper_allowed, ctx.held, ctx.held_ref))
                    if not cols:
                        a_hold = {**q_hold, **{a: rrt_goal[a] for a in moving if a not in seg_a}}
                        a_cols = self._check([seg_a], a_hold, base_qpos, actx)
                        if not a_cols:
                            goal = {**{a: rrt_goal[a] for a in moving}, **{a: t.q_goal.copy() for a, t in seg_a.items()}}
                            return _Plan(segments + [seg_a], goal, "planned+approach", own_d, [], first_cols)
                segments = joint_segments(path)
                cols = self._check(segments, q_hold, base_qpos, ctx)
                return _Plan(segments, {a: rrt_goal[a].copy() for a in moving}, "planned", own_d,
                             cols, first_cols)
        # nothing collision-free: report the preferred (first) candidate's collisions
        return _Plan([candidates[0][1]], {a: t.q_goal.copy() for a, t in candidates[0][1].items()},
                     candidates[0][0], {a: o.duration for a, o in own.items()}, first_cols, [])

    def _free_tests(self, data: mujoco.MjData, arm: str, held: dict):
        """(is_free(q, object), path_free(q_from, q_to, object)) for choose_branch: the arm at q, or its
        joint move, with the other arm and the objects where they are now, fingers allowed on that
        object (for a move: at its end)."""
        base = np.array(data.qpos)
        others = {a: np.array(data.qpos[self.scene.arm_qpos_adr[a]]) for a in ARMS if a != arm}
        carried = {a: h for a, h in held.items() if a != arm}

        def is_free(q: np.ndarray, obj: str | None) -> bool:
            if not self.check_collisions:
                return True
            return not self.checker.check({**others, arm: q}, base, {arm: {obj}} if obj else {}, carried)

        def path_free(q_from: np.ndarray, q_to: np.ndarray, obj: str | None) -> bool:
            if not self.check_collisions:
                return True
            move = {arm: plan_joint_trajectory(q_from, q_to, self.limits)}
            return not self.checker.check_trajectory(move, others, base, {}, carried, self.collision_step_rad,
                                                     {arm: {obj}} if obj else {})
        return is_free, path_free

    def _line_deviation(self, arm: str, traj, T0: np.ndarray, T1: np.ndarray, n: int = 24) -> tuple[float, float]:
        """Largest distance (m) of the TCP along traj from the straight segment T0 -> T1, and
        largest angle (rad) of its rotation from the nearest rotation of the slerp between them."""
        from .linear import PoseInterpolator
        line = PoseInterpolator(T0, T1)
        p0, p1 = T0[:3, 3], T1[:3, 3]
        d = p1 - p0
        L2 = float(d @ d)
        rots = [line(float(s))[:3, :3] for s in np.linspace(0.0, 1.0, 25)]
        dp = dr = 0.0
        for t in np.linspace(0.0, traj.duration, n + 1):
            T = self.solvers[arm].fk(traj.at(float(t))[0])
            p = T[:3, 3]
            u = float(np.clip((p - p0) @ d / L2, 0.0, 1.0)) if L2 > 1e-12 else 0.0
            dp = max(dp, float(np.linalg.norm(p - (p0 + u * d))))
            ang = min(float(np.arccos(np.clip((np.trace(R.T @ T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))) for R in rots)
            dr = max(dr, ang)
        return dp, dr

    def _retreat(self, kf: BimanualKeyframe, q_cmd, data, grip_state, holding, ctx: "_Contacts"):
        """A straight back-off of retreat_m along -approach for moving arms whose open gripper
        touches an object (not one it holds); its contacts with those objects are intended while
        backing off. Returns (segment or None, the contacts context of the segment)."""
        moves, leaving = {}, {}
        if self.retreat_m > 0:
            for a in kf.targets:
                if grip_state[a] != "open":
                    continue
                touched = self.checker.touched_objects(data, a) - {holding[a]}
                if not touched:
                    continue
                T = self.solvers[a].fk(q_cmd[a])
                T_back = T.copy()
                T_back[:3, 3] -= self.retreat_m * T[:3, 2]
                moves[a] = (self.solvers[a], T, T_back, q_cmd[a])
                leaving[a] = touched
        if not moves:
            return None, ctx
        lin = plan_linear(moves, self.limits)
        if lin is None:
            return None, ctx
        rctx = _Contacts({a: ctx.allowed.get(a, set()) for a in ARMS if a not in moves}, {}, leaving, ctx.held,
                         ctx.held_ref)
        return synchronize(lin), rctx

    def _approach(self, kf: BimanualKeyframe, q_goal, targets, data, grip_state, ctx: "_Contacts"):
        """A straight final approach of approach_m along the approach axis for moving open arms
        that grasp at this keyframe or whose goal puts the gripper within 2 cm of the keypose's
        object (a press, a push): the free move ends approach_m short, so the contact is made
        head-on rather than by a sweeping joint path. Returns (segment or None, its contacts context, the free move's
        goals)."""
        if self.approach_m <= 0:
            return None, ctx, q_goal
        q_hold = {a: np.array(data.qpos[self.scene.arm_qpos_adr[a]]) for a in ARMS if a not in q_goal}
        base_qpos = np.array(data.qpos)
        moves, q_pre = {}, dict(q_goal)
        near = None
        for a, t in kf.targets.items():
            if a not in q_goal or grip_state[a] != "open" or not t.object:
                continue
            if near is None and t.grip != "closed":
                near = self.near_checker.check({**q_hold, **q_goal}, base_qpos)
            if t.grip != "closed" and not any(c.arm == a and self.near_checker.object_of[self.near_checker.geom_id[c.geom2]] == t.object
                       and self.near_checker.geom_id[c.geom1] in self.near_checker.gripper_geoms[a] for c in near):
                continue
            T = targets[a]
            T_pre = T.copy()
            T_pre[:3, 3] -= self.approach_m * T[:3, 2]
            res = self.solvers[a].solve(T_pre, q_seed=q_goal[a], n_seeds=4)
            if not res.success or np.abs(res.q - q_goal[a]).max() > 0.6:
                continue  # no nearby pre-approach pose: go straight to the goal
            moves[a] = (self.solvers[a], T_pre, T, res.q)
            q_pre[a] = res.q
        if not moves:
            return None, ctx, q_goal
        lin = plan_linear(moves, self.limits)
        if lin is None:
            return None, ctx, q_goal
        actx = _Contacts(ctx.allowed, {a: v for a, v in ctx.arriving.items() if a in moves}, ctx.gripper_allowed,
                         ctx.held, ctx.held_ref)
        return synchronize(lin), actx, q_pre

    # ------------------------------------------------------------------ stepping
    def _step(self, data: mujoco.MjData, n: int, counters: dict, on_frame: FrameCallback | None,
              frame_every: int) -> None:
        """n physics steps with the current ctrl: runtime rules every RULE_EVERY steps, frames every
        frame_every steps."""
        m = self.scene.model
        frames = on_frame is not None and frame_every > 0
        while n > 0:
            chunk = min(n, RULE_EVERY - counters["steps"] % RULE_EVERY)
            if frames:
                chunk = min(chunk, frame_every - counters["steps"] % frame_every)
            t0 = time.perf_counter()
            mujoco.mj_step(m, data, nstep=chunk)
            counters["step_wall"] += time.perf_counter() - t0
            counters["steps"] += chunk
            n -= chunk
            if counters["steps"] % RULE_EVERY == 0:
                self.rules.apply(data)
            if frames and counters["steps"] % frame_every == 0:
                on_frame(counters["steps"], data)

    def _follow(self, segment: dict, data: mujoco.MjData, counters: dict, on_frame: FrameCallback | None,
                frame_every: int, monitor: Callable[[], None] | None = None) -> None:
        """The arms' servos follow one segment (arm -> trajectory) step by step, with velocity
        feed-forward; monitor() every monitor_every steps."""
        act = self.scene.arm_actuators
        samples = {a: t.sample(self.dt) for a, t in segment.items()}
        for i in range(max(len(v[0]) for v in samples.values())):
            for a, (_, Q, V) in samples.items():
                j = min(i, len(Q) - 1)
                data.ctrl[act[a]] = Q[j] + self.ff_gain * V[j]
            self._step(data, 1, counters, on_frame, frame_every)
            if monitor is not None and self.monitor_every and i % self.monitor_every == self.monitor_every - 1:
                monitor()

    def _monitor(self, data, report: KeyframeReport, allowed, holding) -> None:
        """Record unintended arm contacts of the live state (called every monitor_every steps)."""
        if not self.monitor_every:
            return
        seen = {(c.geom1, c.geom2) for c in report.live_contacts}
        for c in self.checker.contacts_in(data, allowed, holding, float(data.time)):
            if (c.geom1, c.geom2) not in seen:
                report.live_contacts.append(c)

    def _step_to(self, k: int, poses: dict[str, np.ndarray], tag: int, q_cmd, targets, data, counters, on_frame,
                 frame_every, require_all: bool = False) -> set[str]:
        """A small corrective move of a guarded move or a squeeze: each arm of poses to its TCP pose
        (IK seeded at its command, rng seeded by tag), one synchronized joint move for the arms IK
        reaches -- none unless every arm is reached where require_all; targets[a] and q_cmd[a] become
        the reached poses. The arms reached (empty: nothing moved)."""
        act = self.scene.arm_actuators
        moves, reached = {}, {}
        for a, T in poses.items():
            rng = np.random.default_rng([self.seed, k, ARMS.index(a), tag])
            res = self.solvers[a].solve(T, q_seed=q_cmd[a], rng=rng)
            if res.success:
                moves[a] = plan_joint_trajectory(q_cmd[a], res.q, self.limits)
                reached[a] = (T, res.q)
        if not reached or (require_all and len(reached) < len(poses)):
            return set()
        self._follow(synchronize(moves), data, counters, on_frame, frame_every)
        for a, (T, q) in reached.items():
            data.ctrl[act[a]] = q
            q_cmd[a], targets[a] = q.copy(), T
        return set(reached)

    def _guarded_extension(self, k: int, goals: dict[str, str], q_start, q_cmd, targets, data, report,
                           allowed, holding, counters, on_frame, frame_every) -> None:
        """A guarded move: each arm of goals whose gripper does not touch its part on arrival goes
        on along its move's direction (the approach axis when it hardly moved) in GUARD_STEP_M
        steps, up to GUARD_TRAVEL_M, until it does -- what a robot with contact sensing does where
        a keypose from a video stops a few mm short of an edge it must press. targets[a] and
        q_cmd[a] become where it stopped; report.guard_travel_m records how far it went on."""
        pending = {a: part for a, part in goals.items()
                   if not world_state.gripper_contacts(self.scene, data, a, part)}
        if not pending:
            return
        direction = {}
        for a in pending:
            d = targets[a][:3, 3] - self.solvers[a].fk(q_start[a])[:3, 3]
            n = float(np.linalg.norm(d))
            direction[a] = d / n if n > 1e-3 else targets[a][:3, 2].copy()
        goal0 = {a: targets[a].copy() for a in pending}
        dwell = max(1, int(round(GUARD_DWELL_S / self.dt)))
        for s in range(1, int(round(GUARD_TRAVEL_M / GUARD_STEP_M)) + 1):
            poses = {}
            for a in pending:
                poses[a] = goal0[a].copy()
                poses[a][:3, 3] += direction[a] * GUARD_STEP_M * s
            reached = self._step_to(k, poses, 100 + s, q_cmd, targets, data, counters, on_frame, frame_every)
            for a in set(pending) - reached:
                pending.pop(a)           # the guard ends where the arm cannot go on
            if not reached:
                return
            for a in reached:
                report.guard_travel_m[a] = GUARD_STEP_M * s
            self._step(data, dwell, counters, on_frame, frame_every)
            self._monitor(data, report, allowed, holding)
            for a in list(pending):
                if world_state.gripper_contacts(self.scene, data, a, pending[a]):
                    pending.pop(a)
            if not pending:
                return

    def _regulate_squeeze(self, k: int, part: str, q_cmd, targets, data, report, allowed, holding,
                          counters, on_frame, frame_every) -> None:
        """Both hands squeeze `part` between them: they step toward each other (or apart) along the
        line between their TCPs, SQUEEZE_STEP_M each at a time, until each presses the part with a
        normal force inside SQUEEZE_FORCE_N, for at most SQUEEZE_MAX_STEPS steps; targets and q_cmd
        become where they stopped."""
        low, high = SQUEEZE_FORCE_N
        dwell = max(1, int(round(SQUEEZE_DWELL_S / self.dt)))
        self._step(data, dwell, counters, on_frame, frame_every)

        def forces() -> dict[str, float]:
            return {a: world_state.gripper_contact_force(self.scene, data, a, part) for a in ("L", "R")}

        force = forces()
        report.squeeze_force_n = {"before": dict(force)}
        travel = 0.0
        for s in range(SQUEEZE_MAX_STEPS):
            if min(force.values()) >= low and max(force.values()) <= high:
                break
            sign = 1.0 if min(force.values()) < low else -1.0
            line = targets["R"][:3, 3] - targets["L"][:3, 3]
            line /= np.linalg.norm(line)
            poses = {}
            for a, inward in (("L", line), ("R", -line)):
                poses[a] = targets[a].copy()
                poses[a][:3, 3] += sign * SQUEEZE_STEP_M * inward
            if not self._step_to(k, poses, 200 + s, q_cmd, targets, data, counters, on_frame, frame_every,
                                 require_all=True):
                break    # the squeeze ends where either arm cannot go on
            travel += sign * SQUEEZE_STEP_M
            self._step(data, dwell, counters, on_frame, frame_every)
            self._monitor(data, report, allowed, holding)
            force = forces()
        report.squeeze_travel_m = travel
        report.squeeze_force_n["after"] = dict(force)

    # ------------------------------------------------------------------ the run
    def run(self, keyframes: list[BimanualKeyframe], data: mujoco.MjData | None = None,
            on_keyframe: KeyframeCallback | None = None, on_frame: FrameCallback | None = None,
            frame_every: int = 0, holding: dict[str, str | None] | None = None,
            flips: dict[str, bool] | None = None,
            contact_goals: dict[int, dict[str, str]] | None = None) -> ExecutionResult:
        """Execute the keyframes on data (default: a fresh initial state). on_keyframe(k, data) is
        called after keyframe k settled; returning True stops the run. on_frame(step, data) is
        called every frame_every physics steps (for videos). holding / flips: the object each arm
        already holds and the jaw half-turn it holds it with, when data is a state in the middle of
        a sequence (ExecutionResult.final_holding / final_flips of the run before).
        contact_goals: keyframe index -> arm -> the object or part its gripper must touch at the
        end of that keyframe (world.predicates.contact_goals); an arm that arrives short of it
        makes a guarded move (_guarded_extension)."""
        scene, m = self.scene, self.scene.model
        if data is None:
            data = scene.make_data()
        wall0 = time.perf_counter()
        sim0 = float(data.time)
        act = scene.arm_actuators
        grip_act = scene.gripper_actuator
        q_cmd = {a: np.array(data.ctrl[act[a]], float) for a in ARMS}
        grip_state = {a: "open" if data.ctrl[grip_act[a]] >= 0.5 * self.max_opening else "closed" for a in ARMS}
        raised: list[list] = []
        keyframes = list(keyframes)   # a press hold replaces keyframes as it runs them; the caller's list stays
        if self.virtual_floor:
            keyframes, raised = keep_above_table(self, keyframes,
                                                 {a: data.qpos[scene.arm_qpos_adr[a]].copy() for a in ARMS},
                                                 start_grips=dict(grip_state))
        holding = {a: (holding or {}).get(a) for a in ARMS}
        last_object: dict[str, str | None] = dict(holding)
        flip_state: dict[str, bool] = {a: bool((flips or {}).get(a, False)) for a in ARMS}  # jaw half-turn of each arm's last target
        held_bodies: dict[str, set[int]] = {a: self.checker.pad_bodies(data, a) for a in ARMS if holding[a]}
        counters = {"steps": 0, "step_wall": 0.0}
        reports: list[KeyframeReport] = []
        failures: list[Failure] = []
        stopped = False

        press: PressHold | None = None
        for pos, kf in enumerate(keyframes):
            k = kf.index
            kwall = time.perf_counter()
            if press is not None:
                both = set(kf.targets) == {"L", "R"} and all(t.grip == "closed" for t in kf.targets.values())
                if not both or press.releases(kf.targets["L"].pose, kf.targets["R"].pose):
                    press = None
                else:
                    pose_L, pose_R = press.held_pair_targets(kf.targets["L"].pose, kf.targets["R"].pose)
                    kf = replace(kf, targets={"L": replace(kf.targets["L"], pose=pose_L),
                                              "R": replace(kf.targets["R"], pose=pose_R)})
                    keyframes[pos] = kf
            # Intended contacts. An arm that holds its pose keeps the contact its last keyframe made
            # (fingers on that object); a moving arm may make contact with the object its keypose
            # refers to (fingers, contact lasting to the end: grasping, pressing, pushing); a
            # gripper may touch the object it holds (which rides along in the checks). A moving
            # open gripper that touches an object first backs off along its approach axis.
            held = self.checker.held_from_state(data, holding, held_bodies)
            ctx = _Contacts({a: {last_object[a]} for a in ARMS if a not in kf.targets and last_object[a]},
                            {a: {t.object} for a, t in kf.targets.items() if t.object}, {}, held,
                            {a: {t.object} for a, t in kf.targets.items()
                             if t.object and holding[a] and t.object != holding[a]})
            # --- IK for the moving arms
            ik, q_goal, targets, flipped, keeps = {}, {}, {}, {}, {}
            ik_failures = []
            for arm, target in kf.targets.items():
                q_branch = None
                if grip_state[arm] == "closed":
                    keep = flip_state[arm]
                else:
                    is_free, path_free = self._free_tests(data, arm, held)
                    keep, q_branch = self.choose_branch(keyframes, pos, arm, q_cmd[arm], is_free=is_free,
                                                        path_free=path_free)
                keeps[arm] = keep
                res, T, flip = self.solve_target(k, arm, target.pose, q_cmd[arm], keep)
                ik[arm] = res
                if not res.success:
                    ik_failures.append(Failure(k, arm, f"ik_{res.reason}", res.describe()))
                    continue
                q_goal[arm], targets[arm], flipped[arm] = res.q, T, flip
                if q_branch is not None:
                    q_goal[arm] = q_branch  # the branch from which the coming held moves go straight
            grips = {a: t.grip for a, t in kf.targets.items()}
            q_start = {a: q_cmd[a].copy() for a in kf.targets}
            if ik_failures:
                failures.extend(ik_failures)
                reports.append(KeyframeReport(k, kf.arms, q_start, q_goal, ik, flipped, targets, 0.0, grips,
                                              sim_time_s=float(data.time), wall_time_s=time.perf_counter() - kwall))
                break
            if self.check_collisions:
                self._collision_free_goal(kf, q_cmd, keeps, data, ctx, holding, q_goal, targets, flipped, grip_state)
            for a, f in flipped.items():
                flip_state[a] = f
            for a, t in kf.targets.items():
                last_object[a] = t.object
            try:
                retreat, rctx = self._retreat(kf, q_cmd, data, grip_state, holding, ctx)
                q_from = dict(q_cmd)
                for a, tr in (retreat or {}).items():
                    q_from[a] = tr.q_goal.copy()
                approach, actx, q_pre = self._approach(kf, q_goal, targets, data, grip_state, ctx)
                if approach:
                    main_ctx = _Contacts(ctx.allowed, {a: v for a, v in ctx.arriving.items() if a not in approach},
                                         ctx.gripper_allowed, ctx.held, ctx.held_ref)
                    plan = self.plan_keyframe(k, q_from, q_pre, {**targets, **{a: self.solvers[a].fk(q_pre[a])
                                                                              for a in approach}},
                                              data, grip_state, holding, main_ctx)
                    q_hold = {a: (plan.q_goal.get(a) if a in plan.q_goal else np.array(data.qpos[scene.arm_qpos_adr[a]]))
                              for a in ARMS if a not in approach}
                    a_cols = self._check([approach], q_hold, np.array(data.qpos), actx)
                    t_main = sum(max(t.duration for t in seg.values()) for seg in plan.segments)
                    a_cols = [Collision(c.kind, c.arm, c.geom1, c.geom2, c.body1, c.body2, c.distance_m,
                                        (c.time_s or 0.0) + t_main) for c in a_cols]
                    goal = {**plan.q_goal, **{a: tr.q_goal.copy() for a, tr in approach.items()}}
                    plan = _Plan(plan.segments + [approach], goal, f"{plan.method}+approach", plan.own,
                                 plan.collisions + a_cols, plan.avoided)
                    if plan.collisions:  # the head-on approach does not fit: go straight to the goal
                        # (a detour around an obstacle still ends with the head-on approach where it fits)
                        direct = self.plan_keyframe(k, q_from, q_goal, targets, data, grip_state, holding, ctx,
                                                    final_approach=(approach, actx, q_pre))
                        if not direct.collisions:
                            plan = direct
                else:
                    plan = self.plan_keyframe(k, q_from, q_goal, targets, data, grip_state, holding, ctx)
            except MotionError as exc:
                if exc.reason == "held_branch_switch":
                    failures.append(Failure(k, exc.arm or kf.arms, exc.reason, str(exc)))
                else:
                    failures.append(Failure(k, kf.arms, "trajectory", str(exc)))
                reports.append(KeyframeReport(k, kf.arms, q_start, q_goal, ik, flipped, targets, 0.0, grips,
                                              sim_time_s=float(data.time), wall_time_s=time.perf_counter() - kwall))
                break
            if retreat:
                q_hold = {a: np.array(data.qpos[scene.arm_qpos_adr[a]]) for a in ARMS if a not in retreat}
                r_cols = self._check([retreat], q_hold, np.array(data.qpos), rctx)
                t_r = max(t.duration for t in retreat.values())
                shifted = [Collision(c.kind, c.arm, c.geom1, c.geom2, c.body1, c.body2, c.distance_m,
                                     (c.time_s or 0.0) + t_r) for c in plan.collisions]
                plan = _Plan([retreat] + plan.segments, plan.q_goal, f"retreat+{plan.method}", plan.own,
                             r_cols + shifted, plan.avoided)
            allowed = {a: v | rctx.union().get(a, set()) for a, v in ctx.union().items()} if retreat else ctx.union()
            duration = sum(max(t.duration for t in seg.values()) for seg in plan.segments)
            report = KeyframeReport(k, kf.arms, q_start, plan.q_goal, ik, flipped, targets, duration, grips,
                                    plan.own, plan.method, len(plan.segments),
                                    planned_collisions=plan.collisions, avoided_collisions=plan.avoided)
            reports.append(report)
            if plan.collisions:
                for c in plan.collisions[:3]:
                    failures.append(Failure(k, c.arm, "collision", c.describe()))
                if self.stop_on_collision:
                    report.sim_time_s = float(data.time)
                    report.wall_time_s = time.perf_counter() - kwall
                    break
            # --- follow the plan
            for seg in plan.segments:
                self._follow(seg, data, counters, on_frame, frame_every,
                             lambda: self._monitor(data, report, allowed, holding))
            for a, q in plan.q_goal.items():
                data.ctrl[act[a]] = q
                q_cmd[a] = q.copy()
            goals = {a: part for a, part in (contact_goals or {}).get(k, {}).items() if a in targets}
            if goals:
                self._guarded_extension(k, goals, q_start, q_cmd, targets, data, report, allowed, holding,
                                        counters, on_frame, frame_every)
            part = press_part(goals, {a: grip_state[a] == "closed" for a in ARMS},
                              {a: t.grip for a, t in kf.targets.items()}) if self.press_holds else None
            if part is not None:
                self._regulate_squeeze(k, part, q_cmd, targets, data, report, allowed, holding,
                                       counters, on_frame, frame_every)
                # the pair as the keyframe's own poses (before any jaw flip) at the squeezed positions
                held_poses = {}
                for a in ("L", "R"):
                    held_poses[a] = kf.targets[a].pose.copy()
                    held_poses[a][:3, 3] = targets[a][:3, 3]
                press = PressHold(part, held_poses["L"], held_poses["R"])
            report.press_hold = press.part if press is not None else None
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
                    held_bodies[a] = self.checker.pad_bodies(data, a)
            elif opening:
                self._step(data, self.close_steps, counters, on_frame, frame_every)
            # --- settle
            remaining = self.settle_steps if kf.settle or closing or opening else 0
            while remaining > 0:
                chunk = min(remaining, self.monitor_every or remaining)
                self._step(data, chunk, counters, on_frame, frame_every)
                remaining -= chunk
                self._monitor(data, report, allowed, holding)
            mujoco.mj_forward(m, data)
            for a, T in targets.items():
                ep, er = pose_error(self.checker.tcp_pose(data, a), T)
                report.tcp_position_error_m[a] = ep
                report.tcp_rotation_error_deg[a] = er
            report.sim_time_s = float(data.time)
            report.wall_time_s = time.perf_counter() - kwall
            if on_keyframe is not None and on_keyframe(k, data):
                stopped = True
                break

        return ExecutionResult(reports, failures, len(keyframes), stopped, float(data.time) - sim0,
                               time.perf_counter() - wall0, counters["steps"], counters["step_wall"],
                               dict(holding), dict(flip_state), list(keyframes), raised)


def execute(scene, keyframes: list[BimanualKeyframe], data: mujoco.MjData | None = None, **kwargs) -> ExecutionResult:
    """One-shot convenience: a BimanualExecutor with default settings runs the keyframes."""
    run_keys = {k: kwargs.pop(k) for k in ("on_keyframe", "on_frame", "frame_every", "holding", "flips") if k in kwargs}
    return BimanualExecutor(scene, **kwargs).run(keyframes, data, **run_keys)

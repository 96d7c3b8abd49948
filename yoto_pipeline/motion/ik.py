"""Per-arm inverse kinematics on the pinocchio model.

An arm of the UR / AUBO family (motion.analytic_ik; the workcell's AUBO i5 is one) is solved in
closed form: every exact solution within the joint limits, the one closest to the seed
configuration first (~1 ms; the numerical search below costs ~9 ms and finds some of the branches).
Any other arm, and a target the closed form does not solve (the wrist singularity, a pose out of
reach), goes to damped least squares on the frame Jacobian: joint limits respected by projection
(clamping after every step), several seeds tried -- the caller's current configuration first, then
home, then seeded random configurations -- and of the converged solutions the one closest to the
seed configuration in joint space returned. A target that no seed reaches within the workcell's
tolerances (motion.ik_position_tol_m, motion.ik_rotation_tol_deg) is reported as a failed IKResult,
never as a wrong pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..small_linalg import absmax as _absmax, clip as _clip, solve as _solve
from ..spec.workcell import ArmMount, MotionSpec, RobotSpec, WorkcellSpec
from ..world.robot import ARMS, build_pinocchio_arm
from .errors import MotionError

# A best attempt farther than this from the target is reported as out of reach rather than as a
# near miss of the solver.
UNREACHABLE_POSITION_M = 5e-3
_UNBUILT = object()   # ArmIK's closed-form solver before its first use (None: the arm has none)


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK query.

    success: the returned q reaches the target within the tolerances.
    q: the solution (None when success is False).
    position_error_m / rotation_error_deg: residuals of q, or of the best attempt on failure.
    reason: "ok", "unreachable" (best attempt farther than 5 mm) or "not_converged".
    seed: which seed produced the returned (or best) configuration: "current", "home", "random<i>".
    solutions: how many distinct converged solutions the seeds found.
    best_q: the configuration with the lowest residual (equals q on success), for diagnosis.
    alternatives: every distinct converged solution, closest to the seed first (q is the first).
    """
    success: bool
    q: np.ndarray | None
    position_error_m: float
    rotation_error_deg: float
    reason: str
    seed: str
    iterations: int
    solutions: int = 0
    best_q: np.ndarray | None = field(default=None, repr=False)
    alternatives: tuple = field(default=(), repr=False)

    def describe(self) -> str:
        state = "reached" if self.success else f"failed ({self.reason})"
        return (f"IK {state}: position error {self.position_error_m * 1e3:.3f} mm, rotation error "
                f"{self.rotation_error_deg:.3f} deg, seed {self.seed}, {self.solutions} solution(s)")


def _check_target(target: np.ndarray) -> np.ndarray:
    T = np.asarray(target, float)
    if T.shape != (4, 4):
        raise MotionError(f"IK target must be a 4x4 homogeneous matrix, got shape {T.shape}", reason="invalid_target")
    R = T[:3, :3]
    if not np.all(np.isfinite(T)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise MotionError("IK target rotation is not a proper rotation matrix", reason="invalid_target")
    return T


def pose_error(T: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error deg) between two 4x4 poses."""
    dp = float(np.linalg.norm(np.asarray(target)[:3, 3] - np.asarray(T)[:3, 3]))
    R = np.asarray(T)[:3, :3].T @ np.asarray(target)[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return dp, float(angle)


class ArmIK:
    """IK of one arm's TCP (or another pinocchio frame), world coordinates: closed form where the arm
    allows it, else damped least squares."""

    def __init__(self, robot: RobotSpec, mount: ArmMount, motion: MotionSpec, arm: str = "",
                 frame: str = "tcp", closed_form: bool = True):
        self.arm = arm
        self.use_closed_form = closed_form
        self._closed_form: object = _UNBUILT
        self.model = build_pinocchio_arm(robot, mount)
        self.data = self.model.createData()
        if not self.model.existFrame(frame):
            raise MotionError(f"the arm model has no frame {frame!r}", arm=arm or None, reason="invalid_frame")
        self.frame_id = self.model.getFrameId(frame)
        self.lower = np.array(self.model.lowerPositionLimit, float)
        self.upper = np.array(self.model.upperPositionLimit, float)
        self.home = np.clip(np.radians(mount.home_deg), self.lower, self.upper)
        self.position_tol = motion.ik_position_tol_m
        self.rotation_tol_rad = np.radians(motion.ik_rotation_tol_deg)
        self.n_seeds = motion.ik_seeds
        self.max_iterations = 150
        self.max_step_rad = 0.4
        self.damping = 1e-3
        self.extra_seed_factor = 4  # up to this many times ik_seeds seeds when none converges

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMf[self.frame_id].homogeneous.copy()

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper)

    def closed_form(self):
        """The arm's closed-form solver (analytic_ik.AnalyticIK), or None where the arm is not of
        its family (or closed_form=False): built on first use."""
        if not self.use_closed_form:
            return None
        if self._closed_form is _UNBUILT:
            from .analytic_ik import AnalyticIK
            self._closed_form = AnalyticIK.for_arm(self)
        return self._closed_form

    # ------------------------------------------------------------------ solver
    def _solve_closed_form(self, T: np.ndarray, reference: np.ndarray) -> IKResult | None:
        """Every closed-form solution of the target within the limits, the nearest to the
        reference first; None where there is none (the wrist singularity, which the closed form does
        not solve, or a target out of reach: the numerical search reports which)."""
        Q, valid = self._closed_form.solve_all(T)
        solutions: list[np.ndarray] = []
        for q in Q[valid]:
            if not any(np.abs(q - s).max() < 1e-3 for s in solutions):
                solutions.append(q)
        if not solutions:
            return None
        ordered = sorted(solutions, key=lambda s: float(np.linalg.norm(s - reference)))
        q = ordered[0]
        ep, er = pose_error(self.fk(q), T)
        return IKResult(True, q.copy(), ep, er, "ok", "closed_form", 0, len(ordered), q.copy(),
                        tuple(s.copy() for s in ordered))

    def _descend(self, target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, float, float, int]:
        """Damped least squares from q0; returns (q, position error, rotation error rad, iterations).
        (Written for the interpreter: the same arithmetic as the plain numpy formulation -- the same
        LAPACK solve, sqrt of the dot product for the norms, the clip ufunc -- without the
        per-call checks of the numpy wrappers, which cost more than the 6x6 algebra.)"""
        model, data, fid = self.model, self.data, self.frame_id
        p_t, R_t = target[:3, 3], target[:3, :3]
        lower, upper = self.lower, self.upper
        lo_edge, hi_edge = lower + 1e-9, upper - 1e-9
        q = _clip(np.asarray(q0, float).copy(), lower, upper)
        eye = np.eye(6)
        best_q, best_p, best_r = q.copy(), np.inf, np.inf
        last_improvement = 0
        it = 0
        pos_done, rot_done = self.position_tol * 0.1, self.rotation_tol_rad * 0.1
        max_step = self.max_step_rad
        fk, jac, log3 = pin.framesForwardKinematics, pin.computeFrameJacobian, pin.log3
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for it in range(1, self.max_iterations + 1):
            fk(model, data, q)
            M = data.oMf[fid]
            e = np.empty(6)
            e[:3] = p_t - M.translation
            e[3:] = log3(R_t @ M.rotation.T)
            ep_v, er_v = e[:3], e[3:]
            ep, er = math.sqrt(ep_v.dot(ep_v)), math.sqrt(er_v.dot(er_v))
            if ep + er < 0.99 * (best_p + best_r):
                last_improvement = it
            if ep + er < best_p + best_r:
                best_q, best_p, best_r = q.copy(), ep, er
            elif it - last_improvement > 30:
                break  # stalled (a local minimum against the limits): let the next seed try
            if ep <= pos_done and er <= rot_done:
                return q, ep, er, it
            J = jac(model, data, q, fid, frame)
            # Damping grows with the error: large steps far away, Gauss-Newton close to the target.
            lam = self.damping + 0.05 * min(1.0, ep + 0.3 * er)
            # Active set: a joint resting on a limit whose step would push it further out gets its
            # Jacobian column removed, so the others do the work instead of a wasted, clamped step.
            at_lo, at_hi = q <= lo_edge, q >= hi_edge
            limited = bool(at_lo.any() or at_hi.any())
            free = np.ones(J.shape[1], bool)
            for _ in range(J.shape[1]):
                Jf = J[:, free]
                dq = np.zeros(J.shape[1])
                dq[free] = Jf.T @ _solve(Jf @ Jf.T + lam * lam * eye, e)
                if not limited:
                    break
                blocked = free & ((at_lo & (dq < 0)) | (at_hi & (dq > 0)))
                if not blocked.any():
                    break
                free &= ~blocked
            n = _absmax(dq)
            if n > max_step:
                dq *= max_step / n
            q_new = _clip(q + dq, lower, upper)
            if _absmax(q_new - q) < 1e-12:
                break  # stuck against a limit
            q = q_new
        return best_q, best_p, best_r, it

    def solve(self, target: np.ndarray, q_seed: np.ndarray | None = None,
              rng: np.random.Generator | None = None, n_seeds: int | None = None,
              first_success: bool = False) -> IKResult:
        """Solve for the TCP pose `target` (4x4, world). An arm of the closed form's family
        (closed_form()) gets every exact solution, the one closest to q_seed (home when no seed is
        given) first. Otherwise, and where the closed form has none, damped least squares from
        seeds: q_seed, home, then random draws from rng (default: a Generator seeded with 0, so equal
        queries give equal answers); when none of the workcell's ik_seeds converges, up to 4x as
        many random seeds are tried. The converged solution closest to q_seed is returned;
        first_success stops at the first converged seed (reachability sweeps)."""
        T = _check_target(target)
        reference = self.home if q_seed is None else np.clip(np.asarray(q_seed, float), self.lower, self.upper)
        if self.closed_form() is not None:
            exact = self._solve_closed_form(T, reference)
            if exact is not None:
                return exact
        rng = rng if rng is not None else np.random.default_rng(0)
        n_total = n_seeds or self.n_seeds
        n_max = n_total * self.extra_seed_factor
        seeds: list[tuple[str, np.ndarray]] = []
        if q_seed is not None:
            seeds.append(("current", reference))
        seeds.append(("home", self.home))
        i = 0
        while len(seeds) < n_total:
            seeds.append((f"random{i}", self.random_configuration(rng)))
            i += 1
        solutions: list[tuple[str, np.ndarray, float, float]] = []
        best: tuple[str, np.ndarray, float, float] | None = None
        iterations = 0
        k = 0
        while k < len(seeds) or (not solutions and len(seeds) < n_max):
            if k == len(seeds):  # nothing converged yet: widen the search before giving up
                seeds.append((f"random{i}", self.random_configuration(rng)))
                i += 1
            name, q0 = seeds[k]
            k += 1
            q, ep, er, it = self._descend(T, q0)
            iterations += it
            if best is None or ep + er < best[2] + best[3]:
                best = (name, q, ep, er)
            if ep <= self.position_tol and er <= self.rotation_tol_rad and self.within_limits(q):
                if not any(np.abs(q - s[1]).max() < 1e-3 for s in solutions):
                    solutions.append((name, q, ep, er))
                if first_success:
                    break
        assert best is not None
        if solutions:
            ordered = sorted(solutions, key=lambda s: float(np.linalg.norm(s[1] - reference)))
            name, q, ep, er = ordered[0]
            return IKResult(True, q.copy(), ep, float(np.degrees(er)), "ok", name, iterations,
                            len(solutions), q.copy(), tuple(s[1].copy() for s in ordered))
        name, q, ep, er = best
        reason = "unreachable" if ep > UNREACHABLE_POSITION_M else "not_converged"
        return IKResult(False, None, ep, float(np.degrees(er)), reason, name, iterations, 0, q.copy())

    def solve_or_raise(self, target: np.ndarray, q_seed: np.ndarray | None = None,
                       keyframe: int | None = None, **kwargs) -> np.ndarray:
        result = self.solve(target, q_seed, **kwargs)
        if not result.success:
            raise MotionError(result.describe(), keyframe=keyframe, arm=self.arm or None, reason=f"ik_{result.reason}")
        return result.q


def arm_solvers(workcell: WorkcellSpec) -> dict[str, ArmIK]:
    """One IK solver per arm of the workcell."""
    return {a: ArmIK(workcell.robot, workcell.arms[a], workcell.motion, arm=a) for a in ARMS}


def down_pose(position, jaw_yaw_rad: float = 0.0) -> np.ndarray:
    """TCP pose with the approach (z) pointing straight down and the jaw (y) at the given yaw."""
    c, s = np.cos(jaw_yaw_rad), np.sin(jaw_yaw_rad)
    y = np.array([c, s, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T

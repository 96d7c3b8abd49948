"""Geometric transformation of point clouds (paper Sec. IV-C2) and the training stores.

build_datasets(task, rollouts, profile, out_dir) takes the rollouts (their folders or results),
keeps the successful ones (at most the profile's max_rollouts, in rollout.partition_order), and
writes two zarr stores in the layout of dataset/layout.py:

- plain.zarr: every kept rollout as it was recorded;
- augmented.zarr: `multiplier` geometric transforms of every kept rollout. Each object gets its
  own rigid motion on the table -- a translation (dx, dy) and a turn dyaw about the table normal
  through the object's origin -- drawn uniformly inside (a) the displacement that keeps it in its
  measured valid range (valid_range.py), (b) the task's augmentation ranges, and (c) the box for
  which every keypose that moves with the object stays within the arms' reach (reach_limited_box:
  an IK solution at the box's corners, and the straight-line moves of a closed gripper still
  followable from the rollout's own IK branch; the box is halved until all corners pass). For the
  workcell's arms (UR / AUBO family) the tests run in closed form (motion/analytic_ik.py), batched
  over every rollout, corner, keypose and both arms: ~0.1 s for 8 rollouts, where one damped-
  least-squares solve per corner and line step took 3-20 s; other arms keep the numerical test.
  The transform D_o moves the object's points (object and scene clouds) and every keypose,
  proprioceptive pose and dense TCP sample anchored on the object: T' = D_o . T, rotation
  included (a dense sample on a step whose anchor changes blends the two transforms with the
  step's progress).

Point clouds: the object cloud is farthest-point sampled to num_points per object (quota by
observed points, dataset/pointcloud.grouped_fps), once per rollout -- FPS within a rigidly moved
object commutes with the motion -- and the scene cloud likewise per object and background.

Random draws come from a Generator seeded by (task, "augment", partition, training seed): the
same rollouts give the same bytes. Files in out_dir: plain.zarr, augmented.zarr, dataset.json
(DatasetSummary), valid_ranges.json.
"""
from __future__ import annotations

import json
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..artifacts import atomic_write_text
from ..dataset import layout
from ..dataset.pointcloud import grouped_fps
from ..dataset.writer import DatasetWriter, EpisodeBatch, poses_to_actions, poses_to_states
from ..motion.executor import FLIP_Z, HELD_LINE_TOL_M, HELD_LINE_TOL_RAD
from ..motion.ik import ArmIK, arm_solvers
from ..motion.analytic_ik import AnalyticIK, PoseLines, rotation_angle
from ..motion.linear import MAX_JOINT_JUMP_RAD, POSITION_STEP_M, ROTATION_STEP_RAD, PoseInterpolator, follow_line
from ..spec.loader import LoadedTask
from ..spec.models import TrainingProfile
from ..world.robot import ARMS
from . import ProliferationError, stage_rng
from .rollout import RolloutArrays, RolloutResult, partition_order, rollout_arrays
from .valid_range import ValidRanges, measure_valid_ranges

SCHEMA = "yoto.dataset_summary/1"
SUMMARY_FILE = "dataset.json"
REACH_HALVINGS = 3
# A held line is tried from this many IK solutions of its moved start, nearest the rollout's
# configuration first. One: the rollout's own branch, which the executor keeps while it holds. The
# numerical check this replaces (_line_ok, still the fallback) also tried whatever solutions its
# multi-seed search found where a descent from the rollout's joints failed: a far branch (the arm
# turned round, the elbow flipped) often follows the line, but the executor does not switch into it
# -- at pour_water g0-0's corner (+4 cm, -10 deg) that check passed and the replay failed with
# held_branch_switch on exactly that line; this one rejects the corner.
LINE_START_SOLUTIONS = 1


# --------------------------------------------------------------------------- per rollout

@dataclass
class Prepared:
    """A successful rollout ready to be transformed: its arrays and its point samples."""
    index: int
    result: RolloutResult
    arrays: RolloutArrays
    obj_idx: np.ndarray     # (P,) into arrays.object_points
    scene_idx: np.ndarray   # (P,) into arrays.scene_points
    pivots: np.ndarray      # (n, 2) object origins on the table
    instance: np.ndarray    # (n,) int16


def prepare(index: int, result: RolloutResult, arrays: RolloutArrays, num_points: int, n_objects: int) -> Prepared:
    if len(arrays.object_points) == 0:
        raise ProliferationError("the rollout has no object cloud", task=result.task, partition=result.partition,
                                 reason="no_observation")
    groups = list(range(n_objects))
    obj_idx = grouped_fps(arrays.object_points, arrays.object_labels, groups, num_points)
    scene_idx = grouped_fps(arrays.scene_points, arrays.scene_labels, [-1, *groups], num_points)
    inst = np.array([result.instance_index[n] for n in result.instances], np.int16)
    return Prepared(index, result, arrays, obj_idx, scene_idx, arrays.object_poses[:, :2, 3].copy(), inst)


def table_transforms(params: np.ndarray, pivots: np.ndarray) -> np.ndarray:
    """(M, n, 3) [dx, dy, dyaw rad] and (n, 2) pivots -> (M, n + 1, 4, 4) rigid motions on the table
    (a turn dyaw about the vertical through the pivot, then the translation); the extra last one
    is the identity, so that anchor index -1 (the world) picks it."""
    M, n, _ = params.shape
    c, s = np.cos(params[..., 2]), np.sin(params[..., 2])
    D = np.tile(np.eye(4), (M, n + 1, 1, 1))
    D[:, :n, 0, 0], D[:, :n, 0, 1], D[:, :n, 1, 0], D[:, :n, 1, 1] = c, -s, s, c
    px, py = pivots[:, 0], pivots[:, 1]
    D[:, :n, 0, 3] = px + params[..., 0] - (c * px - s * py)
    D[:, :n, 1, 3] = py + params[..., 1] - (s * px + c * py)
    return D


def _move_points(D: np.ndarray, pts: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(M, P, 3) float32: every point moved by the transform of its label (-1: identity); one
    batched matrix product per run of equal labels (grouped_fps keeps each object's points
    together), none for the identity."""
    M = D.shape[0]
    out = np.empty((M, len(pts), 3), np.float32)
    cuts = np.flatnonzero(np.diff(labels)) + 1
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(labels)]):
        lab = int(labels[lo])
        if lab < 0:
            out[:, lo:hi] = pts[lo:hi]
            continue
        Dl = D[:, lab].astype(np.float32)                 # (M, 4, 4)
        out[:, lo:hi] = pts[lo:hi] @ Dl[:, :3, :3].transpose(0, 2, 1) + Dl[:, None, :3, 3]
    return out


def _blend(D: np.ndarray, params: np.ndarray, a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(M, H, 2, 4, 4): per dense sample and arm, the motion between anchor a's and anchor b's
    transforms at progress s (turn and translation interpolated linearly)."""
    M = D.shape[0]
    theta = np.concatenate([params[..., 2], np.zeros((M, 1))], axis=1)   # (M, n+1)
    t = D[..., :3, 3]                                                      # (M, n+1, 3)
    th = (1 - s)[None, :, None] * theta[:, a] + s[None, :, None] * theta[:, b]
    tt = (1 - s)[None, :, None, None] * t[:, a] + s[None, :, None, None] * t[:, b]
    out = np.tile(np.eye(4), (*th.shape, 1, 1))
    c, sn = np.cos(th), np.sin(th)
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -sn, sn, c
    out[..., :3, 3] = tt
    return out


def episodes(prep: Prepared, params: np.ndarray) -> EpisodeBatch:
    """The episodes of one rollout under M transforms (params (M, n, 3); zeros: the rollout as recorded)."""
    a = prep.arrays
    M, n = params.shape[0], params.shape[1]
    D = table_transforms(params, prep.pivots)
    opts = a.object_points[prep.obj_idx].astype(np.float32)
    olab = a.object_labels[prep.obj_idx].astype(np.int64)
    spts = a.scene_points[prep.scene_idx].astype(np.float32)
    slab = a.scene_labels[prep.scene_idx].astype(np.int64)
    cloud = _move_points(D, opts, olab)
    scene = _move_points(D, spts, slab)
    act = D[:, a.action_anchor.astype(np.int64)] @ a.action_poses[None]          # (M, K, 2, 4, 4)
    st = D[:, a.state_anchor.astype(np.int64)] @ a.state_poses[None]
    seg = a.dense_segment.astype(np.int64)
    before = a.state_anchor[seg].astype(np.int64)                                # (H, 2)
    after = a.action_anchor[seg].astype(np.int64)
    dense = _blend(D, params, before, after, a.dense_progress.astype(np.float64)) @ a.dense_poses[None]
    grip = a.action[:, [6, 13]]
    action = np.concatenate([poses_to_actions(act[:, :, i], np.broadcast_to(grip[:, i], act.shape[:2]))
                             for i in range(2)], axis=-1)
    state = np.concatenate([poses_to_states(st[:, :, i], np.broadcast_to(a.state_opening[:, i], st.shape[:2]))
                            for i in range(2)], axis=-1)
    dense_act = np.concatenate([poses_to_actions(dense[:, :, i], np.broadcast_to(a.dense_grip[:, i], dense.shape[:2]))
                                for i in range(2)], axis=-1)
    return EpisodeBatch(
        action=action, state=state, moved=np.broadcast_to(a.moved, (M, *a.moved.shape)),
        point_cloud=cloud, point_object=np.broadcast_to(olab.astype(np.int8), (M, len(olab))),
        scene_point_cloud=scene, dense_action=dense_act,
        source_rollout=np.full(M, prep.index, np.int32), object_transform=params.astype(np.float32),
        instance=np.broadcast_to(prep.instance, (M, n)))


# --------------------------------------------------------------------------- reach

def _held_lines(a: RolloutArrays) -> list[tuple[int, int, int]]:
    """(arm, from keyframe, to keyframe) of every move an arm makes while closed (carrying,
    pulling, pressing): the executor moves its TCP along the straight line between the two."""
    out = []
    for i in range(2):
        done = [k for k in range(a.keyposes.shape[0]) if np.isfinite(a.q[k, i]).all()]
        out += [(i, k0, k1) for k0, k1 in zip(done[:-1], done[1:]) if a.grip[k0, i]]
    return out


def _joint_line_deviation(ik: ArmIK, q0: np.ndarray, q1: np.ndarray, T0: np.ndarray, T1: np.ndarray,
                          n: int = 24) -> tuple[float, float]:
    """Largest distance (m) and angle (rad) of the TCP, moved straight in joint space q0 -> q1
    (the executor's joint moves are phase-synchronized: straight in joint space), from the TCP
    line T0 -> T1 and its slerp."""
    line = PoseInterpolator(T0, T1)
    p0, d = T0[:3, 3], T1[:3, 3] - T0[:3, 3]
    L2 = float(d @ d)
    rots = [line(float(u))[:3, :3] for u in np.linspace(0.0, 1.0, 25)]
    dp = dr = 0.0
    for u in np.linspace(0.0, 1.0, n + 1):
        T = ik.fk(q0 + u * (q1 - q0))
        w = float(np.clip((T[:3, 3] - p0) @ d / L2, 0.0, 1.0)) if L2 > 1e-12 else 0.0
        dp = max(dp, float(np.linalg.norm(T[:3, 3] - (p0 + w * d))))
        dr = max(dr, min(float(np.arccos(np.clip((np.trace(R.T @ T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
                         for R in rots))
    return dp, dr


def _solutions(ik: ArmIK, T: np.ndarray, q_seed: np.ndarray) -> tuple:
    """IK solutions of T, nearest q_seed first: the one a descent from q_seed finds (fast, the
    common case), else every one the full multi-seed search finds (the rollout's configuration
    may sit against a joint limit that the moved target needs to cross)."""
    fast = ik.solve(T, q_seed=q_seed, n_seeds=1, first_success=True)
    if fast.success:
        return (fast.q,)
    full = ik.solve(T, q_seed=q_seed)
    return full.alternatives if full.success else ()


def _line_ok(ik: ArmIK, T0: np.ndarray, T1: np.ndarray, q_seed: np.ndarray) -> bool:
    """Whether a closed gripper can still make the move T0 -> T1 as the executor makes it: along
    the straight TCP line (motion.linear's test: IK every 1 cm / 3 deg, no joint jump) from an IK
    solution of T0, or else by a joint move whose TCP stays within the executor's tolerance of
    that line (HELD_LINE_TOL_*)."""
    path = PoseInterpolator(T0, T1)
    n = max(2, int(np.ceil(path.length / POSITION_STEP_M)), int(np.ceil(path.angle / ROTATION_STEP_RAD)))
    for q0 in _solutions(ik, T0, q_seed)[:4]:
        if follow_line(ik, path, q0, n) is not None:
            return True
        goal = ik.solve(T1, q_seed=q0, n_seeds=1, first_success=True)
        if goal.success:
            dp, dr = _joint_line_deviation(ik, q0, goal.q, T0, T1)
            if dp <= HELD_LINE_TOL_M and dr <= HELD_LINE_TOL_RAD:
                return True
    return False


class ReachCheck:
    """The reach tests of reach_limited_box for batches of poses of either arm: IK existence and
    the held straight-line moves. Arms of the UR / AUBO family are tested in closed form
    (motion.analytic_ik: every IK branch at once, vectorized over all rollouts, corners, keyposes
    and both arms -- the poses are taken into each arm's base frame, where two arms of one robot
    model have the same kinematics); any other arm with the numerical solver one pose at a time
    (_solutions, _line_ok)."""

    def __init__(self, solvers: dict[str, ArmIK]):
        self.solvers = solvers
        analytic = [_analytic(solvers[a]) for a in ARMS]
        self.shared: AnalyticIK | None = None
        if all(x is not None for x in analytic):
            local = [x.local() for x in analytic]
            if local[0].same_as(local[1]):
                self.shared = local[0]
                self.base_inv = np.stack([x.base_inv for x in analytic])      # (2, 4, 4)

    def _to_base(self, arms: np.ndarray, T: np.ndarray) -> np.ndarray:
        return self.base_inv[arms] @ T

    # -- IK existence
    def reachable(self, arms: np.ndarray, T: np.ndarray, q_seed: np.ndarray) -> np.ndarray:
        """(B,) whether each pose T[b] (world, of arm ARMS[arms[b]]) has an IK solution within the
        joint limits."""
        arms = np.asarray(arms, int)
        if len(T) == 0:
            return np.zeros(0, bool)
        if self.shared is None:
            return np.array([len(_solutions(self.solvers[ARMS[i]], t, q)) > 0 for i, t, q in zip(arms, T, q_seed)], bool)
        return self.shared.solve_all(self._to_base(arms, T))[1].any(axis=-1)

    # -- straight lines of a closed gripper
    def lines_ok(self, arms: np.ndarray, T0: np.ndarray, T1: np.ndarray, q_seed: np.ndarray) -> np.ndarray:
        """(B,) _line_ok of each move T0[b] -> T1[b] (world) of arm ARMS[arms[b]], from the IK
        solution(s) of T0[b] nearest q_seed[b] (LINE_START_SOLUTIONS): from one, the TCP line is
        followed with an IK solution every POSITION_STEP_M / ROTATION_STEP_RAD and no joint jump
        above MAX_JOINT_JUMP_RAD (the solution tracked along its branch; the nearest one of any
        branch where the branch leaves the limits or jumps), or else the joint move to the goal's
        solution nearest it stays within HELD_LINE_TOL_* of the line."""
        arms = np.asarray(arms, int)
        B = len(T0)
        ok = np.zeros(B, bool)
        if B == 0:
            return ok
        if self.shared is None:
            return np.array([_line_ok(self.solvers[ARMS[i]], T0[b], T1[b], q_seed[b]) for b, i in enumerate(arms)], bool)
        aik = self.shared
        T0, T1 = self._to_base(arms, T0), self._to_base(arms, T1)
        lines = PoseLines(T0, T1)
        n = np.maximum(2, np.maximum(np.ceil(lines.length / POSITION_STEP_M),
                                     np.ceil(lines.angle / ROTATION_STEP_RAD))).astype(int)
        # start configuration: the solution of T0 nearest the seed (the rollout's own branch)
        Q0, V0 = aik.solve_all(T0)
        dist = np.where(V0, np.linalg.norm(Q0 - q_seed[:, None, :], axis=-1), np.inf)
        order = np.argsort(dist, axis=-1, kind="stable")[:, :LINE_START_SOLUTIONS]
        starts = []
        for r in range(order.shape[1]):
            j = order[:, r]
            idx = np.nonzero(np.isfinite(dist[np.arange(B), j]))[0]
            starts.append((idx, Q0[idx, j[idx]], j[idx] % aik.BRANCHES))
        for idx, q0, br in starts:
            idx_open = ~ok[idx]
            idx, q0, br = idx[idx_open], q0[idx_open], br[idx_open]
            if not len(idx):
                continue
            follow = self._follow(aik, lines.subset(idx), n[idx], q0, br)
            ok[idx[follow]] = True
            rest = ~follow
            if rest.any():
                k = idx[rest]
                ok[k[self._joint_move_ok(aik, q0[rest], T0[k], T1[k])]] = True
        return ok

    @staticmethod
    def _follow(aik, lines: PoseLines, n: np.ndarray, q0: np.ndarray, branch: np.ndarray) -> np.ndarray:
        q, br = q0.copy(), branch.copy()
        alive = np.ones(len(q0), bool)
        for step in range(1, int(n.max()) + 1):
            act = np.nonzero(alive & (step <= n))[0]
            if not len(act):
                break
            s = step / n[act]
            T = (lines if len(act) == len(n) else lines.subset(act))(s)
            qn, good = aik.branch(T, br[act])
            qp = q[act]
            qn = qp + np.mod(qn - qp + np.pi, 2 * np.pi) - np.pi      # the turn nearest the last solution
            fine = good & aik.within_limits(qn) & (np.abs(qn - qp).max(axis=-1) <= MAX_JOINT_JUMP_RAD)
            if not fine.all():
                bad = np.nonzero(~fine)[0]
                qb, d, found, ib = aik.nearest_index(T[bad], qp[bad])
                rescued = found & (d <= MAX_JOINT_JUMP_RAD)
                qn[bad[rescued]] = qb[rescued]
                fine[bad[rescued]] = True
                br[act[bad[rescued]]] = ib[rescued] % aik.BRANCHES
            q[act[fine]] = qn[fine]
            alive[act[~fine]] = False
        return alive

    @staticmethod
    def _joint_move_ok(aik, q0: np.ndarray, T0: np.ndarray, T1: np.ndarray, n: int = 24) -> np.ndarray:
        """_joint_line_deviation within HELD_LINE_TOL_* for the joint move q0 -> the solution of
        T1 nearest q0 (False without one)."""
        goal, _, found = aik.nearest(T1, q0)
        u = np.linspace(0.0, 1.0, n + 1)
        Tq = aik.fk(q0[:, None, :] + u[None, :, None] * (goal - q0)[:, None, :])          # (B, n+1, 4, 4)
        p0, d = T0[:, :3, 3], T1[:, :3, 3] - T0[:, :3, 3]
        L2 = np.einsum("bi,bi->b", d, d)
        rel = Tq[..., :3, 3] - p0[:, None]
        w = np.where(L2[:, None] > 1e-12, np.clip(np.einsum("bsi,bi->bs", rel, d) / np.maximum(L2, 1e-300)[:, None],
                                                  0.0, 1.0), 0.0)
        dp = np.linalg.norm(rel - w[..., None] * d[:, None], axis=-1).max(axis=1)
        B = len(q0)
        rots = PoseLines(np.repeat(T0, 25, axis=0), np.repeat(T1, 25, axis=0))(
            np.tile(np.linspace(0.0, 1.0, 25), B)).reshape(B, 25, 4, 4)
        ang = rotation_angle(rots[:, None, :, :3, :3], Tq[:, :, None, :3, :3])        # (B, n+1, 25)
        dr = ang.min(axis=2).max(axis=1)
        return found & (dp <= HELD_LINE_TOL_M) & (dr <= HELD_LINE_TOL_RAD)


_ANALYTIC: "weakref.WeakKeyDictionary[ArmIK, AnalyticIK | None]" = weakref.WeakKeyDictionary()


def _analytic(ik: ArmIK) -> AnalyticIK | None:
    if ik not in _ANALYTIC:
        _ANALYTIC[ik] = AnalyticIK.for_arm(ik)
    return _ANALYTIC[ik]


def _exec_poses(a: RolloutArrays) -> np.ndarray:
    """(K, 2, 4, 4) the keyposes as the executor commanded them (its jaw half-turns applied)."""
    return np.where(a.flipped[..., None, None].astype(bool), a.keyposes @ FLIP_Z, a.keyposes)


def reach_limited_box(prep: Prepared, box: np.ndarray, solvers: dict[str, ArmIK],
                      check: ReachCheck | None = None) -> tuple[np.ndarray, list[float]]:
    """(n, 3, 2) [dx, dy, dyaw] ranges -> the same box scaled per object (by 1, 1/2, 1/4, 1/8 or
    0) until, at all 8 corners, every executed keypose anchored on the object has an IK solution
    and every straight-line move of a closed gripper touching such a keypose can still be
    followed -- what the executor needs to replay the keyposes (a rotated grasp can leave a
    carried move no straight path within the joint limits). Lines the rollout itself could not
    follow straight (the executor took a joint move) are not asked for. Returns the box and the
    scales used (reach_limited_boxes for one rollout)."""
    return reach_limited_boxes([prep], [box], check or ReachCheck(solvers))[0]


def reach_limited_boxes(preps: list[Prepared], boxes: list[np.ndarray],
                        check: ReachCheck) -> list[tuple[np.ndarray, list[float]]]:
    """reach_limited_box of several rollouts at once: each halving round tests every corner of
    every rollout's and object's pending box in one batch (ReachCheck)."""
    # the rollouts' own held lines that could be followed straight (the others are not asked for)
    held = [_held_lines(p.arrays) for p in preps]
    T_exec = [_exec_poses(p.arrays) for p in preps]
    rows = [(r, ln) for r, hl in enumerate(held) for ln in hl]
    lines: list[list[tuple[int, int, int]]] = [[] for _ in preps]
    if rows:
        arm = np.array([ln[0] for _, ln in rows])
        T0 = np.stack([T_exec[r][ln[1], ln[0]] for r, ln in rows])
        T1 = np.stack([T_exec[r][ln[2], ln[0]] for r, ln in rows])
        q0 = np.stack([preps[r].arrays.q[ln[1], ln[0]] for r, ln in rows])
        for (r, ln), g in zip(rows, check.lines_ok(arm, T0, T1, q0)):
            if g:
                lines[r].append(ln)
    # per rollout and object: the keyposes and lines it carries
    jobs = []
    for r, (p, box) in enumerate(zip(preps, boxes)):
        a = p.arrays
        anchors = a.action_anchor.astype(np.int64)
        executed = np.isfinite(a.q).all(axis=-1)
        for o in range(box.shape[0]):
            members = [(k, i) for k in range(a.keyposes.shape[0]) for i in range(2)
                       if executed[k, i] and anchors[k, i] == o]
            mine = [ln for ln in lines[r] if anchors[ln[1], ln[0]] == o or anchors[ln[2], ln[0]] == o]
            jobs.append({"r": r, "o": o, "members": members, "mine": mine, "scale": 1.0, "done": False})
    for _ in range(REACH_HALVINGS + 1):
        m_arm, m_T, m_q, m_job, l_arm, l_T0, l_T1, l_q, l_job = [], [], [], [], [], [], [], [], []
        for j, job in enumerate(jobs):
            if job["done"]:
                continue
            p, box, o = preps[job["r"]], boxes[job["r"]], job["o"]
            b = box[o] * job["scale"]
            if not (job["members"] or job["mine"]) or not np.any(b):
                job["done"] = True
                continue
            a, Tx = p.arrays, T_exec[job["r"]]
            anchors = a.action_anchor.astype(np.int64)
            corners = np.array(np.meshgrid(b[0], b[1], b[2], indexing="ij")).reshape(3, -1).T   # (8, 3)
            params = np.zeros((len(corners), box.shape[0], 3))
            params[:, o] = corners
            D = table_transforms(params, p.pivots)                                              # (8, n+1, 4, 4)
            if job["members"]:
                k = np.array([x[0] for x in job["members"]])
                i = np.array([x[1] for x in job["members"]])
                m_T.append((D[:, anchors[k, i]] @ Tx[k, i]).reshape(-1, 4, 4))
                m_arm.append(np.tile(i, len(D)))
                m_q.append(np.tile(a.q[k, i], (len(D), 1)))
                m_job.append(np.full(len(D) * len(k), j))
            if job["mine"]:
                i = np.array([x[0] for x in job["mine"]])
                k0 = np.array([x[1] for x in job["mine"]])
                k1 = np.array([x[2] for x in job["mine"]])
                l_T0.append((D[:, anchors[k0, i]] @ Tx[k0, i]).reshape(-1, 4, 4))
                l_T1.append((D[:, anchors[k1, i]] @ Tx[k1, i]).reshape(-1, 4, 4))
                l_arm.append(np.tile(i, len(D)))
                l_q.append(np.tile(a.q[k0, i], (len(D), 1)))
                l_job.append(np.full(len(D) * len(i), j))
        if not m_job and not l_job:
            break
        failed = np.zeros(len(jobs), bool)
        if m_job:
            ok = check.reachable(np.concatenate(m_arm), np.concatenate(m_T), np.concatenate(m_q))
            failed[np.concatenate(m_job)[~ok]] = True
        if l_job:
            ok = check.lines_ok(np.concatenate(l_arm), np.concatenate(l_T0), np.concatenate(l_T1),
                                np.concatenate(l_q))
            failed[np.concatenate(l_job)[~ok]] = True
        for j, job in enumerate(jobs):
            if job["done"]:
                continue
            if failed[j]:
                job["scale"] *= 0.5
            else:
                job["done"] = True
    out = []
    for r, box in enumerate(boxes):
        b = box.copy()
        scales = []
        for job in (jb for jb in jobs if jb["r"] == r):
            sc = job["scale"] if job["done"] else 0.0
            b[job["o"]] = box[job["o"]] * sc
            scales.append(sc)
        out.append((b, scales))
    return out


# --------------------------------------------------------------------------- the stage

class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StoreSummary(_Model):
    path: str
    episodes: int
    steps: int
    bytes: int
    dataset_version: str


class DatasetSummary(_Model):
    schema_: str = Field(SCHEMA, alias="schema")
    task: str
    profile: str
    multiplier: int
    num_points: int
    rollouts_used: list[str]
    rollouts_failed: list[dict] = Field(default_factory=list, description="partition, failing substep, reason")
    rollouts_capped: list[str] = Field(default_factory=list, description="successful but beyond max_rollouts")
    boxes: dict[str, dict[str, list[list[float]]]] = Field(
        default_factory=dict, description="per rollout and object the [dx], [dy] (m), [dyaw] (rad) ranges drawn from")
    reach_scales: dict[str, list[float]] = Field(default_factory=dict)
    plain: StoreSummary
    augmented: StoreSummary
    timings: dict = Field(default_factory=dict, description="wall seconds (not saved)")

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def save(self, out_dir: str | Path) -> Path:
        return atomic_write_text(Path(out_dir) / SUMMARY_FILE,
                                 self.model_dump_json(by_alias=True, indent=1, exclude={"timings"}))

    @classmethod
    def load(cls, path: str | Path) -> "DatasetSummary":
        p = Path(path)
        return cls.model_validate(json.loads((p / SUMMARY_FILE if p.is_dir() else p).read_text()))


def _profile(task: LoadedTask, profile: str | TrainingProfile) -> tuple[str, TrainingProfile]:
    if isinstance(profile, TrainingProfile):
        return "custom", profile
    profiles = task.spec.training.profiles
    if profile not in profiles:
        raise ProliferationError(f"{task.path}: no training profile {profile!r}; the task defines {sorted(profiles)}",
                                 task=task.name, reason="unknown_profile")
    return profile, profiles[profile]


def _load(item) -> tuple[RolloutResult, RolloutArrays | None, Path | None]:
    if isinstance(item, RolloutResult):
        return item, None, None
    folder = Path(item)
    return RolloutResult.load(folder), None, folder


def store_attrs(task: LoadedTask, K: int, mask, num_points: int, augmented: bool, multiplier: int,
                action_anchor: np.ndarray) -> dict:
    spec = task.spec
    return {"schema": layout.SCHEMA, "task": spec.name, "synchronous": bool(spec.synchronous),
            "objects": [o.name for o in spec.objects],
            "instances": {o.name: [i.category for i in o.instances] for o in spec.objects},
            "motion_mask": [list(map(int, m)) for m in mask], "keyframe_count": int(K), "num_points": int(num_points),
            "dense_horizon": layout.DENSE_HORIZON, "augmented": bool(augmented),
            "multiplier": int(multiplier if augmented else 0), "spec_hash": task.spec_hash,
            "action_anchor": np.asarray(action_anchor, np.int64).tolist()}


def build_datasets(task: LoadedTask, rollouts, profile: str | TrainingProfile, out_dir: str | Path) -> DatasetSummary:
    """The augmented_dataset stage (module docstring). rollouts: rollout folders or RolloutResults
    (in any order; the successful ones are used)."""
    spec = task.spec
    t0, c0 = time.perf_counter(), time.process_time()
    name, prof = _profile(task, profile)
    multiplier = spec.augmentation.multiplier if prof.augmentation_multiplier is None else prof.augmentation_multiplier
    P = prof.num_points
    n = len(spec.objects)
    loaded = [_load(r) for r in rollouts]
    for res, _, _ in loaded:
        if res.task != spec.name:
            raise ProliferationError(f"rollout {res.partition} is of task {res.task!r}", task=spec.name,
                                     partition=res.partition, reason="invalid_input")
    rank = {k: i for i, k in enumerate(partition_order(spec))}
    loaded.sort(key=lambda x: rank.get(x[0].partition, len(rank)))
    failed = [{"partition": r.partition, "substep": r.failure.substep if r.failure else None,
               "reason": r.failure.reason if r.failure else "unknown",
               "keyframe": r.failure.keyframe if r.failure else None} for r, _, _ in loaded if not r.success]
    good = [x for x in loaded if x[0].success]
    if not good:
        raise ProliferationError(f"{task.path}: none of the {len(loaded)} rollouts succeeded "
                                 f"({[f['partition'] for f in failed][:5]})", task=spec.name,
                                 reason="no_successful_rollout")
    cap = prof.max_rollouts or len(good)
    used, capped = good[:cap], [x[0].partition for x in good[cap:]]
    ranges: ValidRanges = measure_valid_ranges(task, [x[0] for x in loaded])
    K = used[0][0].keyframe_count
    mask = used[0][0].motion_mask
    for r, _, _ in used:
        if r.keyframe_count != K or [tuple(m) for m in r.motion_mask] != [tuple(m) for m in mask]:
            raise ProliferationError(f"rollout {r.partition} has {r.keyframe_count} keyframes / mask "
                                     f"{r.motion_mask}, others {K} / {mask}; they come from different injected motions",
                                     task=spec.name, partition=r.partition, reason="inconsistent_rollouts")
    preps = []
    for i, (r, _, folder) in enumerate(used):
        preps.append(prepare(i, r, rollout_arrays(r, folder), P, n))
    # the object each action moves with comes from the injected motion, the same in every rollout
    anchor = preps[0].arrays.action_anchor
    for p in preps[1:]:
        if not np.array_equal(p.arrays.action_anchor, anchor):
            raise ProliferationError(f"rollout {p.result.partition} ties its actions to other objects "
                                     f"({p.arrays.action_anchor.tolist()} vs {anchor.tolist()}); they come from "
                                     f"different injected motions", task=spec.name, partition=p.result.partition,
                                     reason="inconsistent_rollouts")
    t_prep, c_prep = time.perf_counter(), time.process_time()

    # per rollout: the displacement box, limited by the arms' reach
    aug = spec.augmentation
    yaw = np.radians(aug.yaw_deg)
    solvers = arm_solvers(task.workcell)
    check = ReachCheck(solvers)
    boxes: dict[str, dict[str, list[list[float]]]] = {}
    scales: dict[str, list[float]] = {}
    draws = []
    full_boxes = []
    for p in preps:
        box = np.zeros((n, 3, 2))
        for j, o in enumerate(spec.objects):
            dx, dy = ranges.objects[o.name].displacement(tuple(p.pivots[j]), aug.translation_m.x, aug.translation_m.y)
            box[j] = [dx, dy, yaw]
        full_boxes.append(box)
    limited = (reach_limited_boxes(preps, full_boxes, check) if multiplier > 0
               else [(b, [1.0] * n) for b in full_boxes])
    for p, (box, sc) in zip(preps, limited):
        boxes[p.result.partition] = {o.name: box[j].round(6).tolist() for j, o in enumerate(spec.objects)}
        scales[p.result.partition] = sc
        rng = stage_rng(spec.name, "augment", p.result.partition, spec.training.seed)
        u = rng.random((multiplier, n, 3))
        draws.append(box[None, :, :, 0] + u * (box[None, :, :, 1] - box[None, :, :, 0]))
    t_reach, c_reach = time.perf_counter(), time.process_time()

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with DatasetWriter(out / layout.PLAIN_STORE, n_episodes=len(preps), keyframes=K, num_points=P, n_objects=n,
                       attrs=store_attrs(task, K, mask, P, False, 0, anchor)) as w:
        for p in preps:
            w.add(episodes(p, np.zeros((1, n, 3))))
    plain = w.info
    t_plain, c_plain = time.perf_counter(), time.process_time()
    if multiplier > 0:
        with DatasetWriter(out / layout.AUGMENTED_STORE, n_episodes=len(preps) * multiplier, keyframes=K,
                           num_points=P, n_objects=n, attrs=store_attrs(task, K, mask, P, True, multiplier, anchor)) as w:
            for p, params in zip(preps, draws):
                w.add(episodes(p, params))
        augmented = w.info
    else:
        raise ProliferationError(f"profile {name!r} has augmentation multiplier 0: nothing to augment",
                                 task=spec.name, reason="no_augmentation")
    t_aug, c_aug = time.perf_counter(), time.process_time()
    ranges.save(out)
    summary = DatasetSummary(
        task=spec.name, profile=name, multiplier=multiplier, num_points=P,
        rollouts_used=[p.result.partition for p in preps], rollouts_failed=failed, rollouts_capped=capped,
        boxes=boxes, reach_scales=scales,
        plain=StoreSummary(path=layout.PLAIN_STORE, episodes=plain.episodes, steps=plain.steps, bytes=plain.bytes,
                           dataset_version=plain.dataset_version),
        augmented=StoreSummary(path=layout.AUGMENTED_STORE, episodes=augmented.episodes, steps=augmented.steps,
                               bytes=augmented.bytes, dataset_version=augmented.dataset_version),
        timings={"prepare_s": t_prep - t0, "reach_s": t_reach - t_prep, "plain_s": t_plain - t_reach,
                 "augment_write_s": t_aug - t_plain, "total_s": time.perf_counter() - t0,
                 # CPU seconds of this process (all its threads), less sensitive to a shared machine
                 "reach_cpu_s": c_reach - c_prep, "augment_write_cpu_s": c_aug - c_plain,
                 "total_cpu_s": time.process_time() - c0})
    summary.save(out)
    return summary


__all__ = ["DatasetSummary", "Prepared", "StoreSummary", "build_datasets", "episodes", "prepare",
           "reach_limited_box", "reach_limited_boxes", "ReachCheck", "store_attrs", "table_transforms", "SUMMARY_FILE"]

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
  IK at the box's corners, seeded from the rollout's own joint solutions, and the straight-line
  moves of a closed gripper still followable; the box is halved until all corners pass). The transform D_o moves the object's points (object and scene
  clouds) and every keypose, proprioceptive pose and dense TCP sample anchored on the object:
  T' = D_o . T, rotation included (a dense sample on a step whose anchor changes blends the two
  transforms with the step's progress).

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
from ..motion.linear import POSITION_STEP_M, ROTATION_STEP_RAD, PoseInterpolator, follow_line
from ..spec.loader import LoadedTask
from ..spec.models import TrainingProfile
from ..world.robot import ARMS
from . import ProliferationError, stage_rng
from .rollout import RolloutArrays, RolloutResult, partition_order, rollout_arrays
from .valid_range import ValidRanges, measure_valid_ranges

SCHEMA = "yoto.dataset_summary/1"
SUMMARY_FILE = "dataset.json"
REACH_HALVINGS = 3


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


def reach_limited_box(prep: Prepared, box: np.ndarray, solvers: dict[str, ArmIK]) -> tuple[np.ndarray, list[float]]:
    """(n, 3, 2) [dx, dy, dyaw] ranges -> the same box scaled per object (by 1, 1/2, 1/4, 1/8 or
    0) until, at all 8 corners, every executed keypose anchored on the object has an IK solution
    (seeded from the rollout's own) and every straight-line move of a closed gripper touching
    such a keypose can still be followed -- what the executor needs to replay the keyposes (a
    rotated grasp can leave a carried move no straight path within the joint limits). Lines the
    rollout itself could not follow straight (the executor took a joint move) are not asked for.
    Returns the box and the scales used."""
    a = prep.arrays
    n = box.shape[0]
    out = box.copy()
    scales = []
    anchors = a.action_anchor
    T_exec = np.where(a.flipped[..., None, None].astype(bool), a.keyposes @ FLIP_Z, a.keyposes)
    lines = [(i, k0, k1) for i, k0, k1 in _held_lines(a)
             if _line_ok(solvers[ARMS[i]], T_exec[k0, i], T_exec[k1, i], a.q[k0, i])]
    for o in range(n):
        members = [(k, i) for k in range(a.keyposes.shape[0]) for i in range(2)
                   if np.isfinite(a.q[k, i]).all() and anchors[k, i] == o]
        mine = [ln for ln in lines if anchors[ln[1], ln[0]] == o or anchors[ln[2], ln[0]] == o]
        scale = 1.0
        for _ in range(REACH_HALVINGS + 1):
            b = box[o] * scale
            if not (members or mine) or not np.any(b):
                break
            corners = np.array(np.meshgrid(b[0], b[1], b[2], indexing="ij")).reshape(3, -1).T   # (8, 3)
            params = np.zeros((len(corners), n, 3))
            params[:, o] = corners
            D = table_transforms(params, prep.pivots)                                          # (8, n+1, 4, 4)
            ok = all(len(_solutions(solvers[ARMS[i]], Dc[anchors[k, i]] @ T_exec[k, i], a.q[k, i])) > 0
                     for k, i in members for Dc in D)
            ok = ok and all(_line_ok(solvers[ARMS[i]], Dc[anchors[k0, i]] @ T_exec[k0, i],
                                     Dc[anchors[k1, i]] @ T_exec[k1, i], a.q[k0, i])
                            for i, k0, k1 in mine for Dc in D)
            if ok:
                break
            scale *= 0.5
        else:
            scale = 0.0
        out[o] = box[o] * scale
        scales.append(scale)
    return out, scales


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


def store_attrs(task: LoadedTask, K: int, mask, num_points: int, augmented: bool, multiplier: int) -> dict:
    spec = task.spec
    return {"schema": layout.SCHEMA, "task": spec.name, "synchronous": bool(spec.synchronous),
            "objects": [o.name for o in spec.objects],
            "instances": {o.name: [i.category for i in o.instances] for o in spec.objects},
            "motion_mask": [list(map(int, m)) for m in mask], "keyframe_count": int(K), "num_points": int(num_points),
            "dense_horizon": layout.DENSE_HORIZON, "augmented": bool(augmented),
            "multiplier": int(multiplier if augmented else 0), "spec_hash": task.spec_hash}


def build_datasets(task: LoadedTask, rollouts, profile: str | TrainingProfile, out_dir: str | Path) -> DatasetSummary:
    """The augmented_dataset stage (module docstring). rollouts: rollout folders or RolloutResults
    (in any order; the successful ones are used)."""
    spec = task.spec
    t0 = time.perf_counter()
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
    t_prep = time.perf_counter()

    # per rollout: the displacement box, limited by the arms' reach
    aug = spec.augmentation
    yaw = np.radians(aug.yaw_deg)
    solvers = arm_solvers(task.workcell)
    boxes: dict[str, dict[str, list[list[float]]]] = {}
    scales: dict[str, list[float]] = {}
    draws = []
    for p in preps:
        box = np.zeros((n, 3, 2))
        for j, o in enumerate(spec.objects):
            dx, dy = ranges.objects[o.name].displacement(tuple(p.pivots[j]), aug.translation_m.x, aug.translation_m.y)
            box[j] = [dx, dy, yaw]
        if multiplier > 0:
            box, sc = reach_limited_box(p, box, solvers)
        else:
            sc = [1.0] * n
        boxes[p.result.partition] = {o.name: box[j].round(6).tolist() for j, o in enumerate(spec.objects)}
        scales[p.result.partition] = sc
        rng = stage_rng(spec.name, "augment", p.result.partition, spec.training.seed)
        u = rng.random((multiplier, n, 3))
        draws.append(box[None, :, :, 0] + u * (box[None, :, :, 1] - box[None, :, :, 0]))
    t_reach = time.perf_counter()

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with DatasetWriter(out / layout.PLAIN_STORE, n_episodes=len(preps), keyframes=K, num_points=P, n_objects=n,
                       attrs=store_attrs(task, K, mask, P, False, 0)) as w:
        for p in preps:
            w.add(episodes(p, np.zeros((1, n, 3))))
    plain = w.info
    t_plain = time.perf_counter()
    if multiplier > 0:
        with DatasetWriter(out / layout.AUGMENTED_STORE, n_episodes=len(preps) * multiplier, keyframes=K,
                           num_points=P, n_objects=n, attrs=store_attrs(task, K, mask, P, True, multiplier)) as w:
            for p, params in zip(preps, draws):
                w.add(episodes(p, params))
        augmented = w.info
    else:
        raise ProliferationError(f"profile {name!r} has augmentation multiplier 0: nothing to augment",
                                 task=spec.name, reason="no_augmentation")
    t_aug = time.perf_counter()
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
                 "augment_write_s": t_aug - t_plain, "total_s": time.perf_counter() - t0})
    summary.save(out)
    return summary


__all__ = ["DatasetSummary", "Prepared", "StoreSummary", "build_datasets", "episodes", "prepare",
           "reach_limited_box", "store_attrs", "table_transforms", "SUMMARY_FILE"]

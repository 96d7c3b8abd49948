"""Success predicates of the task DSL (spec/models.py), evaluated on MuJoCo state.

    tracker = SubstepTracker(scene, data)      # on the fresh t=0 state: records the initial poses
    result = tracker.evaluate(substep, data)   # or a predicate model; -> PredicateResult
    completed, length = score_substeps([r.passed for r in results])

A predicate's `object` names an object ("drawer") or one of its frames ("lid_box/lid"): poses are
then those of that frame's site, contacts those of the part carrying it (see world/state.py).
Every result says what was measured against what it needed, e.g.
"drawer/slide moved 0.142 m >= 0.1".
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Sequence

import mujoco
import numpy as np

from ..spec.models import (AllPredicate, ContactPredicate, GraspedPredicate, InRegionPredicate,
                           JointPredicate, LiftedPredicate, NearPredicate, NotPredicate,
                           OrientationPredicate, ParticlesInPredicate, StillPredicate, Substep)
from . import state
from .state import StateError

if TYPE_CHECKING:
    from .scene import Scene

__all__ = ["PredicateResult", "contact_goals", "SubstepTracker", "SubstepScore", "score_substeps", "substep_mask",
           "StateError"]


@dataclass(frozen=True)
class PredicateResult:
    passed: bool
    detail: str

    def __bool__(self) -> bool:
        return self.passed


class SubstepScore(NamedTuple):
    passed_count: int      # substeps completed in order: each counts only if all earlier ones passed
    average_length: float  # this trial's contribution to the CALVIN average length (= passed_count)


def contact_goals(substeps) -> dict[int, dict[str, str]]:
    """Per keyframe index (0-based) and arm, the object or part the arm's gripper must touch when
    that keyframe ends a substep: the substep's success asks for contact (directly or inside an
    "all"; a contact under "not" asks for the opposite and is skipped)."""
    out: dict[int, dict[str, str]] = {}

    def visit(p, k: int) -> None:
        if isinstance(p, ContactPredicate):
            out.setdefault(k, {})[p.arm] = p.object
        elif isinstance(p, AllPredicate):
            for q in p.of:
                visit(q, k)

    for sub in substeps:
        visit(sub.success, sub.end_keyframe - 1)
    return out


def score_substeps(results: Sequence[bool]) -> SubstepScore:
    """CALVIN-style scoring of one trial: the length of the run of passed substeps from the first."""
    count = 0
    for ok in results:
        if not ok:
            break
        count += 1
    return SubstepScore(count, float(count))


def substep_mask(results: Sequence[bool]) -> list[bool]:
    """Per substep, whether it counts (it and every earlier one passed): averaged over trials it
    gives the paper's per-substep success columns, the last one being the success rate."""
    n = score_substeps(results).passed_count
    return [i < n for i in range(len(results))]


def _rotation_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in np.asarray(v, float)) + "]"


def _bounds(lo: float | None, hi: float | None, unit: str) -> str:
    if lo is not None and hi is not None:
        return f"in [{lo:g}, {hi:g}] {unit}"
    return f">= {lo:g} {unit}" if lo is not None else f"<= {hi:g} {unit}"


class SubstepTracker:
    """Evaluates predicates against the state recorded when it was made (t = 0): lifted and still
    compare with the frames' initial poses, relative joint predicates with the initial joint values.
    Construct it on forward-computed data (Scene.make_data does mj_forward)."""

    def __init__(self, scene: "Scene", data: mujoco.MjData):
        self.scene = scene
        self.model = scene.model
        self.initial_frames = {f: state.frame_pose(self.model, data, f)
                               for f in state.object_names(self.model) + state.object_frames(self.model)}
        self.initial_joints = {j: state.joint_value(self.model, data, j) for j in state.object_joints(self.model)}

    # ------------------------------------------------------------------ helpers
    def _initial(self, frame: str) -> np.ndarray:
        if frame not in self.initial_frames:
            raise StateError(f"no frame {frame!r} was recorded at t=0; expected an object or one of "
                             f"{sorted(self.initial_frames)[:12]}...")
        return self.initial_frames[frame]

    def _pose(self, data: mujoco.MjData, frame: str) -> np.ndarray:
        return state.frame_pose(self.model, data, frame)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, item, data: mujoco.MjData) -> PredicateResult:
        """Evaluate a Substep (its success predicate) or a predicate model on the current data."""
        pred = item.success if isinstance(item, Substep) else item
        handler = getattr(self, f"_eval_{pred.type}", None)
        if handler is None:
            raise StateError(f"no evaluator for predicate type {pred.type!r}")
        result = handler(pred, data)
        if isinstance(item, Substep):
            return PredicateResult(result.passed, f"substep {item.name!r}: {result.detail}")
        return result

    def evaluate_all(self, substeps: Sequence[Substep], data: mujoco.MjData) -> list[PredicateResult]:
        return [self.evaluate(s, data) for s in substeps]

    def _eval_joint(self, p: JointPredicate, data) -> PredicateResult:
        joint = f"{p.object}/{p.joint}"
        value = state.joint_value(self.model, data, joint)
        unit = state.joint_unit(self.model, joint)
        if p.relative:
            value -= self.initial_joints[joint]
        ok = (p.min is None or value >= p.min) and (p.max is None or value <= p.max)
        verb = "moved" if p.relative else "is at"
        return PredicateResult(ok, f"{joint} {verb} {value:.3f} {unit}, needs {_bounds(p.min, p.max, unit)}")

    def _eval_in_region(self, p: InRegionPredicate, data) -> PredicateResult:
        point = self._pose(data, p.object)[:3, 3]
        T_ref = self._pose(data, p.ref)
        local = T_ref[:3, :3].T @ (point - T_ref[:3, 3])
        lo, hi = np.asarray(p.min), np.asarray(p.max)
        outside = [f"{'xyz'[i]}={local[i]:.3f} not in [{lo[i]:g}, {hi[i]:g}]" for i in range(3)
                   if not lo[i] <= local[i] <= hi[i]]
        where = f"{p.object} at {_vec(local)} in {p.ref}"
        if outside:
            return PredicateResult(False, f"{where}: outside ({'; '.join(outside)})")
        return PredicateResult(True, f"{where}: inside [{_vec(lo)}, {_vec(hi)}]")

    def _eval_lifted(self, p: LiftedPredicate, data) -> PredicateResult:
        rise = float(self._pose(data, p.object)[2, 3] - self._initial(p.object)[2, 3])
        ok = rise >= p.min_height_m
        return PredicateResult(ok, f"{p.object} rose {rise:.3f} m, needs >= {p.min_height_m:g} m")

    def _eval_near(self, p: NearPredicate, data) -> PredicateResult:
        delta = self._pose(data, p.object)[:3, 3] - self._pose(data, p.to)[:3, 3]
        if p.axes == "xy":
            delta = delta[:2]
        dist = float(np.linalg.norm(delta))
        ok = dist <= p.max_distance_m
        return PredicateResult(ok, f"{p.object} is {dist:.3f} m from {p.to} ({p.axes}), needs <= {p.max_distance_m:g} m")

    def _eval_particles_in(self, p: ParticlesInPredicate, data) -> PredicateResult:
        pts = state.particle_positions(self.scene, data, p.object)
        if len(pts) == 0:
            raise StateError(f"object {p.object!r} has no particle bodies to count")
        spec = state.container_of(self.scene, p.container)
        inside = int(state.points_in_container(self.model, data, spec, pts).sum())
        frac = inside / len(pts)
        ok = frac >= p.min_fraction
        return PredicateResult(ok, f"{inside}/{len(pts)} particles of {p.object} in {p.container} "
                                   f"({frac:.2f}), needs >= {p.min_fraction:g}")

    def _eval_grasped(self, p: GraspedPredicate, data) -> PredicateResult:
        pads = state.pad_contacts(self.scene, data, p.arm, p.object)
        ok = pads == set(state.PADS)
        touched = ", ".join(sorted(pads)) or "no pad"
        return PredicateResult(ok, f"arm {p.arm}: {touched} touching {p.object}, needs both pads")

    def _eval_contact(self, p: ContactPredicate, data) -> PredicateResult:
        parts = state.gripper_contacts(self.scene, data, p.arm, p.object)
        ok = bool(parts)
        touched = ", ".join(sorted(parts)) or "nothing of the gripper"
        return PredicateResult(ok, f"arm {p.arm}: {touched} touching {p.object}, needs any gripper contact")

    def _eval_still(self, p: StillPredicate, data) -> PredicateResult:
        T0, T = self._initial(p.object), self._pose(data, p.object)
        moved = float(np.linalg.norm(T[:3, 3] - T0[:3, 3]))
        turned = _rotation_deg(T0[:3, :3].T @ T[:3, :3])
        ok = moved <= p.max_translation_m and turned <= p.max_rotation_deg
        return PredicateResult(ok, f"{p.object} moved {moved:.3f} m and turned {turned:.1f} deg since t=0, "
                                   f"needs <= {p.max_translation_m:g} m and <= {p.max_rotation_deg:g} deg")

    def _eval_orientation(self, p: OrientationPredicate, data) -> PredicateResult:
        axis, target = np.asarray(p.axis, float), np.asarray(p.target, float)
        if np.linalg.norm(axis) < 1e-9 or np.linalg.norm(target) < 1e-9:
            raise StateError(f"orientation predicate on {p.object!r}: axis and target must be non-zero")
        world = self._pose(data, p.object)[:3, :3] @ (axis / np.linalg.norm(axis))
        target = target / np.linalg.norm(target)
        angle = float(np.degrees(np.arccos(np.clip(world @ target, -1.0, 1.0))))
        ok = angle <= p.tolerance_deg
        return PredicateResult(ok, f"{p.object} axis {_vec(p.axis)} points {_vec(world)}, {angle:.1f} deg from "
                                   f"{_vec(target)}, needs <= {p.tolerance_deg:g} deg")

    def _eval_all(self, p: AllPredicate, data) -> PredicateResult:
        parts = [self.evaluate(q, data) for q in p.of]
        ok = all(r.passed for r in parts)
        return PredicateResult(ok, "all(" + "; ".join(f"{'ok' if r.passed else 'FAIL'}: {r.detail}"
                                                      for r in parts) + ")")

    def _eval_not(self, p: NotPredicate, data) -> PredicateResult:
        inner = self.evaluate(p.of, data)
        return PredicateResult(not inner.passed, f"not({inner.detail})")

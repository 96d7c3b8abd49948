"""The evaluation protocol (paper Sec. V metrics): which trials a method runs, where the objects stand.

Trials:

- in-distribution ("id"): every combination of one instance per object among the instances that
  are not held out, trials_per_combination times each (the profile's eval_trials_per_combination
  overrides the spec's evaluation.trials_per_combination; paper: 2 per pair for pull drawer = 54,
  5 per object for uncover lid = 25);
- out-of-distribution ("ood", only when some object holds instances out): every combination in
  which each object that has held-out instances takes one of them (an object without any takes
  any of its instances), trials x evaluation.ood_trial_multiplier each (paper Table VI: the
  held-out pair of pull drawer 2 x 4 = 8, the held-out lid 5 x 4 = 20). Combinations that mix a
  held-out instance with a seen one of another held-out object are neither (the paper has none).

Placements: each object's (x, y) is drawn uniformly inside its valid area
(placement.objects[o].valid_area), its yaw uniformly in the teaching yaw + augmentation.yaw_deg.
A draw is rejected when it lies within EXCLUDE_RADIUS_M of any grid position of that object (the
auto-rollout placements the training data were recorded at, and the teaching pose): so no trial
replays a training placement exactly. The augmented episodes cover a continuum around the grid and
cannot be excluded; the trials test placements the robot never executed. A draw is also rejected
when two objects' footprints (half their largest horizontal size) would overlap.

Every draw comes from stage_rng(task, "eval", partition, seed) with the method as partition and
evaluation.seed as seed (the brief's (task, "eval", method, seed)); trials are drawn in order,
in-distribution first, so the same spec, method and seed give the same trials.
"""
from __future__ import annotations

import itertools
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ..proliferate import stage_rng
from ..spec.models import Instance, Pose2D, TaskSpec, TrainingProfile
from . import EvaluationError

EXCLUDE_RADIUS_M = 0.01     # a trial placement this close to a rollout grid position is rejected
MAX_DRAWS = 2000            # rejection-sampling attempts per trial before giving up
Split = Literal["id", "ood"]


class TrialSpec(BaseModel):
    """One planned trial: which instances stand where, and the policy's sampling seed."""
    model_config = ConfigDict(extra="forbid", frozen=True)
    index: int = Field(description="0-based, in-distribution trials first")
    split: Split
    instances: dict[str, str]
    poses: dict[str, tuple[float, float, float]] = Field(description="object -> (x, y, yaw_deg) on the table")
    plan_seed: int = Field(description="seed of the policy's diffusion noise for this trial")

    def pose2d(self) -> dict[str, Pose2D]:
        return {n: Pose2D(xy=(p[0], p[1]), yaw_deg=p[2]) for n, p in self.poses.items()}


def trials_per_combination(spec: TaskSpec, profile: str | TrainingProfile | None) -> int:
    prof = spec.training.profiles.get(profile) if isinstance(profile, str) else profile
    if isinstance(profile, str) and prof is None:
        raise EvaluationError(f"profile {profile!r} is not one of training.profiles ({sorted(spec.training.profiles)})",
                              task=spec.name, reason="unknown_profile")
    if prof is not None and prof.eval_trials_per_combination is not None:
        return int(prof.eval_trials_per_combination)
    return int(spec.evaluation.trials_per_combination)


def combinations(spec: TaskSpec, split: Split) -> list[dict[str, str]]:
    """Instance combinations (object -> category, spec order) of a split (module docstring)."""
    names = [o.name for o in spec.objects]
    if split == "id":
        choices = [[i.category for i in o.instances if i.category not in o.held_out] for o in spec.objects]
    else:
        if not any(o.held_out for o in spec.objects):
            return []
        choices = [list(o.held_out) if o.held_out else [i.category for i in o.instances] for o in spec.objects]
    return [dict(zip(names, c)) for c in itertools.product(*choices)]


def footprint_radius(inst: Instance) -> float:
    """Half the largest horizontal size (m): cuboids L x W x H, cylinders H x D."""
    s = [v / 100.0 for v in inst.size_cm]
    return 0.5 * (max(s[0], s[1]) if len(s) == 3 else s[1])


def training_positions(spec: TaskSpec, obj: str) -> np.ndarray:
    """(n, 2) table positions the object stood at for the teaching and the auto-rollouts."""
    p = spec.placement.objects[obj]
    return np.array([p.teach.xy] + [g.xy for g in p.grid], float)


def draw_poses(spec: TaskSpec, instances: dict[str, str], rng: np.random.Generator,
               where: str = "") -> dict[str, tuple[float, float, float]]:
    """One placement of every object (module docstring), by rejection sampling."""
    yaw_lo, yaw_hi = spec.augmentation.yaw_deg
    radii = {o.name: footprint_radius(next(i for i in o.instances if i.category == instances[o.name]))
             for o in spec.objects}
    for _ in range(MAX_DRAWS):
        poses: dict[str, tuple[float, float, float]] = {}
        ok = True
        for o in spec.objects:
            place = spec.placement.objects[o.name]
            a = place.valid_area
            xy = np.array([rng.uniform(a.x[0], a.x[1]), rng.uniform(a.y[0], a.y[1])])
            yaw = float(place.teach.yaw_deg + rng.uniform(yaw_lo, yaw_hi))
            if np.min(np.linalg.norm(training_positions(spec, o.name) - xy, axis=1)) < EXCLUDE_RADIUS_M:
                ok = False
            for n, q in poses.items():
                if np.hypot(q[0] - xy[0], q[1] - xy[1]) < radii[n] + radii[o.name]:
                    ok = False
            poses[o.name] = (round(float(xy[0]), 6), round(float(xy[1]), 6), round(yaw, 4))
        if ok:
            return poses
    raise EvaluationError(f"{where}: no placement found in {MAX_DRAWS} draws that keeps {EXCLUDE_RADIUS_M} m "
                          f"from every grid position and the objects apart; widen placement.*.valid_area",
                          task=spec.name, reason="no_placement")


def plan_trials(spec: TaskSpec, profile: str | TrainingProfile | None, partition: str,
                seed: int | None = None, splits: tuple[Split, ...] = ("id", "ood")) -> list[TrialSpec]:
    """Every trial of one method (partition: the method / checkpoint key), in order."""
    n = trials_per_combination(spec, profile)
    s = spec.evaluation.seed if seed is None else int(seed)
    rng = stage_rng(spec.name, "eval", partition, s)
    out: list[TrialSpec] = []
    for split in splits:
        reps = n if split == "id" else n * spec.evaluation.ood_trial_multiplier
        for combo in combinations(spec, split):
            for _ in range(reps):
                poses = draw_poses(spec, combo, rng, where=f"trial {len(out)} ({split})")
                out.append(TrialSpec(index=len(out), split=split, instances=combo, poses=poses,
                                     plan_seed=int(rng.integers(0, 2**31 - 1))))
    return out


__all__ = ["EXCLUDE_RADIUS_M", "TrialSpec", "combinations", "draw_poses", "plan_trials", "training_positions",
           "trials_per_combination"]

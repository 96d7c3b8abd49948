"""Closed-loop evaluation throughput: trials per minute for one task and method on the quick profile.

    python benchmarks/evaluate.py [--task uncover_lid] [--method bidp] [--trials N] [--full N] [--out DIR]

Builds what the evaluation needs the way the pipeline does, on the quick profile: the teaching
reference injected and replayed, the profile's max_rollouts auto-rollouts, the datasets stage,
the method trained for the profile's epochs. Then it times

1. evaluate(): the quick protocol's trials (or the first --trials) of the trained checkpoint, end
   to end (scene, stereo observation through the perception code, policy plan, execution with IK /
   ruckig / collision checks, CALVIN scoring, videos, the report files). A quick-profile policy
   mostly fails early, so these trials are short;
2. full-length trials: --full trials whose plan is the teaching carried to the trial's placement
   (the rollout's keypose edit), so every substep is executed: the upper bound of a trial's cost.

torch runs on 1 thread (the machine has 2 cores shared with other work).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402


class TeachingPlan:
    """A plan that is right: the teaching keyposes carried to the trial scene (rollout edit)."""

    def __init__(self, task, motion, trial, num_points: int):
        from yoto_pipeline.dataset.writer import poses_to_actions
        from yoto_pipeline.motion.keyposes import scene_frames
        from yoto_pipeline.proliferate.rollout import edit_keyposes, frame_edits
        from yoto_pipeline.world.robot import ARMS
        from yoto_pipeline.world.scene import build_scene

        self.observation, self.num_points = "object", num_points
        P = edit_keyposes(motion, frame_edits(motion, scene_frames(build_scene(task, trial.instances, trial.pose2d()))))
        grip = np.array([[kp[a].grip == "closed" for a in ARMS] for kp in motion.keyposes])
        self.paired = np.stack([poses_to_actions(P[:, i], grip[:, i]) for i in range(2)], axis=1)

    def plan(self, cloud, state, seed=0, labels=None):
        from yoto_pipeline.policy.inference import PolicyPlan
        return PolicyPlan(self.paired, {}, self.paired, "keyframes", "paired")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="uncover_lid")
    ap.add_argument("--method", default="bidp")
    ap.add_argument("--trials", type=int, default=None, help="first N trials of the protocol (default: all)")
    ap.add_argument("--full", type=int, default=4, help="full-length trials with a right plan")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()

    import torch
    torch.set_num_threads(1)
    from yoto_pipeline.evaluate import evaluate
    from yoto_pipeline.evaluate.protocol import plan_trials
    from yoto_pipeline.evaluate.trial import run_trial
    from yoto_pipeline.policy import train
    from yoto_pipeline.proliferate.augment import build_datasets
    from yoto_pipeline.proliferate.inject import inject
    from yoto_pipeline.proliferate.reference import reference_keyframes
    from yoto_pipeline.proliferate.rollout import run_rollout, select_partitions
    from yoto_pipeline.spec import load_task

    path = Path(args.task)
    task = load_task(path if path.suffix == ".yaml" else REPO / "task_specs" / f"{args.task}.yaml")
    prof = task.spec.training.profiles["quick"]
    work = args.out or Path(tempfile.mkdtemp(prefix="bench_eval_"))
    t0 = time.perf_counter()
    motion = inject(task, reference_keyframes(task), None, video=False)
    keys = select_partitions(task.spec, prof.max_rollouts)
    folders = []
    for i, k in enumerate(keys):
        run_rollout(task, motion, k, work / f"rollout_{i}", video=False)
        folders.append(work / f"rollout_{i}")
    build_datasets(task, folders, "quick", work / "dataset")
    summary = train(work / "dataset", task, args.method, "quick", work / "checkpoint", resume=False)
    prep_s = time.perf_counter() - t0

    t1 = time.perf_counter()
    rep = evaluate(task, {args.method: work / "checkpoint"}, "quick", work / "eval", injected=motion,
                   max_trials=args.trials)
    eval_s = time.perf_counter() - t1
    m = rep.methods[args.method]
    n = sum(s.n for s in m.splits.values())

    trials = plan_trials(task.spec, "quick", "benchmark_full")[:args.full]
    t2 = time.perf_counter()
    full = [run_trial(task, motion, TeachingPlan(task, motion, tr, prof.num_points), tr)[0] for tr in trials]
    full_s = time.perf_counter() - t2

    print(f"## Closed-loop evaluation throughput ({task.name}, {args.method}, quick profile)\n")
    print(f"{platform.processor() or platform.machine()}, torch threads 1; preparation (inject, "
          f"{len(keys)} rollouts, datasets, {summary.step} training steps) {prep_s:.1f} s\n")
    print("| trials | kind | wall s | trials/min | mean length | successes |")
    print("|---|---|---|---|---|---|")
    lengths = [t.length for s in m.splits.values() for t in s.trials]
    print(f"| {n} | evaluate() of the quick checkpoint (report, videos included) | {eval_s:.1f} | "
          f"{60 * n / eval_s:.1f} | {np.mean(lengths):.2f}/{len(rep.substeps)} | "
          f"{sum(s.successes for s in m.splits.values())} |")
    if full:
        print(f"| {len(full)} | full-length trials (the teaching carried to the placement) | {full_s:.1f} | "
              f"{60 * len(full) / full_s:.1f} | {np.mean([t.length for t in full]):.2f}/{len(rep.substeps)} | "
              f"{sum(t.success for t in full)} |")
    causes = {f"{sp}/{k}": v for sp, s in m.splits.items() for k, v in s.failure_reasons.items()}
    print(f"\nfailure causes of the quick checkpoint: {causes}; report: {work / 'eval'}")


if __name__ == "__main__":
    main()

"""Closed-loop trials in the simulator on tests/fixtures/pick_box.yaml.

- The execution path itself: a plan that is right (the teaching keyposes carried to the trial's
  placement, the rollout's keypose edit) passes every substep; a plan whose first keypose sits in
  the table fails at the first substep with the executor's cause, keyframe and arm. The two
  stand-ins compute their plans from the trial's scene; they stand in for a policy only to
  test the trial machinery apart from training quality. The same for dense plans (DP3): the TCP
  trajectory a rollout at the trial's placement executed, resampled as the dataset stores it,
  passes; sunk into the table it fails.
- End to end (slow): a tiny BiDP trained here on real rollouts of the fixture, evaluated for the
  protocol's 2 trials: report files, every failed trial with a cause, and the same bytes twice.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.dataset.writer import poses_to_actions
from yoto_pipeline.evaluate.protocol import plan_trials
from yoto_pipeline.evaluate.trial import run_trial
from yoto_pipeline.motion.keyposes import scene_frames
from yoto_pipeline.policy.inference import PolicyPlan
from yoto_pipeline.proliferate.inject import inject
from yoto_pipeline.proliferate.reference import reference_keyframes
from yoto_pipeline.proliferate.rollout import edit_keyposes, frame_edits
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.robot import ARMS
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pick_box.yaml"
TASK = load_task(FIXTURE)


@pytest.fixture(scope="module")
def motion():
    return inject(TASK, reference_keyframes(TASK), None, video=False)


class EditedTeaching:
    """Plans the teaching keyposes carried to the trial scene (the auto-rollout's edit), optionally
    with keyframe 0 of the left arm pushed `sink_m` down."""
    observation, num_points = "object", 64

    def __init__(self, motion, trial, sink_m: float = 0.0):
        scene = build_scene(TASK, trial.instances, trial.pose2d())
        P = edit_keyposes(motion, frame_edits(motion, scene_frames(scene)))
        P[0, 0, 2, 3] -= sink_m
        grip = np.array([[kp[a].grip == "closed" for a in ARMS] for kp in motion.keyposes])
        self.paired = np.stack([poses_to_actions(P[:, i], grip[:, i]) for i in range(2)], axis=1)
        self.calls = []

    def plan(self, cloud, state, seed=0, labels=None):
        self.calls.append((np.asarray(cloud).shape, np.asarray(state).shape, seed))
        return PolicyPlan(paired=self.paired, per_arm={}, sequence=self.paired, kind="keyframes",
                          arrangement="paired")


class ExecutedTrajectory:
    """Plans the dense trajectory an auto-rollout at the trial's placement executed (H steps, the
    layout of meta/dense_action), optionally with the left arm's whole path `sink_m` lower."""
    observation, num_points = "object", 64

    def __init__(self, motion, trial, sink_m: float = 0.0):
        from yoto_pipeline.proliferate.rollout import execute_rollout, rollout_arrays

        rollout = execute_rollout(TASK, motion, trial.instances, trial.pose2d(), None, video=False)
        assert rollout.success
        arrays = rollout_arrays(rollout)
        P = arrays.dense_poses.copy()
        P[:, 0, 2, 3] -= sink_m
        self.paired = np.stack([poses_to_actions(P[:, i], arrays.dense_grip[:, i]) for i in range(2)], axis=1)

    def plan(self, cloud, state, seed=0, labels=None):
        return PolicyPlan(paired=self.paired, per_arm={}, sequence=self.paired, kind="dense", arrangement="paired")


def test_a_dense_plan_runs_as_waypoints_and_is_scored_in_order(motion):
    trial = plan_trials(TASK.spec, "quick", "stand_in")[0]
    good = ExecutedTrajectory(motion, trial)
    assert good.paired.shape == (64, 2, 7)
    res, _ = run_trial(TASK, motion, good, trial)
    assert res.success and res.length == 2 and res.failure is None, res
    assert all("after waypoint" in s.detail for s in res.substeps)

    bad = ExecutedTrajectory(motion, trial, sink_m=0.12)
    res, _ = run_trial(TASK, motion, bad, trial)
    assert not res.success and res.length == 0 and res.failure is not None
    assert res.failure.substep == "lift_block" and res.failure.detail
    assert [s.passed for s in res.substeps] == [False, False]


def test_a_right_plan_passes_and_a_wrong_one_fails_with_its_cause(motion):
    trial = plan_trials(TASK.spec, "quick", "stand_in")[0]
    good = EditedTeaching(motion, trial)
    res, video = run_trial(TASK, motion, good, trial, record_video=True)
    assert res.success and res.length == 2 and res.failure is None, res
    assert good.calls == [((64, 3), (26,), trial.plan_seed)]
    assert res.observation_points > 64 and res.sim_s > 0
    assert video is not None and len(video.frames) >= 3
    video.renderer.close()

    bad = EditedTeaching(motion, trial, sink_m=0.12)   # the approach keypose 12 cm lower: into the block/table
    res, _ = run_trial(TASK, motion, bad, trial)
    assert not res.success and res.length == 0
    f = res.failure
    assert f is not None and f.substep == "lift_block" and f.keyframe is not None and f.keyframe <= 2
    assert f.arm == "L" and f.reason in ("collision", "ik_unreachable", "ik_not_converged", "trajectory",
                                         "substep_failed"), f
    assert f.detail
    assert [s.passed for s in res.substeps] == [False, False]


@pytest.mark.slow
def test_end_to_end_tiny_checkpoint_report_is_deterministic(motion, tmp_path):
    import sys

    import torch

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from dataset_fixtures import small_config
    from yoto_pipeline.evaluate import EvalReport, evaluate
    from yoto_pipeline.policy import train
    from yoto_pipeline.policy.factory import method_config
    from yoto_pipeline.proliferate.augment import build_datasets
    from yoto_pipeline.proliferate.rollout import run_rollout
    from yoto_pipeline.spec.models import TrainingProfile

    torch.set_num_threads(1)
    for i, key in enumerate(["g0-0__wood_block-soda_can", "g1-0__wood_block-soda_can"]):
        assert run_rollout(TASK, motion, key, tmp_path / f"r{i}", video=False).success
    prof = TrainingProfile(epochs=40, batch_size=8, num_points=64, learning_rate=1e-3, augmentation_multiplier=4)
    build_datasets(TASK, [tmp_path / "r0", tmp_path / "r1"], prof, tmp_path / "ds")
    cfg = small_config(method_config("bidp", "quick", prof, 0), **{"encoder.hidden": 16, "optim.noise_draws": 2})
    train(tmp_path / "ds", TASK, cfg, "quick", tmp_path / "ckpt", resume=False)

    reports = [evaluate(TASK, {"bidp": tmp_path / "ckpt"}, "quick", tmp_path / f"eval{j}", injected=motion)
               for j in range(2)]
    rep = reports[0]
    s = rep.methods["bidp"].splits["id"]
    assert s.n == TASK.spec.evaluation.trials_per_combination == 2 and "ood" not in rep.methods["bidp"].splits
    assert all(t.success or (t.failure is not None and t.failure.reason and t.failure.substep) for t in s.trials)
    assert s.substep_success == [sum(t.length > i for t in s.trials) for i in range(2)]
    assert rep.methods["bidp"].scale == 4 and rep.videos
    for name in ("eval_report.json", "eval_report.md", "eval_report.html", "stepwise_id.png", *rep.videos):
        assert (tmp_path / "eval0" / name).read_bytes() == (tmp_path / "eval1" / name).read_bytes(), name
    assert EvalReport.load(tmp_path / "eval0") == rep.model_copy(update={"timings": {}})
    assert rep.timings["bidp"]["trials"] == 2

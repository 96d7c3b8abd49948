"""One closed-loop trial: a trained policy drives the two arms from a fresh placement.

run_trial(task, injected, policy, trial) follows the auto-rollout's code path
(proliferate.rollout.execute_rollout) with the policy in place of the edited teaching:

1. build the scene with the trial's instances at its placement (world.scene.build_scene);
2. observe the initial state through the perception code (rollout.observe_initial: rendered
   stereo pair, SGBM, table plane, segmentation) and sample the cloud the policy was trained on
   the way augment.prepare sampled the dataset's: the object-only cloud (policy.observation
   "object") by per-object farthest-point sampling, or the whole-scene cloud ("scene") by FPS per
   object and background, to the policy's num_points;
3. read both arms' 13-d proprioception at the start (dataset.writer.poses_to_states of the TCP
   poses and gripper openings, as the rollout records step 0);
4. plan once (policy.plan: (K, 2, 7) [pos, rotvec, grip], grip >= 0.5 closed) and execute the
   predicted keyposes with IK and ruckig under the motion mask (inject.execute_scored: the
   BimanualExecutor, Eq. 2 split -- an arm executes only the keyframes the injected motion gives
   it), scoring every substep at its end keyframe CALVIN-style (the run stops at the first failed
   substep). A dense plan ((H, 2, 7), DP3 and Table III's dense rows) runs as waypoints on the same
   executor, its substeps scored in order after every waypoint (dense.py). Either way a target
   whose gripper would touch the table is raised until it clears it (motion.table_clearance), as
   the injection and the rollouts do: the same virtual floor for every method.

Which object each executed keypose refers to (the contacts the executor's collision checks accept
as intended: fingers on the object being grasped) is the injected motion's anchor at that keyframe
and arm; it is task structure, the same for every rollout of the training data, not a policy output.

A trial that cannot observe (PerceptionError), plan (PolicyError) or execute (an IK failure, a
collision, a trajectory failure: the executor's Failure, or a MotionError) fails at the substep in
progress, and its TrialFailure names keyframe, arm, reason and detail.
"""
from __future__ import annotations

import numpy as np

from ..dataset.pointcloud import grouped_fps
from ..dataset.writer import poses_to_states
from ..motion.errors import MotionError
from ..motion.executor import BimanualExecutor
from ..motion.keyposes import ArmTarget, BimanualKeyframe, scene_frames
from ..perception.errors import PerceptionError
from ..policy.errors import PolicyError
from ..policy.inference import LoadedPolicy, PolicyPlan
from ..proliferate.inject import InjectedMotion, VideoRecorder, anchor_object, execute_scored, execution_issues
from ..proliferate.rollout import DENSE_EVERY_S, VIDEO_EVERY_S, VIDEO_SIZE, _Recorder, observe_initial
from ..spec.loader import LoadedTask
from ..world.robot import ARMS
from ..world.scene import build_scene
from . import EvaluationError
from .dense import dense_waypoints, execute_dense_scored
from .plans import GRIP_THRESHOLD, action_pose
from .metrics import calvin_length
from .protocol import TrialSpec
from .report import SubstepResult, TrialFailure, TrialResult

def policy_cloud(obs: tuple, observation: str, num_points: int, n_objects: int) -> tuple[np.ndarray, np.ndarray]:
    """The (P, 3) cloud a policy sees, sampled as the dataset's (augment.prepare), and the (P,) object
    index of each of its points (-1 for the scene's table and arms)."""
    obj_pts, obj_lab, scene_pts, scene_lab = obs[:4]
    groups = list(range(n_objects))
    if observation == "object":
        idx = grouped_fps(obj_pts, obj_lab, groups, num_points)
        return np.asarray(obj_pts[idx], np.float32), np.asarray(obj_lab[idx], np.int64)
    if observation == "scene":
        idx = grouped_fps(scene_pts, scene_lab, [-1, *groups], num_points)
        return np.asarray(scene_pts[idx], np.float32), np.asarray(scene_lab[idx], np.int64)
    raise EvaluationError(f"unknown policy observation {observation!r} (object | scene)", reason="invalid_policy")


def initial_state(rec: _Recorder, data) -> np.ndarray:
    """(26,) proprioception of both arms at the start (L then R), as a rollout's step 0."""
    T, opening = rec.tcp_poses(data), rec.openings(data)
    return np.concatenate([poses_to_states(T[i], opening[i]) for i in range(len(ARMS))]).astype(np.float32)


def predicted_keyframes(injected: InjectedMotion, plan: PolicyPlan) -> list[BimanualKeyframe]:
    """The executed sequence of a keyframe plan: per keyframe, targets for the arms of the injected
    motion's Eq. 2 split at the predicted poses and grips, referring to the injected anchors."""
    K = injected.keyframe_count
    if plan.kind != "keyframes":
        raise EvaluationError(f"a {plan.kind} plan is not a keypose sequence; dense plans go through "
                              f"dense.dense_waypoints", reason="unsupported_actions")
    if plan.paired.shape != (K, len(ARMS), 7):
        raise EvaluationError(f"the plan has shape {plan.paired.shape}, the task {K} keyframes x 2 arms x 7",
                              reason="plan_shape")
    out = []
    for k, kp in enumerate(injected.keyposes):
        targets = {}
        for i, a in enumerate(ARMS):
            if kp[a].executed:
                grip = "closed" if plan.paired[k, i, 6] >= GRIP_THRESHOLD else "open"
                targets[a] = ArmTarget(action_pose(plan.paired[k, i]), grip, anchor_object(kp[a].anchor), kp[a].anchor)
        out.append(BimanualKeyframe(k, targets))
    return out


def check_compatible(injected: InjectedMotion, policy: LoadedPolicy, task: str, method: str) -> None:
    mask = tuple(tuple(int(v) for v in m) for m in injected.motion_mask)
    if tuple(policy.layout.motion_mask) != mask:
        raise EvaluationError(f"the policy was trained on motion mask {policy.layout.motion_mask}, the injected "
                              f"motion has {mask}; retrain on this task's dataset", task=task, method=method,
                              reason="mask_mismatch")
    if policy.layout.kind not in ("keyframes", "dense"):
        raise EvaluationError(f"the policy predicts {policy.layout.kind!r} actions; this evaluator executes keypose "
                              f"and dense plans", task=task, method=method, reason="unsupported_actions")
    if injected.task != task:
        raise EvaluationError(f"the injected motion is of task {injected.task!r}", task=task, method=method,
                              reason="invalid_input")


def run_trial(task: LoadedTask, injected: InjectedMotion, policy: LoadedPolicy, trial: TrialSpec, *,
              record_video: bool = False) -> tuple[TrialResult, VideoRecorder | None]:
    """One trial (module docstring). record_video: also return a VideoRecorder holding the left
    camera's frames (1 per simulated second, rollout.VIDEO_SIZE); the caller writes it
    (recorder.write) or discards it (recorder.renderer.close())."""
    spec = task.spec
    names = [o.name for o in spec.objects]
    sub_names = [s.name for s in spec.substeps]
    sub_arms = [s.arm for s in spec.substeps]
    scene = build_scene(task, trial.instances, trial.pose2d())
    data = scene.make_data()
    dt = float(scene.model.opt.timestep)
    dense_every = max(1, int(round(DENSE_EVERY_S / dt)))
    video_every = max(dense_every, int(round(VIDEO_EVERY_S / dt / dense_every)) * dense_every)
    video = VideoRecorder(scene, *VIDEO_SIZE) if record_video else None
    rec = _Recorder(scene, video, video_every)

    def failed_before_execution(reason: str, detail: str, points: int = 0) -> TrialResult:
        subs = [SubstepResult(name=n, arm=a, passed=False, evaluated=False, detail=f"not evaluated: {reason}")
                for n, a in zip(sub_names, sub_arms)]
        return TrialResult(index=trial.index, split=trial.split, instances=trial.instances, poses=trial.poses,
                           plan_seed=trial.plan_seed, success=False, length=0, substeps=subs,
                           failure=TrialFailure(substep=sub_names[0], keyframe=None, arm=None, reason=reason,
                                                detail=detail[:500]),
                           observation_points=points)

    state = initial_state(rec, data)
    try:
        obs = observe_initial(task, scene, data, trial.instances, trial.pose2d())
    except PerceptionError as exc:
        return failed_before_execution("observation", str(exc)), video
    try:
        cloud, labels = policy_cloud(obs, policy.observation, policy.num_points, len(names))
        plan = policy.plan(cloud, state, seed=trial.plan_seed, labels=labels)
        if plan.kind == "dense":
            keyframes = dense_waypoints(injected, plan.paired, scene_frames(scene, data))
        else:
            keyframes = predicted_keyframes(injected, plan)
    except (PolicyError, EvaluationError, ValueError) as exc:
        reason = getattr(exc, "reason", "plan")
        return failed_before_execution("plan" if reason == "error" else reason, str(exc), int(len(obs[0]))), video

    if video is not None:
        video(0, data)   # the start, so that a trial whose first move is refused still shows its scene
    try:
        scored = execute_dense_scored if plan.kind == "dense" else execute_scored
        executor = BimanualExecutor(scene, virtual_floor=True)
        result, substeps = scored(task, scene, keyframes, data, on_frame=rec.on_frame if video else None,
                                  frame_every=dense_every if video else 0, on_keyframe=rec.on_keyframe,
                                  executor=executor)
    except MotionError as exc:
        k = exc.keyframe
        sub = next((s.name for s in spec.substeps if k is None or s.end_keyframe - 1 >= k), sub_names[-1])
        return failed_before_execution(exc.reason, str(exc), int(len(obs[0]))).model_copy(
            update={"failure": TrialFailure(substep=sub, keyframe=k, arm=exc.arm, reason=exc.reason,
                                            detail=str(exc)[:500])}), video
    if video is not None:
        video(-1, data)  # where it stopped
    issues = execution_issues(result, substeps, spec.substeps)
    passed = [s.passed for s in substeps]
    length = calvin_length(passed)
    # a dense plan stops once its last substep passed (dense.py), so it need not complete
    success = length == len(substeps) and (result.completed or plan.kind == "dense")
    failure = None
    if not success:
        first_sub = next((s for s in substeps if not s.passed), None)
        first = issues[0] if issues else None
        failure = TrialFailure(
            substep=first_sub.name if first_sub else None,
            keyframe=first.keyframe if first else (first_sub.end_keyframe - 1 if first_sub else None),
            arm=first.arm if first else None, reason=first.reason if first else "incomplete",
            detail=(first.detail if first else (first_sub.detail if first_sub else "incomplete"))[:500])
    subs = [SubstepResult(name=s.name, arm=a, passed=bool(s.passed), evaluated=bool(s.evaluated), detail=s.detail[:300])
            for s, a in zip(substeps, sub_arms)]
    return TrialResult(index=trial.index, split=trial.split, instances=trial.instances, poses=trial.poses,
                       plan_seed=trial.plan_seed, success=bool(success), length=length, substeps=subs,
                       failure=failure, sim_s=round(float(result.sim_time_s), 4),
                       observation_points=int(len(obs[0]))), video


__all__ = ["GRIP_THRESHOLD", "action_pose", "check_compatible", "initial_state", "policy_cloud", "predicted_keyframes",
           "run_trial"]

"""Action representations: the reorganized (motion-mask) sequence round-trips to paired per-arm
keyposes for asynchronous and synchronous tasks; per-arm split; rotation features."""
import numpy as np
import pytest

from dataset_fixtures import episode, toy_async, toy_sync
from yoto_pipeline.policy.actions import (ARMS, GRIP_CLOSED_OPENING_M, ActionLayout, actions_to_features,
                                          features_to_actions, initial_keyposes)
from yoto_pipeline.policy.errors import PolicyError


def _demo(task, seed=0):
    rng = np.random.default_rng(seed)
    poses = {o: (0.1 * j - 0.1, 0.05 * j, 0.2 * (j + 1)) for j, o in enumerate(task.objects)}
    ep = episode(task, poses, {o: 0 for o in task.objects}, 64, 16, rng)
    return ep["action"].reshape(-1, 2, 7), ep["state"][0]


def test_arms_are_the_robot_arms():
    from yoto_pipeline.world.robot import ARMS as ROBOT_ARMS
    assert ARMS == ROBOT_ARMS


def test_async_reorganized_is_time_ordered_single_arm_actions_and_round_trips():
    task = toy_async()
    paired, state0 = _demo(task)
    lay = ActionLayout("keyframes", "reorganized", task.motion_mask, synchronous=False)
    assert lay.steps == len(task.motion_mask) and lay.groups == 1        # K actions (paper Eq. 2)
    assert lay.slots == tuple((k, m.index(1)) for k, m in enumerate(task.motion_mask))
    seq = lay.encode(paired)
    assert seq.shape == (len(task.motion_mask), 1, 7)
    for s, (k, a) in enumerate(lay.slots):
        np.testing.assert_array_equal(seq[s, 0], paired[k, a])
    back = lay.decode(seq, initial_keyposes(state0))
    np.testing.assert_allclose(back, paired, atol=1e-6)


def test_sync_reorganized_alternates_arms_over_2k_steps_and_round_trips():
    task = toy_sync()
    paired, state0 = _demo(task)
    K = len(task.motion_mask)
    lay = ActionLayout("keyframes", "reorganized", task.motion_mask, synchronous=True)
    assert lay.steps == 2 * K
    assert [a for _, a in lay.slots] == [0, 1] * K
    assert [k for k, _ in lay.slots] == [k for k in range(K) for _ in range(2)]
    back = lay.decode(lay.encode(paired), initial_keyposes(state0))
    np.testing.assert_allclose(back, paired, atol=1e-6)


def test_decode_holds_previous_keypose_and_initial_pose_before_first_move():
    mask = ((0, 1), (1, 0), (0, 1))
    lay = ActionLayout("keyframes", "reorganized", mask, synchronous=False)
    seq = np.arange(3 * 7, dtype=float).reshape(3, 1, 7)
    initial = np.stack([np.full(7, -1.0), np.full(7, -2.0)])
    out = lay.decode(seq, initial)
    np.testing.assert_array_equal(out[0, 0], initial[0])   # L has not moved yet: its initial pose
    np.testing.assert_array_equal(out[0, 1], seq[0, 0])
    np.testing.assert_array_equal(out[1, 0], seq[1, 0])
    np.testing.assert_array_equal(out[1, 1], seq[0, 0])    # R holds its keyframe-0 pose
    np.testing.assert_array_equal(out[2, 0], seq[1, 0])
    np.testing.assert_array_equal(out[2, 1], seq[2, 0])


def test_batched_decode_and_mixed_mask():
    # an asynchronous task with one keyframe where both arms move gets both actions at that keyframe
    mask = ((1, 0), (1, 1), (0, 1))
    lay = ActionLayout("keyframes", "reorganized", mask, synchronous=False)
    assert lay.slots == ((0, 0), (1, 0), (1, 1), (2, 1))
    rng = np.random.default_rng(0)
    paired = rng.normal(size=(5, 3, 2, 7))
    initial = paired[:, 0].copy()
    initial[:, 0] = 0.0
    paired[:, 2, 0] = paired[:, 1, 0]            # L holds at keyframe 2
    back = lay.decode(lay.encode(paired), initial)
    np.testing.assert_allclose(back[:, :, 0], paired[:, :, 0])
    np.testing.assert_allclose(back[:, 1:, 1], paired[:, 1:, 1])
    np.testing.assert_allclose(back[:, 0, 1], initial[:, 1])


def test_paired_and_dense_layouts_are_identity_and_dense_reorganized_is_rejected():
    task = toy_async()
    paired, _ = _demo(task)
    lay = ActionLayout("keyframes", "paired", task.motion_mask, False)
    assert (lay.steps, lay.groups) == (len(task.motion_mask), 2)
    np.testing.assert_array_equal(lay.decode(lay.encode(paired), None), paired)
    dense = ActionLayout("dense", "paired", task.motion_mask, False, dense_horizon=16)
    assert (dense.steps, dense.groups, dense.output_steps) == (16, 2, 16)
    with pytest.raises(PolicyError, match="dense"):
        ActionLayout("dense", "reorganized", task.motion_mask, False, dense_horizon=16)
    with pytest.raises(PolicyError, match="expected paired"):
        lay.encode(paired[:3])


def test_split_per_arm_follows_the_motion_mask():
    task = toy_async()
    paired, _ = _demo(task)
    lay = ActionLayout("keyframes", "reorganized", task.motion_mask, False)
    split = lay.split_per_arm(paired)
    for a, arm in enumerate(ARMS):
        ks = tuple(k for k, m in enumerate(task.motion_mask) if m[a])
        assert split[arm].keyframes == ks
        np.testing.assert_array_equal(split[arm].actions, paired[list(ks), a])
    sync = ActionLayout("keyframes", "reorganized", toy_sync().motion_mask, True)
    p2, _ = _demo(toy_sync())
    assert sync.split_per_arm(p2)["L"].keyframes == tuple(range(len(toy_sync().motion_mask)))


def test_step_features_name_keyframe_and_arm():
    task = toy_async()
    lay = ActionLayout("keyframes", "reorganized", task.motion_mask, False)
    f = lay.step_features()
    assert f.shape == (lay.steps, 4)
    for s, (k, a) in enumerate(lay.slots):
        assert f[s, 1 + a] == 1 and f[s, 2 - a] == 0
        assert f[s, 0] == pytest.approx(k / (len(task.motion_mask) - 1))


def test_rotation_features_round_trip_and_initial_grip():
    rng = np.random.default_rng(1)
    acts = np.concatenate([rng.normal(size=(20, 3)), rng.normal(size=(20, 3)),
                           rng.integers(0, 2, (20, 1))], axis=1)
    acts[:, 3:6] *= np.minimum(1.0, 3.0 / np.linalg.norm(acts[:, 3:6], axis=1, keepdims=True))  # angle < pi
    back = features_to_actions(actions_to_features(acts))
    np.testing.assert_allclose(back, acts, atol=1e-5)
    _, state0 = _demo(toy_async())
    st = state0.copy()
    st[12] = GRIP_CLOSED_OPENING_M / 2          # L nearly shut, R open
    init = initial_keyposes(st)
    assert init[0, 6] == 1 and init[1, 6] == 0
    np.testing.assert_allclose(init[:, :3], st.reshape(2, 13)[:, :3], atol=1e-6)

"""Action representations: paired dual-arm keyposes <-> the sequence a policy predicts.

The store holds paired keyposes (K, 2, 7) per episode: both arms' [pos 3, rotvec 3, grip 1] at
every keyframe, a holding arm repeating its previous keypose. A policy predicts one of:

- "reorganized" keyframes (BiDP, paper Sec. IV-D): the time-ordered single-arm actions selected by
  the motion mask. An asynchronous task yields one action per moving arm and keyframe (K actions
  when exactly one arm moves at each keyframe, paper Eq. 2); a synchronous task drives both arms
  at every keyframe, so its sequence alternates L, R (2K actions). Sequence shape (S, 1, 7).
- "paired" keyframes: both arms at every keyframe, (K, 2, 7) (the vanilla dual-arm form).
- "dense" paired actions: the executed TCP trajectories resampled to H steps, (H, 2, 7).

decode() inverts encode(): an arm without a slot at keyframe k holds its previous keypose; before
its first slot it holds the pose its proprioception reports (initial_keyposes).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from ..dataset.layout import ARM_ACTION_DIM, ARM_STATE_DIM, STATE_DIM
from .errors import PolicyError
from .rotations import columns_to_rotvec, rotvec_to_columns

# The arms in store order; the same tuple as yoto_pipeline.world.robot.ARMS (not imported from there,
# so that the policy layer loads without pinocchio; a test checks they agree).
ARMS = ("L", "R")
ActionKind = Literal["keyframes", "dense"]
Arrangement = Literal["reorganized", "paired"]

# A gripper reported narrower than this at the start of an episode counts as closed (grip 1).
GRIP_CLOSED_OPENING_M = 0.005
# Per-arm network feature: pos 3, first rotation column 3, second column 3, grip 1.
ARM_FEATURE_DIM = 10


@dataclass(frozen=True)
class ArmPlan:
    """One arm's share of a plan (paper Eq. 2): the keyframe indices where it moves and its 7-d
    actions there, in time order."""
    arm: str
    keyframes: tuple[int, ...]
    actions: np.ndarray  # (n, 7) [pos, rotvec, grip]


@dataclass(frozen=True)
class ActionLayout:
    """How the K keyframes of a task (or the H dense steps) map onto a predicted sequence."""
    kind: ActionKind
    arrangement: Arrangement
    motion_mask: tuple[tuple[int, int], ...]
    synchronous: bool
    dense_horizon: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("keyframes", "dense"):
            raise PolicyError(f"action kind must be 'keyframes' or 'dense', got {self.kind!r}")
        if self.arrangement not in ("reorganized", "paired"):
            raise PolicyError(f"arrangement must be 'reorganized' or 'paired', got {self.arrangement!r}")
        if self.kind == "dense" and self.arrangement == "reorganized":
            raise PolicyError("dense actions exist only paired (meta/dense_action is both TCPs' "
                              "trajectory); reorganization applies to sparse keyframes")
        if self.kind == "dense" and self.dense_horizon <= 0:
            raise PolicyError("a dense layout needs dense_horizon > 0")
        if not self.motion_mask:
            raise PolicyError("the motion mask is empty: a task needs at least one keyframe")
        for k, m in enumerate(self.motion_mask):
            if len(m) != 2 or any(v not in (0, 1) for v in m):
                raise PolicyError(f"motion mask keyframe {k}: expected (C^L, C^R) in {{0, 1}}, got {m}")
        if self.kind == "keyframes" and self.arrangement == "reorganized" and not self.slots:
            raise PolicyError("the motion mask moves no arm at any keyframe: nothing to predict")

    # ------------------------------------------------------------------ shape
    @property
    def keyframe_count(self) -> int:
        return len(self.motion_mask)

    @cached_property
    def slots(self) -> tuple[tuple[int, int], ...]:
        """(keyframe, arm index) of each single-arm action of the reorganized sequence."""
        out = []
        for k, mask in enumerate(self.motion_mask):
            for a in range(len(ARMS)):
                if self.synchronous or mask[a]:
                    out.append((k, a))
        return tuple(out)

    @property
    def steps(self) -> int:
        """S: length of the predicted sequence."""
        if self.kind == "dense":
            return self.dense_horizon
        return len(self.slots) if self.arrangement == "reorganized" else self.keyframe_count

    @property
    def groups(self) -> int:
        """G: arms per predicted step (1 reorganized, 2 paired)."""
        return 1 if self.arrangement == "reorganized" else len(ARMS)

    @property
    def output_steps(self) -> int:
        """Length of the decoded paired sequence: K keyposes, or H dense steps."""
        return self.dense_horizon if self.kind == "dense" else self.keyframe_count

    def describe(self) -> str:
        return f"{self.kind}/{self.arrangement}: S={self.steps} x G={self.groups} x 7"

    # ------------------------------------------------------------------ encode / decode
    def encode(self, paired: np.ndarray) -> np.ndarray:
        """(..., N, 2, 7) paired keyposes (N = K) or dense steps (N = H) -> (..., S, G, 7)."""
        paired = np.asarray(paired)
        want = self.output_steps
        if paired.shape[-3:] != (want, len(ARMS), ARM_ACTION_DIM):
            raise PolicyError(f"{self.describe()}: expected paired actions (..., {want}, 2, 7), "
                              f"got {paired.shape}")
        if self.arrangement == "paired":
            return paired.copy()
        ks = np.array([k for k, _ in self.slots])
        arms = np.array([a for _, a in self.slots])
        return paired[..., ks, arms, :][..., :, None, :].copy()

    def decode(self, seq: np.ndarray, initial: np.ndarray) -> np.ndarray:
        """(..., S, G, 7) predicted sequence + (..., 2, 7) initial keyposes -> (..., N, 2, 7) paired."""
        seq = np.asarray(seq)
        if seq.shape[-3:] != (self.steps, self.groups, ARM_ACTION_DIM):
            raise PolicyError(f"{self.describe()}: expected a sequence (..., {self.steps}, "
                              f"{self.groups}, 7), got {seq.shape}")
        if self.arrangement == "paired":
            return seq.copy()
        initial = np.asarray(initial)
        if initial.shape[-2:] != (len(ARMS), ARM_ACTION_DIM):
            raise PolicyError(f"initial keyposes must be (..., 2, 7), got {initial.shape}")
        batch = seq.shape[:-3]
        out = np.empty(batch + (self.keyframe_count, len(ARMS), ARM_ACTION_DIM), dtype=seq.dtype)
        hold = np.broadcast_to(initial, batch + initial.shape[-2:]).astype(seq.dtype).copy()
        by_slot = {slot: s for s, slot in enumerate(self.slots)}
        for k in range(self.keyframe_count):
            for a in range(len(ARMS)):
                s = by_slot.get((k, a))
                if s is not None:
                    hold[..., a, :] = seq[..., s, 0, :]
                out[..., k, a, :] = hold[..., a, :]
        return out

    def split_per_arm(self, paired: np.ndarray) -> dict[str, ArmPlan]:
        """Paired (N, 2, 7) -> each arm's moving keyframes and actions (paper Eq. 2). A synchronous
        task and dense trajectories give every step to both arms."""
        paired = np.asarray(paired)
        if paired.shape != (self.output_steps, len(ARMS), ARM_ACTION_DIM):
            raise PolicyError(f"expected paired actions ({self.output_steps}, 2, 7), got {paired.shape}")
        out = {}
        for a, arm in enumerate(ARMS):
            if self.kind == "dense" or self.synchronous:
                ks = tuple(range(self.output_steps))
            else:
                ks = tuple(k for k, m in enumerate(self.motion_mask) if m[a])
            out[arm] = ArmPlan(arm, ks, paired[list(ks), a, :].copy())
        return out

    def step_anchors(self, action_anchor) -> np.ndarray:
        """(K, 2) object index each paired action moves with (the store's attrs['action_anchor'])
        -> (S, G) the same per predicted step and group; -1 (the world) throughout for dense steps,
        which change object along the way."""
        anchor = np.asarray(action_anchor, dtype=np.int64)
        if anchor.shape != (self.keyframe_count, len(ARMS)):
            raise PolicyError(f"{self.describe()}: action anchors must be ({self.keyframe_count}, 2), got {anchor.shape}")
        if self.kind == "dense":
            return np.full((self.steps, self.groups), -1, np.int64)
        if self.arrangement == "paired":
            return anchor.copy()
        return np.array([[anchor[k, a]] for k, a in self.slots], np.int64)

    # ------------------------------------------------------------------ step descriptors
    def step_features(self) -> np.ndarray:
        """(S, 4) float32 descriptors of each predicted step, fed to the noise predictor beside the
        noisy actions so that it knows which keyframe and arm a step is: [time in [0, 1],
        arm is L, arm is R, 1]. They are invariant, so equivariance is untouched."""
        S = self.steps
        feats = np.zeros((S, 4), dtype=np.float32)
        feats[:, 3] = 1.0
        if self.kind == "keyframes" and self.arrangement == "reorganized":
            K = max(1, self.keyframe_count - 1)
            for s, (k, a) in enumerate(self.slots):
                feats[s, 0] = k / K
                feats[s, 1 + a] = 1.0
        else:
            feats[:, 0] = np.arange(S) / max(1, S - 1)
            feats[:, 1:3] = 1.0
        return feats


# ---------------------------------------------------------------------- per-arm 7-d <-> features

def actions_to_features(actions: np.ndarray) -> np.ndarray:
    """(..., 7) [pos, rotvec, grip] -> (..., 10) [pos, column 1, column 2, grip] (float32)."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape[-1] != ARM_ACTION_DIM:
        raise PolicyError(f"per-arm actions must be 7-d, got shape {actions.shape}")
    out = np.concatenate([actions[..., :3], rotvec_to_columns(actions[..., 3:6]), actions[..., 6:7]], axis=-1)
    return out.astype(np.float32)


def features_to_actions(feats: np.ndarray, binary_grip: bool = True) -> np.ndarray:
    """(..., 10) -> (..., 7): columns orthonormalized to a rotation vector, grip thresholded at 0.5."""
    feats = np.asarray(feats, dtype=np.float64)
    if feats.shape[-1] != ARM_FEATURE_DIM:
        raise PolicyError(f"per-arm features must be 10-d, got shape {feats.shape}")
    grip = feats[..., 9:10]
    if binary_grip:
        grip = (grip >= 0.5).astype(np.float64)
    return np.concatenate([feats[..., :3], columns_to_rotvec(feats[..., 3:9]), grip], axis=-1)


def initial_keyposes(state: np.ndarray) -> np.ndarray:
    """(..., 26) proprioception -> (..., 2, 7) keyposes the arms hold before their first action."""
    state = np.asarray(state, dtype=np.float64)
    if state.shape[-1] != STATE_DIM:
        raise PolicyError(f"proprioception must be {STATE_DIM}-d (L then R, 13 each), got {state.shape}")
    arms = state.reshape(state.shape[:-1] + (len(ARMS), ARM_STATE_DIM))
    pos = arms[..., 0:3]
    rotvec = columns_to_rotvec(arms[..., 3:9])
    grip = (arms[..., 12:13] < GRIP_CLOSED_OPENING_M).astype(np.float64)
    return np.concatenate([pos, rotvec, grip], axis=-1)

"""The training dataset's zarr layout: the contract between proliferation (writer) and policies (reader).

One zarr store (format 2, so zarr-python 2 and 3 both read it) per task and variant, in the
diffusion_policy ReplayBuffer shape: arrays under `data/` share one step axis, `meta/episode_ends`
closes each episode. One episode is one demonstration (a verified rollout, or one geometric
transform of it); its steps are the task's K keyframes in time order.

    data/action              (T, 14) float32  both arms' target keypose at keyframe k, paired:
                                              [L pos 3, L rotvec 3, L grip 1, R pos 3, R rotvec 3, R grip 1];
                                              world frame, TCP convention of the DSL; grip 1 closed, 0 open.
                                              A holding arm repeats its previous keypose.
    data/state               (T, 26) float32  both arms' 13-d proprioception (L then R) at the start of
                                              step k: pos 3, rotation 6 (first two columns of the
                                              matrix), gravity direction in the TCP frame 3, gripper
                                              opening 1 (m)
    data/moved               (T, 2)  uint8    the motion mask (C^L_k, C^R_k)
    data/keyframe            (T,)    int16    k
    meta/episode_ends        (E,)    int64    exclusive end step of each episode
    meta/point_cloud         (E, P, 3) float32 object-only cloud of the initial observation, world frame,
                                              farthest-point sampled to P points
    meta/point_object        (E, P)  int8     which object (index into attrs["objects"]) each point is
    meta/scene_point_cloud   (E, P, 3) float32 whole-scene cloud (table, objects, arms) for the
                                              whole-scene ablation and the DP3/EquiBot baselines
    meta/dense_action        (E, H, 14) float32 both TCPs' executed trajectory resampled to H steps,
                                              layout as data/action (the dense-action ablation)
    meta/source_rollout      (E,)    int32    index of the rollout the episode derives from
    meta/object_transform    (E, n_objects, 3) float32 (dx, dy, dyaw rad) applied to each object;
                                              zeros for an untransformed rollout
    meta/instance            (E, n_objects) int16 instance index of each object (spec order)

Root attributes: see ATTRS. Chunks: data/* by ~1000 steps, meta/* by CHUNK_EPISODES episodes,
so that a random batch touches few chunks.
"""
from __future__ import annotations

SCHEMA = "yoto.dataset/1"
ZARR_FORMAT = 2

ARM_ACTION_DIM = 7
ARM_STATE_DIM = 13
ACTION_DIM = 2 * ARM_ACTION_DIM
STATE_DIM = 2 * ARM_STATE_DIM
DENSE_HORIZON = 64
CHUNK_STEPS = 1024
CHUNK_EPISODES = 64

DATA_KEYS = {
    "action": ("float32", (ACTION_DIM,)),
    "state": ("float32", (STATE_DIM,)),
    "moved": ("uint8", (2,)),
    "keyframe": ("int16", ()),
}
# per-episode arrays; shapes after the episode axis (P = num_points, n = number of objects)
META_KEYS = ("episode_ends", "point_cloud", "point_object", "scene_point_cloud", "dense_action",
             "source_rollout", "object_transform", "instance")

ATTRS = {
    "schema": "SCHEMA",
    "task": "task name",
    "synchronous": "bool: the task's arms move together (BiDP reorganizes to 2K actions)",
    "objects": "list of object names, spec order",
    "instances": "{object: [category, ...]} in spec order",
    "motion_mask": "list of [C^L_k, C^R_k], k = 0..K-1",
    "keyframe_count": "K",
    "num_points": "P",
    "dense_horizon": "H",
    "augmented": "bool: holds geometric transforms (False for the plain rollout set)",
    "multiplier": "transforms per rollout (0 for the plain set)",
    "spec_hash": "hash of the task spec the data came from",
    "dataset_version": "hash of the stored arrays (what a checkpoint records)",
    "action_anchor": "(K, 2) per keyframe and arm, the object index (into objects) whose motion carries "
                     "that action in every episode, -1 the world (an arm still at home)",
}

# Store names under the augmented_dataset asset folder.
AUGMENTED_STORE = "augmented.zarr"
PLAIN_STORE = "plain.zarr"

"""Synthetic training stores in the exact layout of yoto_pipeline/dataset/layout.py, written with zarr
directly (independent of the dataset writer), for the reader and policy tests.

The data are structured, not noise: every keypose is a rigid function of one object's pose (x, y,
yaw) and size, like the auto-rollout + geometric transformation stages produce, so a policy can
learn to generalize across placements. Objects are boxes with a knob on one side (asymmetric, so
their yaw can be read from the cloud). Holding arms repeat their previous keypose; before an arm's
first move it holds its home pose, open.
"""
from __future__ import annotations

import hashlib
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr
from scipy.spatial.transform import Rotation, Slerp

from yoto_pipeline.dataset import layout as L

HOME = {"L": np.array([-0.30, -0.22, 0.28]), "R": np.array([0.30, -0.22, 0.28])}
DOWN = Rotation.from_euler("x", np.pi)  # TCP approach (z) pointing down
OPEN_M, HOLD_M = 0.08, 0.03


@dataclass(frozen=True)
class ToyTask:
    """What the generator needs of a task; from_spec() takes it from a real TaskSpec."""
    name: str
    synchronous: bool
    objects: tuple[str, ...]
    instances: dict[str, tuple[str, ...]]
    sizes: dict[str, tuple[tuple[float, float, float], ...]]  # metres, per instance
    base_xy: dict[str, tuple[tuple[float, float], ...]]       # grid positions per object
    motion_mask: tuple[tuple[int, int], ...]

    @classmethod
    def from_spec(cls, spec, keyframes: int | None = None) -> "ToyTask":
        mask = tuple(spec.motion_mask)
        if keyframes is not None:
            mask = mask[:keyframes]
        sizes = {}
        for o in spec.objects:
            per = []
            for inst in o.instances:
                s = [v / 100 for v in inst.size_cm]
                per.append(tuple(s) if len(s) == 3 else (s[1], s[1], s[0]))
            sizes[o.name] = tuple(per)
        base = {o.name: tuple(tuple(p.xy) for p in spec.placement.objects[o.name].grid) for o in spec.objects}
        return cls(spec.name, spec.synchronous, tuple(o.name for o in spec.objects),
                   {o.name: tuple(i.category for i in o.instances) for o in spec.objects}, sizes, base, mask)


def toy_async() -> ToyTask:
    return ToyTask("toy_async", False, ("cabinet", "item"),
                   {"cabinet": ("small_cabinet", "large_cabinet"), "item": ("soap", "tea", "cards")},
                   {"cabinet": ((0.24, 0.18, 0.12), (0.28, 0.20, 0.14)),
                    "item": ((0.08, 0.06, 0.04), (0.10, 0.055, 0.055), (0.09, 0.064, 0.02))},
                   {"cabinet": ((0.13, 0.13), (0.16, 0.12), (0.10, 0.14)),
                    "item": ((-0.21, 0.15), (-0.18, 0.18), (-0.23, 0.12))},
                   ((0, 1), (0, 1), (1, 0), (0, 1), (1, 0), (1, 0)))


def toy_sync() -> ToyTask:
    return ToyTask("toy_sync", True, ("lidded_box",), {"lidded_box": ("shoe_box", "gift_box")},
                   {"lidded_box": ((0.24, 0.15, 0.10), (0.20, 0.14, 0.10))},
                   {"lidded_box": ((-0.06, 0.0), (-0.03, 0.02), (-0.09, -0.02))},
                   ((1, 1), (1, 1), (1, 1), (1, 1)))


# ---------------------------------------------------------------------- geometry

def object_points(size: tuple[float, float, float], n: int, rng: np.random.Generator) -> np.ndarray:
    """n surface points of a box (bottom on z = 0) with a knob on its +x face, object frame."""
    lx, ly, lz = size
    knob = np.array([0.25 * lx, 0.35 * ly, 0.4 * lz])
    areas = np.array([lx * ly, lx * ly, lx * lz, lx * lz, ly * lz, ly * lz, 3 * knob[1] * knob[2]])
    face = rng.choice(len(areas), size=n, p=areas / areas.sum())
    u, v = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)
    p = np.zeros((n, 3))
    for f in range(7):
        m = face == f
        if f in (0, 1):
            p[m] = np.c_[u[m] * lx, v[m] * ly, np.full(m.sum(), lz if f == 0 else 0.0)]
        elif f in (2, 3):
            p[m] = np.c_[u[m] * lx, np.full(m.sum(), (0.5 if f == 2 else -0.5) * ly), (v[m] + 0.5) * lz]
        elif f in (4, 5):
            p[m] = np.c_[np.full(m.sum(), (0.5 if f == 4 else -0.5) * lx), u[m] * ly, (v[m] + 0.5) * lz]
        else:  # the knob: a small block sticking out of +x at mid height
            p[m] = np.c_[0.5 * lx + (u[m] + 0.5) * knob[0], v[m] * knob[1], 0.5 * lz + u[m] * knob[2]]
    return p


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _task_keyposes_rel(task: ToyTask) -> list[dict]:
    """Fixed per task: for each keyframe and moving arm, the object it is tied to, the TCP offset in
    that object's frame (in units of the object's half sizes) and the twist about the approach."""
    rng = np.random.default_rng(int.from_bytes(hashlib.sha256(task.name.encode()).digest()[:4], "little"))
    out = []
    for k, mask in enumerate(task.motion_mask):
        row = {}
        for a, arm in enumerate(("L", "R")):
            if mask[a] or task.synchronous:
                obj = task.objects[a % len(task.objects)]
                row[arm] = {"object": obj, "unit": rng.uniform([-1, -1, 0.6], [1, 1, 1.6]),
                            "twist": rng.uniform(-0.6, 0.6), "tilt": rng.uniform(-0.3, 0.3)}
        out.append(row)
    return out


def _state(pos: np.ndarray, rot: Rotation, opening: float) -> np.ndarray:
    R = rot.as_matrix()
    gravity_tcp = R.T @ np.array([0.0, 0.0, -1.0])
    return np.concatenate([pos, R[:, 0], R[:, 1], gravity_tcp, [opening]])


def episode(task: ToyTask, poses: dict[str, tuple[float, float, float]], inst: dict[str, int],
            num_points: int, dense_horizon: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One demonstration: keyposes (K, 2, 7), states (K, 26), clouds, dense actions (H, 14)."""
    rel = _task_keyposes_rel(task)
    K = len(task.motion_mask)
    hold = {arm: (HOME[arm].copy(), DOWN, 0.0) for arm in ("L", "R")}
    moves = {"L": 0, "R": 0}
    actions = np.zeros((K, 2, 7))
    states = np.zeros((K, 26))
    for k in range(K):
        states[k] = np.concatenate([_state(hold[a][0], hold[a][1], OPEN_M if hold[a][2] < 0.5 else HOLD_M)
                                    for a in ("L", "R")])
        for a, arm in enumerate(("L", "R")):
            if arm in rel[k]:
                r = rel[k][arm]
                x, y, yaw = poses[r["object"]]
                size = np.array(task.sizes[r["object"]][inst[r["object"]]])
                local = r["unit"] * size / 2
                pos = np.array([x, y, 0.0]) + _rz(yaw) @ local
                rot = Rotation.from_matrix(_rz(yaw)) * Rotation.from_euler("y", r["tilt"]) * DOWN \
                    * Rotation.from_euler("z", r["twist"])
                moves[arm] += 1
                hold[arm] = (pos, rot, float(moves[arm] % 2))
            p, rot, g = hold[arm]
            actions[k, a] = np.concatenate([p, rot.as_rotvec(), [g]])
    # clouds: the objects' points (object-only) and the objects plus table and arm points (scene)
    per = [num_points // len(task.objects)] * len(task.objects)
    per[0] += num_points - sum(per)
    pts, lab = [], []
    for j, obj in enumerate(task.objects):
        x, y, yaw = poses[obj]
        local = object_points(task.sizes[obj][inst[obj]], per[j], rng)
        pts.append(local @ _rz(yaw).T + np.array([x, y, 0.0]))
        lab.append(np.full(per[j], j, dtype=np.int8))
    cloud = np.concatenate(pts)
    n_obj = num_points // 2
    n_table = (num_points - n_obj) * 2 // 3
    n_arm = num_points - n_obj - n_table
    table = np.c_[rng.uniform(-0.5, 0.5, n_table), rng.uniform(-0.35, 0.35, n_table), np.zeros(n_table)]
    t = rng.uniform(0, 1, n_arm)[:, None]
    arm_pts = np.where(rng.uniform(size=(n_arm, 1)) < 0.5, HOME["L"] + t * np.array([-0.2, -0.2, 0.2]),
                       HOME["R"] + t * np.array([0.2, -0.2, 0.2]))
    scene = np.concatenate([cloud[rng.choice(num_points, n_obj, replace=False)], table, arm_pts])
    # dense: each TCP moves linearly (slerp in rotation) from home through its keyposes, one keyframe
    # per unit of time, resampled to H steps
    dense = np.zeros((dense_horizon, 2, 7))
    ts = np.linspace(0, K, dense_horizon)
    for a, arm in enumerate(("L", "R")):
        key_t = np.arange(K + 1, dtype=float)
        key_p = np.vstack([HOME[arm], actions[:, a, :3]])
        key_r = Rotation.concatenate([DOWN] + [Rotation.from_rotvec(actions[k, a, 3:6]) for k in range(K)])
        key_g = np.concatenate([[0.0], actions[:, a, 6]])
        dense[:, a, :3] = np.stack([np.interp(ts, key_t, key_p[:, i]) for i in range(3)], axis=1)
        dense[:, a, 3:6] = Slerp(key_t, key_r)(ts).as_rotvec()
        dense[:, a, 6] = key_g[np.clip(np.ceil(ts).astype(int), 0, K)]
    return {"action": actions.reshape(K, 14), "state": states, "point_cloud": cloud, "point_object": np.concatenate(lab),
            "scene_point_cloud": scene, "dense_action": dense.reshape(dense_horizon, 14)}


# ---------------------------------------------------------------------- store

def write_store(path: str | os.PathLike, task: ToyTask, *, rollouts: int = 4, multiplier: int = 0,
                num_points: int = 128, dense_horizon: int = L.DENSE_HORIZON, seed: int = 0,
                translation_m: float = 0.04, yaw_deg: float = 30.0, spec_hash: str = "toy") -> Path:
    """Write a store: `rollouts` grid/instance combinations, each followed by `multiplier` geometric
    transforms (each object shifted by up to translation_m and turned by up to yaw_deg)."""
    path = Path(path)
    rng = np.random.default_rng([seed, rollouts, multiplier, num_points])
    eps, src, transforms, instances = [], [], [], []
    for r in range(rollouts):
        inst = {}
        base = {}
        for j, obj in enumerate(task.objects):
            grid = task.base_xy[obj]
            base[obj] = grid[(r + j) % len(grid)]
            inst[obj] = (r * (j + 1) + j) % len(task.instances[obj])
        for m in range(1 + multiplier):
            tf = np.zeros((len(task.objects), 3))
            if m > 0:
                tf[:, :2] = rng.uniform(-translation_m, translation_m, (len(task.objects), 2))
                tf[:, 2] = np.radians(rng.uniform(-yaw_deg, yaw_deg, len(task.objects)))
            poses = {obj: (base[obj][0] + tf[j, 0], base[obj][1] + tf[j, 1], tf[j, 2])
                     for j, obj in enumerate(task.objects)}
            eps.append(episode(task, poses, inst, num_points, dense_horizon, rng))
            src.append(r)
            transforms.append(tf)
            instances.append([inst[o] for o in task.objects])
    K = len(task.motion_mask)
    E = len(eps)
    # the object each action moves with: its own keyframe's object, else the one it last moved with
    # (the world, -1, before its first move), as proliferate.rollout.holding_actions records it
    rel = _task_keyposes_rel(task)
    anchor = np.full((K, 2), -1, np.int64)
    for a, arm in enumerate(("L", "R")):
        o = -1
        for k in range(K):
            if arm in rel[k]:
                o = task.objects.index(rel[k][arm]["object"])
            anchor[k, a] = o
    arrays = {
        "data/action": np.concatenate([e["action"] for e in eps]).astype(np.float32),
        "data/state": np.concatenate([e["state"] for e in eps]).astype(np.float32),
        "data/moved": np.tile(np.asarray(task.motion_mask, dtype=np.uint8), (E, 1)),
        "data/keyframe": np.tile(np.arange(K, dtype=np.int16), E),
        "meta/episode_ends": (np.arange(1, E + 1) * K).astype(np.int64),
        "meta/point_cloud": np.stack([e["point_cloud"] for e in eps]).astype(np.float32),
        "meta/point_object": np.stack([e["point_object"] for e in eps]).astype(np.int8),
        "meta/scene_point_cloud": np.stack([e["scene_point_cloud"] for e in eps]).astype(np.float32),
        "meta/dense_action": np.stack([e["dense_action"] for e in eps]).astype(np.float32),
        "meta/source_rollout": np.asarray(src, dtype=np.int32),
        "meta/object_transform": np.stack(transforms).astype(np.float32),
        "meta/instance": np.asarray(instances, dtype=np.int16),
    }
    digest = hashlib.sha256()
    for key in sorted(arrays):
        digest.update(key.encode())
        digest.update(np.ascontiguousarray(arrays[key]).tobytes())
    attrs = {"schema": L.SCHEMA, "task": task.name, "synchronous": task.synchronous,
             "objects": list(task.objects), "instances": {o: list(v) for o, v in task.instances.items()},
             "motion_mask": [list(m) for m in task.motion_mask], "keyframe_count": K,
             "num_points": num_points, "dense_horizon": dense_horizon, "augmented": multiplier > 0,
             "multiplier": multiplier, "spec_hash": spec_hash, "dataset_version": digest.hexdigest()[:16],
             "action_anchor": anchor.tolist()}
    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    group = zarr.open_group(str(tmp), mode="w", zarr_format=L.ZARR_FORMAT)
    for key, value in arrays.items():
        chunk_rows = L.CHUNK_STEPS if key.startswith("data/") else L.CHUNK_EPISODES
        arr = group.create_array(key, shape=value.shape, dtype=value.dtype,
                                 chunks=(min(chunk_rows, value.shape[0]),) + value.shape[1:])
        arr[...] = value
    group.attrs.update(attrs)
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)
    return path


def write_dataset_dir(folder: str | os.PathLike, task: ToyTask, *, rollouts: int = 4, multiplier: int = 4,
                      num_points: int = 128, seed: int = 0, **kw) -> Path:
    """An augmented_dataset asset folder: plain.zarr (the rollouts) and augmented.zarr (with transforms)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_store(folder / L.PLAIN_STORE, task, rollouts=rollouts, multiplier=0, num_points=num_points, seed=seed, **kw)
    write_store(folder / L.AUGMENTED_STORE, task, rollouts=rollouts, multiplier=multiplier,
                num_points=num_points, seed=seed, **kw)
    return folder


# ---------------------------------------------------------------------- small policies for tests

def small_config(config, **updates):
    """A policy config for the 2-core test machine: the quick preset's U-Net, VN hidden 16, one
    thread; `updates` as PolicyConfig.with_updates."""
    base = {"optim.warmup_steps": 10, "threads": 1}
    if config.encoder.kind == "sim3_vn":
        base["encoder.hidden"] = 16
    base.update(updates)
    return config.with_updates(**base)

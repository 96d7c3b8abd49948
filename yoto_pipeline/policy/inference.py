"""A trained policy, loaded for closed-loop evaluation.

    policy = load_policy(out_dir)                     # the checkpoint folder or policy.pt
    plan = policy.plan(point_cloud, state, labels=labels)  # (P, 3) world cloud, (26,) proprioception,
                                                           # (P,) object index per point (spec order)
    plan.paired        # (K, 2, 7) [pos, rotvec, grip] per keyframe and arm (H steps for dense methods)
    plan.per_arm["L"]  # ArmPlan: the keyframes where L moves and its actions (paper Eq. 2 split)

The cloud must be the kind the policy was trained on (policy.observation: "object" = the task's
objects only, "scene" = the whole scene); it is farthest-point sampled to policy.num_points. An
object-anchored policy (policy.needs_labels, BiDP by default) also needs each point's object label.
Planning is deterministic for a given seed (DDIM with eta 0 from seeded noise).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..dataset.layout import STATE_DIM
from .actions import ActionLayout, ArmPlan, features_to_actions, initial_keyposes
from .checkpoint import read_checkpoint
from .config import PolicyConfig
from .errors import PolicyError
from .factory import make_policy
from .modeling import DiffusionPolicy
from .sampling import subsample


@dataclass(frozen=True)
class PolicyPlan:
    paired: np.ndarray              # (N, 2, 7): N = K keyposes, or H dense steps
    per_arm: dict[str, ArmPlan]
    sequence: np.ndarray            # (S, G, 7) the raw predicted sequence in the policy's arrangement
    kind: str                       # "keyframes" | "dense"
    arrangement: str


class LoadedPolicy:
    def __init__(self, model: DiffusionPolicy, config: PolicyConfig, layout: ActionLayout, meta: dict,
                 trace: bool = True):
        self.model = model.eval()
        self.config = config
        self.layout = layout
        self.meta = meta
        # frozen TorchScript traces of the encoder and the U-Net step: same numbers, about half the
        # per-plan time at batch 1 on a CPU core (benchmarks/policy.py)
        self.traced = model.trace_for_planning(config.num_points) if trace else False

    @property
    def observation(self) -> str:
        return self.config.observation

    @property
    def num_points(self) -> int:
        return self.config.num_points

    @property
    def dataset_version(self) -> str:
        return self.meta["dataset"]["version"]

    @property
    def needs_labels(self) -> bool:
        """Whether plan() needs each point's object label (an object-anchored policy)."""
        return bool(self.model.needs_labels)

    def _inputs(self, point_cloud: np.ndarray, state: np.ndarray,
                labels: np.ndarray | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        cloud = np.asarray(point_cloud, dtype=np.float32)
        if cloud.ndim != 2 or cloud.shape[1] != 3:
            raise PolicyError(f"point_cloud must be (P, 3) world coordinates, got {cloud.shape}")
        if cloud.shape[0] < self.num_points:
            raise PolicyError(f"point_cloud has {cloud.shape[0]} points; the policy needs at least {self.num_points}")
        if not np.all(np.isfinite(cloud)):
            raise PolicyError("point_cloud holds non-finite values")
        st = np.asarray(state, dtype=np.float32)
        if st.shape != (STATE_DIM,):
            raise PolicyError(f"state must be ({STATE_DIM},) (L then R, 13 each), got {st.shape}")
        if labels is None and self.needs_labels:
            raise PolicyError(f"{self.config.method} measures its actions from the objects' points: plan() needs "
                              f"labels, the object index of every point")
        dev = next(self.model.parameters()).device
        if labels is None:
            cloud = subsample(cloud, self.num_points)
            return torch.from_numpy(cloud)[None].to(dev), torch.from_numpy(st)[None].to(dev), None
        lab = np.asarray(labels)
        if lab.shape != (cloud.shape[0],):
            raise PolicyError(f"labels must be one object index per point ({cloud.shape[0]},), got {lab.shape}")
        cloud, lab = subsample(cloud, self.num_points, labels=lab.astype(np.int64))
        return (torch.from_numpy(cloud)[None].to(dev), torch.from_numpy(st)[None].to(dev),
                torch.from_numpy(lab)[None].to(dev))

    def plan(self, point_cloud: np.ndarray, state: np.ndarray, seed: int = 0,
             labels: np.ndarray | None = None) -> PolicyPlan:
        """labels: (P,) object index of each point of point_cloud (spec order; -1 none), which an
        object-anchored policy (needs_labels) requires and every other policy ignores."""
        pts, st, lab = self._inputs(point_cloud, state, labels)
        with torch.inference_mode():
            feats = self.model.predict(pts, st, torch.Generator().manual_seed(seed),
                                       lab if self.needs_labels else None)
        seq = features_to_actions(feats[0].cpu().numpy())                    # (S, G, 7)
        paired = self.layout.decode(seq, initial_keyposes(np.asarray(state, dtype=np.float64)))
        return PolicyPlan(paired=paired, per_arm=self.layout.split_per_arm(paired), sequence=seq,
                          kind=self.layout.kind, arrangement=self.layout.arrangement)


def load_policy(path: str | os.PathLike, device: str = "cpu", trace: bool = True) -> LoadedPolicy:
    """A checkpoint folder (or its policy.pt) -> LoadedPolicy with the planning weights (EMA when the
    run used EMA; for an unfinished run, its current EMA or raw weights)."""
    payload = read_checkpoint(path)
    where = Path(path)
    try:
        config = PolicyConfig.from_stored(payload["config"])
        lay = payload["layout"]
        layout = ActionLayout(kind=lay["kind"], arrangement=lay["arrangement"],
                              motion_mask=tuple(tuple(int(v) for v in m) for m in lay["motion_mask"]),
                              synchronous=bool(lay["synchronous"]), dense_horizon=int(lay["dense_horizon"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise PolicyError(f"{where}: the stored config/layout no longer validate: {exc}") from exc
    model = make_policy(config, layout)
    weights = payload["model"] if payload.get("complete") or payload.get("ema") is None else payload["ema"]
    try:
        model.load_state_dict(weights)
    except RuntimeError as exc:
        raise PolicyError(f"{where}: weights do not fit the {config.family} network of this code: {exc}") from exc
    model.to(device)
    meta = {k: payload[k] for k in ("step", "total_steps", "fingerprint", "dataset", "complete") if k in payload}
    return LoadedPolicy(model, config, layout, meta, trace=trace)

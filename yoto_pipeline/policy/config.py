"""The training configuration of one policy: architecture, the Table III switches, optimisation.

Every ablation of the paper's Table III is a value of a field here, not a code path of its own:

    observation   "object" (purely object observation) | "scene" (whole-scene cloud)
    actions       "keyframes" (sparse keyposes)         | "dense" (continuous trajectory)
    arrangement   "reorganized" (motion-mask order)     | "paired" (both arms every step)
    augmented     True (augmented store)                | False (plain rollout store)

The config is frozen and JSON-serializable; it is stored with the weights, and its hash is part of
what decides whether a training run can be resumed.
"""
from __future__ import annotations

import hashlib
import json
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt, model_validator


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class EncoderConfig(Strict):
    kind: Literal["sim3_vn", "mlp"]
    hidden: PositiveInt = 64                      # VN channels (sim3_vn)
    layers: int = Field(4, ge=2)                  # VN layers (sim3_vn)
    knn: int = Field(0, ge=0)                     # neighbours of the first VN layer; 0 = none
    frame: Literal["workcell", "object", "gravity", "frozen", "learned"] = "workcell"  # equivariant frame (sim3_vn; SIM3Encoder)
    widths: tuple[PositiveInt, ...] = (64, 128, 256)  # per-point MLP (mlp)
    out_dim: PositiveInt = 64                     # pooled feature size (mlp)


class UNetConfig(Strict):
    down_dims: tuple[PositiveInt, ...] = (256, 512, 1024)
    kernel_size: PositiveInt = 5
    n_groups: PositiveInt = 8
    step_embed_dim: PositiveInt = 128
    state_dim: PositiveInt = 64                   # proprioception MLP output (DP3 style)


class DiffusionConfig(Strict):
    train_timesteps: PositiveInt = 100
    inference_steps: PositiveInt = 8              # paper appendix: DDIM with 8 steps
    beta_schedule: Literal["squaredcos_cap_v2", "linear", "scaled_linear"] = "squaredcos_cap_v2"
    # the network predicts the clean sequence (DP3's choice) rather than the noise: on the overfit test
    # (tests/test_policy_train.py) 300 steps brought the loss to 5e-4 and keyposes to millimetres with
    # "sample", while "epsilon" was still at 0.49 (keyposes off by ~40 cm); DDIM samples either way
    prediction_type: Literal["epsilon", "sample"] = "sample"
    clip_sample: bool = True


class OptimConfig(Strict):
    epochs: PositiveInt
    batch_size: PositiveInt
    learning_rate: PositiveFloat
    weight_decay: float = 1e-6
    betas: tuple[float, float] = (0.95, 0.999)
    warmup_steps: int = Field(500, ge=0)          # capped at 5 % of the run
    grad_clip: float = 1.0
    ema: bool = True
    ema_power: float = 0.75
    ema_max_decay: float = 0.9999
    # one encoder pass serves this many (timestep, noise) draws of the same observation: the encoder
    # is the expensive part on a CPU, the U-Net pass per draw is cheap (DESIGN.md, training cost)
    noise_draws: PositiveInt = 1
    checkpoint_every_steps: PositiveInt = 500
    checkpoint_every_s: PositiveFloat = 120.0


class PolicyConfig(Strict):
    method: str
    family: Literal["bidp", "equibot", "dp3"]     # which modeling module builds the network
    observation: Literal["object", "scene"]
    actions: Literal["keyframes", "dense"]
    arrangement: Literal["reorganized", "paired"]
    augmented: bool
    num_points: PositiveInt
    exclude_held_out: bool = True                 # spec objects' held_out categories never train
    # train on the first N geometric transforms of each rollout of the augmented store only (the
    # scale study of the paper's Fig. 6; methods named <method>_x<N>); None = every transform
    transforms_per_rollout: PositiveInt | None = None
    # where a predicted position is measured from (BiDP family): "cloud", the centroid of the whole
    # cloud (the paper's canonicalization); "object", the centroid of the points of the object the
    # action moves with (attrs['action_anchor'] of the store; needs the object cloud's labels)
    action_anchor: Literal["cloud", "object"] = "cloud"
    # which point of the object an object anchor is: "top" (the default), the middle of its points'
    # box (2nd to 98th percentile along the policy frame's axes) across and the box's top (98th
    # percentile along up) in height; "bounds", the box's middle in height too; "centroid", their mean
    # (checkpoints from before the field). Stereo keeps edges and shading, so what a view shows of a
    # plain object swings with its placement: over pull_drawer's cpu rollouts and trials the drawer's
    # centroid moved 8 cm along the cabinet's depth (-11 to 77 mm from its body origin), the box's
    # middle 7 mm (14 to 21 mm). A camera above the table sees an object's top edges from every
    # placement, its lower part not always: the white cabinet's light sides match poorly, and over
    # the paper-count trials the box's middle in height moved 70-100 mm (std 11), its top 2 mm. Needs
    # a frame whose third axis is up (workcell, object, gravity) for "top"
    object_anchor_point: Literal["top", "bounds", "centroid"] = "top"
    encoder: EncoderConfig
    unet: UNetConfig
    diffusion: DiffusionConfig = DiffusionConfig()
    optim: OptimConfig
    seed: int = 0
    threads: PositiveInt | None = None            # torch intra-op threads while training; None = leave
    device: Literal["cpu", "cuda", "auto"] = "auto"
    profile: str = "custom"

    @model_validator(mode="after")
    def _consistent(self) -> "PolicyConfig":
        if self.actions == "dense" and self.arrangement == "reorganized":
            raise ValueError("arrangement 'reorganized' needs actions 'keyframes': the motion mask orders "
                             "keyposes; the dense trajectory exists only paired")
        if self.transforms_per_rollout is not None and not self.augmented:
            raise ValueError("transforms_per_rollout selects transforms of the augmented store; augmented is False")
        if self.action_anchor == "object" and (self.observation != "object" or self.family == "dp3"):
            raise ValueError("action_anchor 'object' needs the labelled object cloud (observation 'object') "
                             "and an equivariant policy (family bidp or equibot)")
        if (self.action_anchor == "object" and self.object_anchor_point == "top"
                and self.encoder.frame not in ("workcell", "object", "gravity")):
            raise ValueError(f"object_anchor_point 'top' needs a frame whose third axis is up (workcell, object "
                             f"or gravity), got encoder.frame {self.encoder.frame!r}")
        equivariant = self.family in ("bidp", "equibot")
        if equivariant != (self.encoder.kind == "sim3_vn"):
            raise ValueError(f"family {self.family!r} needs encoder kind "
                             f"{'sim3_vn' if equivariant else 'mlp'}, got {self.encoder.kind!r}")
        return self

    def to_json_dict(self) -> dict:
        return self.model_dump(mode="json")

    def digest(self) -> str:
        """Hash of everything that changes the trained weights (not threads/device/cadence)."""
        data = self.to_json_dict()
        data.pop("threads", None)
        data.pop("device", None)
        for k in ("checkpoint_every_steps", "checkpoint_every_s"):
            data["optim"].pop(k, None)
        if self.action_anchor != "object":
            data.pop("object_anchor_point", None)   # only object anchors read it
        blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def with_updates(self, **changes) -> "PolicyConfig":
        """A validated copy with top-level fields or nested ones ('optim.epochs') replaced."""
        data = self.to_json_dict()
        for key, value in changes.items():
            node = data
            parts = key.replace("__", ".").split(".")
            for p in parts[:-1]:
                node = node[p]
            if parts[-1] not in node:
                raise KeyError(f"PolicyConfig has no field {key!r}")
            node[parts[-1]] = value
        return PolicyConfig.model_validate(data)

    @classmethod
    def from_stored(cls, data: dict) -> "PolicyConfig":
        """The config a checkpoint stored; fields added since then take the value that reproduces
        what that checkpoint was trained with (object anchors at the centroid)."""
        data = dict(data)
        data.setdefault("object_anchor_point", "centroid")
        return cls.model_validate(data)

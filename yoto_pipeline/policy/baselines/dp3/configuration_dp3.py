"""DP3-style baseline: DP3's MLP point encoder on the whole-scene cloud (world frame, no
equivariance), a two-layer proprioception MLP, dense paired actions, the augmented store."""
from __future__ import annotations

from ....spec.models import TrainingProfile
from ... import presets
from ...bidp.configuration_bidp import optim_from_profile
from ...config import PolicyConfig


def dp3_config(profile_name: str, profile: TrainingProfile, seed: int = 0) -> PolicyConfig:
    return PolicyConfig(method="dp3", family="dp3", observation="scene", actions="dense", arrangement="paired",
                        augmented=True, num_points=profile.num_points, encoder=presets.mlp_encoder(profile_name),
                        unet=presets.unet(profile_name), optim=optim_from_profile(profile_name, profile),
                        seed=seed, profile=profile_name,
                        threads=presets.threads(profile_name))

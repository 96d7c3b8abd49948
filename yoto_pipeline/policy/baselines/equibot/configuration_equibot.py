"""EquiBot-style baseline: the SIM(3)-equivariant encoder on the whole-scene cloud, continuous (dense)
undecomposed dual-arm actions (paired 14-d per step), the augmented store. Table III id 1 is the same
on the plain store."""
from __future__ import annotations

from ....spec.models import TrainingProfile
from ... import presets
from ...bidp.configuration_bidp import optim_from_profile
from ...config import PolicyConfig


def equibot_config(profile_name: str, profile: TrainingProfile, seed: int = 0) -> PolicyConfig:
    return PolicyConfig(method="equibot", family="equibot", observation="scene", actions="dense",
                        arrangement="paired", augmented=True, num_points=profile.num_points,
                        encoder=presets.vn_encoder(profile_name), unet=presets.unet(profile_name),
                        optim=optim_from_profile(profile_name, profile), seed=seed, profile=profile_name,
                        threads=presets.threads(profile_name))

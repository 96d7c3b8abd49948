"""BiDP's configuration and the paper's Table III ablations as switch settings of the same config.

    id  object obs  sparse keyframes  reorganized  geometric transforms
    1   -           -                 -            -        (vanilla EquiBot)
    2   x           -                 -            -
    3   -           x                 -            -
    4   x           x                 -            -
    5   x           x                 x            -
    6   x           x                 -            x
    7   x           x                 x            x        (BiDP)

Rows with the object observation and sparse keyframes (4-7) also measure each keypose from the points
of the object it moves with (action_anchor "object"): only the object cloud says which point is which
object, and a dense step has no single object. So the object/scene switch (rows 3 and 4) carries the
anchors with it; a config with action_anchor set to "cloud" (with_updates) separates the two.
"""
from __future__ import annotations

from ...spec.models import TrainingProfile
from .. import presets
from ..config import OptimConfig, PolicyConfig

TABLE3: dict[int, dict] = {
    1: dict(observation="scene", actions="dense", arrangement="paired", augmented=False),
    2: dict(observation="object", actions="dense", arrangement="paired", augmented=False),
    3: dict(observation="scene", actions="keyframes", arrangement="paired", augmented=False),
    4: dict(observation="object", actions="keyframes", arrangement="paired", augmented=False),
    5: dict(observation="object", actions="keyframes", arrangement="reorganized", augmented=False),
    6: dict(observation="object", actions="keyframes", arrangement="paired", augmented=True),
    7: dict(observation="object", actions="keyframes", arrangement="reorganized", augmented=True),
}


def optim_from_profile(profile_name: str, profile: TrainingProfile) -> OptimConfig:
    return OptimConfig(epochs=profile.epochs, batch_size=profile.batch_size, learning_rate=profile.learning_rate,
                       noise_draws=presets.noise_draws(profile_name))


def bidp_config(profile_name: str, profile: TrainingProfile, seed: int = 0, *, method: str = "bidp",
                observation: str = "object", actions: str = "keyframes", arrangement: str = "reorganized",
                augmented: bool = True) -> PolicyConfig:
    # object anchors need the labelled object cloud and keyframe actions (a dense step changes object)
    anchor = "object" if observation == "object" and actions == "keyframes" else "cloud"
    return PolicyConfig(method=method, family="bidp", observation=observation, actions=actions,
                        arrangement=arrangement, augmented=augmented, num_points=profile.num_points,
                        action_anchor=anchor,
                        encoder=presets.vn_encoder(profile_name), unet=presets.unet(profile_name),
                        optim=optim_from_profile(profile_name, profile), seed=seed, profile=profile_name,
                        threads=presets.threads(profile_name))


def table3_config(row: int, profile_name: str, profile: TrainingProfile, seed: int = 0) -> PolicyConfig:
    if row not in TABLE3:
        raise KeyError(f"Table III has rows 1..7, got {row}")
    return bidp_config(profile_name, profile, seed, method="bidp" if row == 7 else f"bidp_table3_id{row}",
                       **TABLE3[row])

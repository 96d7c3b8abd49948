"""Config -> network, and the method registry (names a task spec's training.methods may list)."""
from __future__ import annotations

from typing import Callable

from ..spec.models import SCALED_METHOD, TrainingProfile
from .actions import ActionLayout
from .baselines.dp3.configuration_dp3 import dp3_config
from .baselines.dp3.modeling_dp3 import DP3Policy
from .baselines.equibot.configuration_equibot import equibot_config
from .baselines.equibot.modeling_equibot import EquiBotPolicy
from .bidp.configuration_bidp import TABLE3, bidp_config, table3_config
from .bidp.modeling_bidp import BiDPPolicy
from .config import PolicyConfig
from .errors import PolicyError
from .modeling import DiffusionPolicy

FAMILIES: dict[str, type[DiffusionPolicy]] = {"bidp": BiDPPolicy, "equibot": EquiBotPolicy, "dp3": DP3Policy}

ConfigBuilder = Callable[[str, TrainingProfile, int], PolicyConfig]
METHODS: dict[str, ConfigBuilder] = {
    "bidp": bidp_config,
    "dp3": dp3_config,
    "equibot": equibot_config,
    **{f"bidp_table3_id{row}": (lambda name, prof, seed, _r=row: table3_config(_r, name, prof, seed))
       for row in TABLE3 if row != 7},
}


def split_scale(method: str) -> tuple[str, int | None]:
    """'bidp_x5' -> ('bidp', 5) (spec.models.SCALED_METHOD; x0 is the plain, untransformed store);
    a name without a scale suffix -> (name, None)."""
    m = SCALED_METHOD.match(method)
    if m and m.group("base") in METHODS:
        return m.group("base"), int(m.group("n"))
    return method, None


def method_config(method: str, profile_name: str, profile: TrainingProfile, seed: int = 0) -> PolicyConfig:
    base, scale = split_scale(method)
    try:
        builder = METHODS[base]
    except KeyError:
        raise PolicyError(f"unknown method {method!r}; known: {sorted(METHODS)}, each also as <method>_x<N> "
                          f"(trained on N transforms per rollout)") from None
    config = builder(profile_name, profile, seed)
    if scale is None:
        return config
    if not config.augmented:
        raise PolicyError(f"method {method!r}: {base} trains on the plain store, so it has no augmentation scale")
    if scale == 0:
        return config.with_updates(method=method, augmented=False)
    return config.with_updates(method=method, transforms_per_rollout=scale)


def make_policy(config: PolicyConfig, layout: ActionLayout) -> DiffusionPolicy:
    if (config.actions, config.arrangement) != (layout.kind, layout.arrangement):
        raise PolicyError(f"config {config.method}: actions/arrangement {config.actions}/{config.arrangement} "
                          f"do not match the layout {layout.describe()}")
    return FAMILIES[config.family](config, layout)

"""Policies trained from the augmented dataset: BiDP (bidp/), the DP3- and EquiBot-style baselines
(baselines/), shared network blocks (blocks/), the training workspace (train.py), checkpoint I/O
(checkpoint.py) and the loaded policy used for closed-loop evaluation (inference.py).

    from yoto_pipeline.policy import train, load_policy
    summary = train(dataset_dir, task_spec, "bidp", "quick", out_dir)
    plan = load_policy(out_dir).plan(point_cloud, state, labels=labels)

Imports are lazy so that light modules (actions, config) load without building torch models.
"""
from __future__ import annotations

from typing import Any

_EXPORTS = {
    "train": ".train", "TrainProgress": ".train",
    "CheckpointSummary": ".checkpoint",
    "load_policy": ".inference", "LoadedPolicy": ".inference", "PolicyPlan": ".inference",
    "PolicyConfig": ".config",
    "METHODS": ".factory", "method_config": ".factory",
    "ActionLayout": ".actions", "ArmPlan": ".actions",
    "PolicyError": ".errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    # importing the submodule train.py binds the package attribute "train" to that module; rebind it
    # to the function, which is what `from yoto_pipeline.policy import train` means
    globals()[name] = value
    return value

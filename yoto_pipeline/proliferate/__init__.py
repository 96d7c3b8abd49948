"""Demonstration proliferation (paper Sec. IV-B3 and IV-C): inject keyframes into the robots,
auto-rollouts over the placement x instance grid, valid-range measurement and point-cloud level
geometric augmentation into the training zarr stores.

Stage entry points (one per Dagster asset; each writes its files and returns a typed result):

    from yoto_pipeline.proliferate.reference import reference_keyframes   # Keyframes from the teaching
    from yoto_pipeline.proliferate.inject import inject                   # -> InjectedMotion
    from yoto_pipeline.proliferate.rollout import run_rollout             # -> RolloutResult
    from yoto_pipeline.proliferate.augment import build_datasets          # -> DatasetSummary

This package module holds only what every stage shares: the layer's exception type and the
deterministic seeding of random draws.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..artifacts import ArtifactError, read_stage_json


class ProliferationError(RuntimeError):
    """A proliferation stage cannot go on. The message says where: the task, the partition
    (rollout), the keyframe index (0-based) and arm, and why (reason)."""

    def __init__(self, message: str, *, task: str | None = None, partition: str | None = None,
                 keyframe: int | None = None, arm: str | None = None, reason: str = "error"):
        self.task = task
        self.partition = partition
        self.keyframe = keyframe
        self.arm = arm
        self.reason = reason
        where = [x for x in (task, f"partition {partition}" if partition else None,
                             f"keyframe {keyframe}" if keyframe is not None else None,
                             f"arm {arm}" if arm else None) if x]
        super().__init__((f"[{', '.join(where)}] " if where else "") + f"{reason}: {message}")


def read_report(path: str | Path, default_name: str, schema: str, what: str) -> dict:
    """The JSON of one stage result (a file, or a folder holding default_name), checked to be of schema."""
    try:
        return read_stage_json(path, default_name, schema, what)
    except ArtifactError as exc:
        raise ProliferationError(str(exc), reason="io") from exc


def stable_int(text: str) -> int:
    """A 63-bit integer from a string that does not change between processes (hash() does)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def stage_rng(task: str, stage: str, partition: str, seed: int) -> np.random.Generator:
    """The Generator of one (task, stage, partition, seed): every random draw of the layer comes from one."""
    return np.random.default_rng([stable_int(task), stable_int(stage), stable_int(partition), int(seed)])


__all__ = ["ProliferationError", "read_report", "stable_int", "stage_rng"]

"""Checkpoint I/O: one torch file with weights, config, layout and dataset version, one JSON summary
beside it, both written atomically (temporary sibling + os.replace), so a killed run leaves the
previous checkpoint intact.

A checkpoint is either a training state (complete False: weights, EMA weights, optimizer, step,
losses; what a resumed run starts from) or a finished policy (complete True: the weights a policy
plans with, EMA if enabled, and the loss history; no optimizer, so the file stays small).
"""
from __future__ import annotations

import hashlib
import io
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from ..artifacts import ArtifactError, atomic_write_bytes, atomic_write_json, read_json
from .errors import PolicyError

FORMAT = "yoto.policy/1"
CHECKPOINT_FILE = "policy.pt"
SUMMARY_FILE = "policy.json"
LOSS_PLOT_FILE = "loss.png"


@dataclass(frozen=True)
class CheckpointSummary:
    """What train() returns and what policy.json holds (besides the config)."""
    method: str
    checkpoint: str
    summary: str
    loss_plot: str | None
    complete: bool
    step: int
    total_steps: int
    epochs: int
    batch_size: int
    episodes: int
    samples_seen: int           # observations (one encoder pass each)
    noise_samples_seen: int     # (observation, timestep, noise) draws
    final_loss: float | None    # mean of the last 5 % of steps
    train_seconds: float
    samples_per_s: float | None
    resumed_from: tuple[int, ...]
    num_parameters: int
    checkpoint_bytes: int
    checkpoint_sha256: str
    dataset_version: str
    store: str
    spec_hash: str
    config_digest: str
    fingerprint: str
    profile: str
    device: str

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["resumed_from"] = list(self.resumed_from)
        return out


def checkpoint_path(out_dir: str | os.PathLike) -> Path:
    return Path(out_dir) / CHECKPOINT_FILE


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> tuple[int, str]:
    """torch.save into memory, then one atomic write; returns (bytes, sha256)."""
    if payload.get("format") != FORMAT:
        raise PolicyError(f"{path}: refusing to write a payload without format {FORMAT!r}")
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = buf.getvalue()
    try:
        atomic_write_bytes(path, data)
    except ArtifactError as exc:
        raise PolicyError(str(exc)) from exc
    return len(data), hashlib.sha256(data).hexdigest()


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load a checkpoint file (tensors and plain data only: weights_only)."""
    file = Path(path)
    if file.is_dir():
        file = file / CHECKPOINT_FILE
    if not file.exists():
        raise PolicyError(f"{file}: no checkpoint; train the policy first")
    try:
        payload = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise PolicyError(f"{file}: not a readable checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise PolicyError(f"{file}: not a {FORMAT} checkpoint")
    for key in ("config", "layout", "model", "step", "total_steps", "fingerprint", "dataset"):
        if key not in payload:
            raise PolicyError(f"{file}: checkpoint lacks {key!r}")
    return payload


def write_summary(out_dir: str | os.PathLike, summary: CheckpointSummary, config: dict[str, Any],
                  extra: dict[str, Any] | None = None) -> Path:
    body = {"format": FORMAT, **summary.to_json(), "config": config, **(extra or {})}
    try:
        return atomic_write_json(Path(out_dir) / SUMMARY_FILE, body)
    except ArtifactError as exc:
        raise PolicyError(str(exc)) from exc


def read_summary(out_dir: str | os.PathLike) -> dict[str, Any]:
    try:
        data = read_json(Path(out_dir) / SUMMARY_FILE)
    except ArtifactError as exc:
        raise PolicyError(str(exc)) from exc
    if data.get("format") != FORMAT:
        raise PolicyError(f"{Path(out_dir) / SUMMARY_FILE}: not a {FORMAT} summary")
    return data


def summary_from_json(data: dict[str, Any]) -> CheckpointSummary:
    fields = CheckpointSummary.__dataclass_fields__
    kw = {k: data[k] for k in fields}
    kw["resumed_from"] = tuple(kw["resumed_from"])
    return CheckpointSummary(**kw)


def trained_checkpoints(folder: str | os.PathLike) -> dict[str, Path]:
    """method -> checkpoint folder, for every <folder>/<method>/ holding trained weights."""
    root = Path(folder)
    if not root.is_dir():
        return {}
    return {p.name: p for p in sorted(root.iterdir()) if (p / CHECKPOINT_FILE).is_file()}

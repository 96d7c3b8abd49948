"""The training workspace: one policy (a method under a profile) trained from the augmented_dataset
asset folder into one checkpoint folder.

    train(dataset_dir, task_spec, method, profile, out_dir, resume=True) -> CheckpointSummary

- Deterministic: the initial weights, each epoch's episode order and each step's timesteps and
  noise come from seeds derived from (task, "train", method, seed, epoch / step), so the same
  inputs give the same weights, and a resumed run continues exactly as the uninterrupted one.
- Resumable: a training-state checkpoint is written every checkpoint_every_steps steps or
  checkpoint_every_s seconds; a run whose out_dir holds a checkpoint with the same fingerprint
  (config digest, dataset version, store, episodes) continues from it, and returns at once when it
  is already complete. A different fingerprint starts over.
  Bitwise on a CPU with the same thread count; on CUDA, atomics in some backward kernels may
  differ in the last bits.
- Outputs in out_dir: policy.pt (weights + config + layout + dataset version), policy.json (the
  CheckpointSummary and the config), loss.png.
- Progress: the `progress` callback, else the "yoto_pipeline.policy" logger, about 50 times a run.
- Memory: the selected clouds, states and action sequences are held in memory (24,300 episodes x
  1024 points is ~300 MB per cloud kind).
"""
from __future__ import annotations

import hashlib
import logging
import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import torch

from ..artifacts import atomic_write_bytes
from ..dataset.reader import DatasetStore, PolicyDataset, open_store, resolve_store
from ..spec.loader import LoadedTask
from ..spec.models import TaskSpec, TrainingProfile
from .actions import ActionLayout, actions_to_features
from .checkpoint import (CHECKPOINT_FILE, FORMAT, LOSS_PLOT_FILE, SUMMARY_FILE, CheckpointSummary,
                         read_checkpoint, read_summary, save_checkpoint, summary_from_json, write_summary)
from .config import PolicyConfig
from .ema import EMA
from .errors import PolicyError
from .factory import make_policy, method_config, split_scale
from .modeling import DiffusionPolicy
from .plots import loss_curve_png
from .seeding import rng, seed_int

log = logging.getLogger("yoto_pipeline.policy")


@dataclass(frozen=True)
class TrainProgress:
    step: int
    total_steps: int
    epoch: int
    loss: float
    samples_per_s: float
    elapsed_s: float


@dataclass
class TrainingData:
    """Everything the loop indexes, in memory, aligned by dataset position."""
    store: DatasetStore
    layout: ActionLayout
    dataset: PolicyDataset
    points: torch.Tensor   # (N, P, 3)
    labels: torch.Tensor   # (N, P) object index of each point, -1 none
    state: torch.Tensor    # (N, 26)
    feats: torch.Tensor    # (N, S, G, 10)
    episodes: np.ndarray   # store episode ids

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def episodes_hash(self) -> str:
        return hashlib.sha256(self.episodes.astype(np.int64).tobytes()).hexdigest()[:16]


# ---------------------------------------------------------------------- inputs

def _spec(task_spec: TaskSpec | LoadedTask) -> tuple[TaskSpec, str]:
    if isinstance(task_spec, LoadedTask):
        return task_spec.spec, task_spec.spec_hash
    return task_spec, ""


def resolve_config(spec: TaskSpec, method: str | PolicyConfig, profile: str | TrainingProfile) -> PolicyConfig:
    if isinstance(method, PolicyConfig):
        return method
    if isinstance(profile, str):
        if profile not in spec.training.profiles:
            raise PolicyError(f"task {spec.name}: training.profiles has no {profile!r} "
                              f"(profiles: {sorted(spec.training.profiles)})")
        config = method_config(method, profile, spec.training.profiles[profile], spec.training.seed)
    else:
        config = method_config(method, "custom", profile, spec.training.seed)
    return apply_overrides(spec, method, config)


def apply_overrides(spec: TaskSpec, method: str, config: PolicyConfig) -> PolicyConfig:
    """The task file's training.overrides for the method (its base method's first: bidp's apply to
    bidp_x5), each a dotted PolicyConfig field; a field that does not exist or a value it does not
    take is an error naming the task file's field."""
    base, _ = split_scale(method)
    for key in dict.fromkeys([base, method]):
        for field, value in spec.training.overrides.get(key, {}).items():
            try:
                config = config.with_updates(**{field: value})
            except (KeyError, TypeError, ValueError) as exc:
                raise PolicyError(f"task {spec.name}: training.overrides.{key}.{field}: {exc}") from None
    return config


def prepare_data(dataset_dir: str | os.PathLike, spec: TaskSpec, config: PolicyConfig) -> TrainingData:
    """Open the store the config reads, check it belongs to the task, select the training episodes and
    build the in-memory tensors (cloud, state at step 0, action features)."""
    store = open_store(resolve_store(dataset_dir, config.augmented))
    info = store.info
    if info.task != spec.name:
        raise PolicyError(f"{store.path}: the store is for task {info.task!r}, not {spec.name!r}")
    if info.synchronous != spec.synchronous:
        raise PolicyError(f"{store.path}: attrs synchronous={info.synchronous} but task {spec.name} says "
                          f"synchronous={spec.synchronous}")
    names = tuple(o.name for o in spec.objects)
    if info.objects != names:
        raise PolicyError(f"{store.path}: attrs objects {list(info.objects)} differ from the spec's {list(names)}")
    if config.action_anchor == "object" and info.action_anchor is None:
        raise PolicyError(f"{store.path}: {config.method} anchors its actions on objects, but the store has no "
                          f"attrs['action_anchor'] (written before it existed): rebuild the augmented_dataset")
    if config.exclude_held_out:
        episodes = store.episodes_without({o.name: o.held_out for o in spec.objects})
    else:
        episodes = np.arange(info.num_episodes)
    if config.transforms_per_rollout is not None:
        n = config.transforms_per_rollout
        if n > info.multiplier:
            raise PolicyError(f"{store.path}: {config.method} wants {n} transforms per rollout; the store holds "
                              f"x{info.multiplier} (raise the profile's augmentation_multiplier)")
        # episodes of one rollout are consecutive, its transforms in drawing order
        src = store.array("meta/source_rollout")
        first = np.r_[0, np.flatnonzero(np.diff(src)) + 1]
        rank = np.arange(len(src)) - np.repeat(first, np.diff(np.r_[first, len(src)]))
        episodes = episodes[rank[episodes] < n]
    layout = info.action_layout(config.actions, config.arrangement)
    dataset = PolicyDataset(store, layout, config.observation, config.num_points, episodes)
    full = dataset.all()
    feats = torch.from_numpy(actions_to_features(full["action"].numpy()))
    return TrainingData(store, layout, dataset, full["points"], full["labels"], full["state"], feats, episodes)


def _device(config: PolicyConfig) -> torch.device:
    if config.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if config.device == "cuda" and not torch.cuda.is_available():
        raise PolicyError(f"config {config.method}: device 'cuda' asked for but CUDA is not available")
    return torch.device(config.device)


@contextmanager
def _threads(n: int | None) -> Iterator[None]:
    if n is None:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _store_name(location) -> str:
    """augmented.zarr or plain.zarr, for a local path or a URL alike."""
    return str(location).rstrip("/").rsplit("/", 1)[-1]


def lr_at(step: int, total: int, base: float, warmup: int) -> float:
    """Linear warm-up, then cosine decay to 0 (Diffusion Policy's schedule), as a pure function of the
    step so that a resumed run needs no scheduler state."""
    warmup = min(warmup, max(1, total // 20))
    if step < warmup:
        return base * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return base * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def build_policy(config: PolicyConfig, layout: ActionLayout, data: TrainingData | None, task: str,
                 device: torch.device | str = "cpu") -> DiffusionPolicy:
    """Seeded initial weights (drawn on the CPU, so the same on any device), moved to device, with
    the normalizer fitted on the training set there."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed_int(task, "train", config.method, config.seed, "init"))
        model = make_policy(config, layout)
    if data is not None and config.action_anchor == "object":
        model.set_anchors(layout.step_anchors(data.store.info.action_anchor))
    model.to(device)
    if data is not None:
        model.fit_normalizer(data.points.to(device), data.state.to(device), data.feats.to(device),
                             data.labels.to(device))
    return model


def make_optimizer(model: DiffusionPolicy, config: PolicyConfig) -> torch.optim.Optimizer:
    o = config.optim
    kw = dict(lr=o.learning_rate, betas=tuple(o.betas), weight_decay=o.weight_decay)
    try:
        # the fused kernel is ~2.5x faster than the per-tensor loop on a CPU, and deterministic
        return torch.optim.AdamW(model.parameters(), fused=True, **kw)
    except (RuntimeError, TypeError):
        return torch.optim.AdamW(model.parameters(), **kw)


# ---------------------------------------------------------------------- the loop

def train(dataset_dir: str | os.PathLike, task_spec: TaskSpec | LoadedTask, method: str | PolicyConfig,
          profile: str | TrainingProfile, out_dir: str | os.PathLike, resume: bool = True, *,
          step_budget: int | None = None, progress: Callable[[TrainProgress], None] | None = None,
          progress_every: int | None = None) -> CheckpointSummary:
    """Train one policy; see the module docstring. step_budget stops after that many steps of this
    call (writing a resumable checkpoint, complete False) -- for tests and time-sliced runs."""
    spec, spec_hash = _spec(task_spec)
    config = resolve_config(spec, method, profile)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = prepare_data(dataset_dir, spec, config)
    info = data.store.info
    fingerprint = hashlib.sha256("|".join([config.digest(), info.dataset_version, _store_name(info.path),
                                           data.episodes_hash]).encode()).hexdigest()[:16]
    o = config.optim
    steps_per_epoch = math.ceil(len(data) / o.batch_size)
    total = o.epochs * steps_per_epoch

    previous = None
    if resume and (out / CHECKPOINT_FILE).exists():
        try:
            previous = read_checkpoint(out / CHECKPOINT_FILE)
        except PolicyError as exc:
            log.warning("%s; starting over", exc)
        if previous is not None and previous["fingerprint"] != fingerprint:
            log.info("%s: checkpoint fingerprint %s != %s (config or data changed); starting over",
                     out, previous["fingerprint"], fingerprint)
            previous = None
    if previous is not None and previous.get("complete") and (out / SUMMARY_FILE).exists():
        try:
            done = read_summary(out)
        except PolicyError:
            done = None
        if done is not None and done.get("fingerprint") == fingerprint:
            return summary_from_json(done)
        previous = None  # checkpoint without its summary (killed between the two writes): train again

    device = _device(config)
    with _threads(config.threads):
        model = build_policy(config, data.layout, data, spec.name, device)
        start, losses, seconds, resumed = 0, [], 0.0, []
        resuming = previous is not None and not previous.get("complete")
        if resuming:
            model.load_state_dict(previous["model"])
        ema = EMA(model, o.ema_power, o.ema_max_decay) if o.ema else None
        optimizer = make_optimizer(model, config)
        if resuming:
            if ema is not None and previous.get("ema") is not None:
                ema.model.load_state_dict(previous["ema"])
            optimizer.load_state_dict(previous["optimizer"])
            start = int(previous["step"])
            losses = previous["losses"].tolist()
            seconds = float(previous["train_seconds"])
            resumed = list(previous.get("resumed_from", [])) + [start]
            log.info("%s: resuming %s at step %d of %d", out, config.method, start, total)
        points, state, feats = data.points.to(device), data.state.to(device), data.feats.to(device)
        labels = data.labels.to(device)
        stop = total if step_budget is None else min(total, start + step_budget)
        every = progress_every or max(1, total // 50)
        base = (spec.name, "train", config.method, config.seed)
        perm_epoch, perm = -1, None
        t0 = time.perf_counter()
        last_ckpt_t, last_ckpt_step = t0, start
        model.train()

        def payload(complete: bool) -> dict:
            weights = (ema.model if ema is not None else model).state_dict() if complete else model.state_dict()
            return {"format": FORMAT, "complete": complete, "config": config.to_json_dict(),
                    "layout": {"kind": data.layout.kind, "arrangement": data.layout.arrangement,
                               "motion_mask": [list(m) for m in data.layout.motion_mask],
                               "synchronous": data.layout.synchronous, "dense_horizon": data.layout.dense_horizon},
                    "fingerprint": fingerprint, "step": step_done, "total_steps": total,
                    "model": _cpu(weights),
                    "ema": None if complete or ema is None else _cpu(ema.model.state_dict()),
                    "optimizer": None if complete else optimizer.state_dict(),
                    "losses": torch.tensor(losses, dtype=torch.float32),
                    "train_seconds": seconds + (time.perf_counter() - t0),
                    "resumed_from": resumed,
                    "dataset": {"version": info.dataset_version, "store": str(info.path), "task": info.task,
                                "spec_hash": info.spec_hash, "episodes": int(len(data)),
                                "episodes_hash": data.episodes_hash}}

        step_done = start
        for step in range(start, stop):
            epoch, within = divmod(step, steps_per_epoch)
            if epoch != perm_epoch:
                perm = rng(*base, "epoch", epoch).permutation(len(data))
                perm_epoch = epoch
            idx = torch.from_numpy(perm[within * o.batch_size:(within + 1) * o.batch_size]).to(device)
            gen = torch.Generator().manual_seed(seed_int(*base, "step", step))
            loss = model.compute_loss(points[idx], state[idx], feats[idx], gen, labels[idx])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if o.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), o.grad_clip)
            lr = lr_at(step, total, o.learning_rate, o.warmup_steps)
            for group in optimizer.param_groups:
                group["lr"] = lr
            optimizer.step()
            if ema is not None:
                ema.update(model, step)
            value = float(loss.detach())
            if not math.isfinite(value):
                raise PolicyError(f"{config.method}: loss became {value} at step {step} (epoch {epoch})")
            losses.append(value)
            step_done = step + 1
            now = time.perf_counter()
            if step_done % every == 0 or step_done == stop:
                elapsed = now - t0
                report = TrainProgress(step_done, total, epoch, value,
                                       (step_done - start) * o.batch_size / max(elapsed, 1e-9), elapsed)
                if progress is not None:
                    progress(report)
                else:
                    log.info("%s %s: step %d/%d epoch %d loss %.4g (%.1f obs/s)", spec.name, config.method,
                             report.step, report.total_steps, report.epoch, report.loss, report.samples_per_s)
            if step_done < stop and (step_done - last_ckpt_step >= o.checkpoint_every_steps
                                     or now - last_ckpt_t >= o.checkpoint_every_s):
                save_checkpoint(out / CHECKPOINT_FILE, payload(False))
                last_ckpt_t, last_ckpt_step = now, step_done

        complete = step_done >= total
        run_seconds = time.perf_counter() - t0
        nbytes, sha = save_checkpoint(out / CHECKPOINT_FILE, payload(complete))
        seconds += run_seconds
        seen = sum(min(o.batch_size, len(data) - (s % steps_per_epoch) * o.batch_size) for s in range(step_done))
        tail = losses[-max(1, len(losses) // 20):] if losses else []
        png = loss_curve_png(np.asarray(losses), o.batch_size, f"{spec.name} / {config.method} ({config.profile})")
        atomic_write_bytes(out / LOSS_PLOT_FILE, png)
        summary = CheckpointSummary(
            method=config.method, checkpoint=str(out / CHECKPOINT_FILE), summary=str(out / SUMMARY_FILE),
            loss_plot=str(out / LOSS_PLOT_FILE), complete=complete, step=step_done, total_steps=total,
            epochs=o.epochs, batch_size=o.batch_size, episodes=len(data), samples_seen=int(seen),
            noise_samples_seen=int(seen * o.noise_draws), final_loss=float(np.mean(tail)) if tail else None,
            train_seconds=round(seconds, 3),
            samples_per_s=round((step_done - start) * o.batch_size / run_seconds, 2) if step_done > start else None,
            resumed_from=tuple(resumed), num_parameters=model.num_parameters(), checkpoint_bytes=nbytes,
            checkpoint_sha256=sha, dataset_version=info.dataset_version, store=str(info.path),
            spec_hash=spec_hash or info.spec_hash, config_digest=config.digest(), fingerprint=fingerprint,
            profile=config.profile, device=str(device))
        write_summary(out, summary, config.to_json_dict(),
                      {"layout": data.layout.describe(), "task": spec.name})
    return summary


def _cpu(state: dict) -> dict:
    return {k: v.detach().cpu() for k, v in state.items()}

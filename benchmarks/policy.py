"""Policy training throughput, planning latency and checkpoint size per method, as markdown rows.

    python benchmarks/policy.py [--task task_specs/pull_drawer.yaml] [--dataset DIR] [--preset quick]
                                [--batch 64] [--points N] [--steps 6] [--threads 2] [--plans 30]

For each method (default: bidp, dp3, equibot; --methods to choose, e.g. bidp_table3_id1), with the
architecture of --preset ("quick": the compact CPU networks, "paper": the paper's sizes):

- training samples/s: forward + backward + AdamW step at --batch observations, --threads threads
  (median of --steps timed steps after 3 warm-up steps), per wall second and per CPU second of
  the process (the latter is what other load on a shared machine disturbs least); each
  observation carries noise_draws (timestep, noise) samples through the U-Net;
- planning latency: one full LoadedPolicy.plan (traced encoder + 8 DDIM steps, decoding) from a
  (P, 3) cloud, torch.set_num_threads(1), median of --plans calls, wall and CPU time;
- checkpoint size: the finished policy.pt that train() writes (one epoch on the store).

Data: --dataset (an augmented_dataset folder of --task) or, by default, a synthetic store of the
task's objects and motion mask (tests/dataset_fixtures.py), --points points per cloud (default the
task's quick profile).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from yoto_pipeline.policy.factory import method_config  # noqa: E402
from yoto_pipeline.policy.inference import LoadedPolicy  # noqa: E402
from yoto_pipeline.policy.train import build_policy, make_optimizer, prepare_data, train  # noqa: E402
from yoto_pipeline.spec.loader import load_task  # noqa: E402
from yoto_pipeline.spec.models import TrainingProfile  # noqa: E402


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def synthetic_dataset(task, folder: Path, points: int) -> Path:
    from dataset_fixtures import ToyTask, write_dataset_dir
    return write_dataset_dir(folder, ToyTask.from_spec(task.spec), rollouts=8, multiplier=7, num_points=points)


def _clocks():
    return time.perf_counter(), time.process_time()


def train_rate(config, data, task_name: str, steps: int, threads: int) -> tuple[float, float, int]:
    """(observations per wall second, observations per CPU second of this process, parameters).
    The CPU-time rate is what the machine's other load disturbs least."""
    torch.set_num_threads(threads)
    model = build_policy(config, data.layout, data, task_name).train()
    opt = make_optimizer(model, config)
    B = config.optim.batch_size
    rng = np.random.default_rng(0)
    wall, cpu = [], []
    for i in range(steps + 3):
        idx = torch.from_numpy(rng.integers(0, len(data), B))
        gen = torch.Generator().manual_seed(i)
        w, c = _clocks()
        loss = model.compute_loss(data.points[idx], data.state[idx], data.feats[idx], gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 3:  # the first steps allocate and initialize kernels
            w2, c2 = _clocks()
            wall.append(w2 - w)
            cpu.append(c2 - c)
    return B / statistics.median(wall), B / statistics.median(cpu), model.num_parameters()


def plan_latency_ms(config, data, task_name: str, plans: int) -> tuple[float, float]:
    """(median wall ms, median CPU ms) of LoadedPolicy.plan on one thread."""
    torch.set_num_threads(1)
    model = build_policy(config, data.layout, data, task_name)
    policy = LoadedPolicy(model, config, data.layout, {"dataset": {"version": "bench"}})
    cloud = data.points[0].numpy()
    state = data.state[0].numpy()
    labels = data.labels[0].numpy()
    for _ in range(5):
        policy.plan(cloud, state, labels=labels)
    wall, cpu = [], []
    for i in range(plans):
        w, c = _clocks()
        policy.plan(cloud, state, seed=i, labels=labels)
        w2, c2 = _clocks()
        wall.append(w2 - w)
        cpu.append(c2 - c)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def checkpoint_bytes(config, dataset: Path, task, threads: int) -> int:
    torch.set_num_threads(threads)
    cfg = config.with_updates(**{"optim.epochs": 1, "optim.batch_size": 64})
    with tempfile.TemporaryDirectory() as out:
        return train(dataset, task, cfg, "bench", out, resume=False).checkpoint_bytes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", type=Path, default=REPO / "task_specs" / "pull_drawer.yaml")
    ap.add_argument("--dataset", type=Path, default=None)
    ap.add_argument("--methods", nargs="+", default=["bidp", "dp3", "equibot"])
    ap.add_argument("--preset", choices=["quick", "paper"], default="quick")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--points", type=int, default=None)
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--plans", type=int, default=30)
    args = ap.parse_args(argv)

    task = load_task(args.task)
    points = args.points or task.spec.training.profiles["quick"].num_points
    tmp = tempfile.TemporaryDirectory()
    dataset = args.dataset or synthetic_dataset(task, Path(tmp.name) / "data", points)
    profile = TrainingProfile(epochs=1, batch_size=args.batch, num_points=points)

    rows = []
    for method in args.methods:
        cfg = method_config(method, args.preset, profile, task.spec.training.seed).with_updates(
            exclude_held_out=False)
        data = prepare_data(dataset, task.spec, cfg)
        rate, cpu_rate, params = train_rate(cfg, data, task.name, args.steps, args.threads)
        latency, cpu_latency = plan_latency_ms(cfg, data, task.name, args.plans)
        size = checkpoint_bytes(cfg, dataset, task, args.threads)
        enc = cfg.encoder
        arch = (f"VN {enc.hidden}x{enc.layers} knn {enc.knn}" if enc.kind == "sim3_vn"
                else f"MLP {'-'.join(map(str, enc.widths))}") + f", U-Net {'-'.join(map(str, cfg.unet.down_dims))}"
        rows.append((method, arch, cfg.observation, data.layout.describe().split(":")[0],
                     f"{data.layout.steps}x{data.layout.groups}", params, rate, cpu_rate, cfg.optim.noise_draws,
                     latency, cpu_latency, size))

    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"## Policy training and planning ({args.task.stem}, preset {args.preset}, {now})\n")
    print(f"Machine: {cpu_model()}, nproc {os.cpu_count()}, load average {load:.1f} at the end, torch "
          f"{torch.__version__}. Data: {'synthetic store' if args.dataset is None else args.dataset}, "
          f"{points} points. Training: batch {args.batch}, {args.threads} threads, median of {args.steps} "
          f"steps. Planning: 1 thread, 8 DDIM steps, median of {args.plans} plans.\n")
    print("| method | networks | cloud | actions | S x G | parameters | train obs/s (per CPU-s) | noise draws "
          "| plan ms (CPU ms) | checkpoint MB |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m, arch, obs, kind, sg, params, rate, cpu_rate, draws, lat, cpu_lat, size in rows:
        print(f"| {m} | {arch} | {obs} | {kind} | {sg} | {params / 1e6:.2f} M | {rate:.0f} ({cpu_rate:.0f}) | {draws} "
              f"| {lat:.1f} ({cpu_lat:.1f}) | {size / 2**20:.1f} |")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""BiDP's equivariant frame and what it does to learning: train BiDP on one augmented_dataset folder with
each frame kind (encoder.frame: gravity, the default; frozen, a randomly initialized VN network's) and
report how far its plans land from its own training episodes, and how far the frame turns between them.

    python benchmarks/policy_frame.py [runs/pull_drawer/augmented_dataset] [--task pull_drawer] [--epochs 300]

Every episode trains (no held-out instances dropped), the quick preset's network, lr 1e-3, one thread."""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from yoto_pipeline.policy import load_policy, train  # noqa: E402
from yoto_pipeline.policy.factory import method_config  # noqa: E402
from yoto_pipeline.policy.train import prepare_data  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.spec.models import TrainingProfile  # noqa: E402


def frame_yaw_deg(policy, clouds: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        R = policy.model.encoder.pose(torch.from_numpy(clouds))[2].numpy()
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", default=str(REPO / "runs" / "pull_drawer" / "augmented_dataset"))
    ap.add_argument("--task", default="pull_drawer")
    ap.add_argument("--epochs", type=int, default=300)
    ap.add_argument("--batch", type=int, default=20)
    ap.add_argument("--points", type=int, default=256)
    a = ap.parse_args()
    task = load_task(REPO / "task_specs" / f"{a.task}.yaml")
    profile = TrainingProfile(epochs=a.epochs, batch_size=a.batch, num_points=a.points, learning_rate=1e-3)
    print("| frame | steps | final loss | plan error on training episodes, mm (mean / max) | frame yaw spread, deg |")
    print("|---|---|---|---|---|")
    for frame in ("gravity", "frozen"):
        cfg = method_config("bidp", "quick", profile, 0).with_updates(
            **{"exclude_held_out": False, "threads": 1, "optim.warmup_steps": 20, "encoder.frame": frame})
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            s = train(a.dataset, task, cfg, "quick", out, resume=False)
            policy = load_policy(out)
            data = prepare_data(a.dataset, task.spec, cfg)
            clouds = data.store.clouds("object")[data.episodes]
            errors = [np.linalg.norm(policy.plan(clouds[n], data.store.initial_state()[e]).paired[..., :3]
                                     - data.store.keyposes()[e][..., :3], axis=-1)
                      for n, e in enumerate(data.episodes)]
            err = np.asarray(errors) * 1000
            yaw = frame_yaw_deg(policy, np.stack([c[:a.points] for c in clouds]).astype(np.float32))
            spread = float(np.max(np.abs((yaw - yaw[0] + 180) % 360 - 180)))
            print(f"| {frame} | {s.step} | {s.final_loss:.4f} | {err.mean():.1f} / {err.max():.1f} | {spread:.1f} |"
                  f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

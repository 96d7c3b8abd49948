"""BiDP's equivariant frame and action anchors, and what they do to learning: train BiDP on one
augmented_dataset folder per variant and report how far its plans land from the demonstrations' keyposes,
on its own training episodes and on the episodes of the held-out instances (never trained on: the
instances the OOD evaluation uses), and how far the frame turns between episodes.

Variants (PolicyConfig encoder.frame / action_anchor): gravity frame + cloud centroid (the default until
2026-12-15), frozen random-VN frame + cloud centroid (before that), workcell frame + cloud centroid,
workcell frame + object anchors (the default since 2026-12-15), object frame (the workcell frame turned
with the cloud's principal axis, pointnet.object_frame) + object anchors.

    python benchmarks/policy_frame.py [runs/pull_drawer/augmented_dataset] [--task pull_drawer] [--epochs 40]
        [--profile cpu] [--variants gravity/cloud,workcell/cloud,workcell/object] [--sample 60]
        [--closed-loop runs/pull_drawer/injected_motion]

The network and optimiser are the profile's (cpu by default: 40 epochs at lr 1e-3), one thread. With
--closed-loop, each variant also runs the profile's evaluation protocol in the sim (evaluate/run.py)
and the row gets its in-distribution and held-out-instance success."""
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


def frame_yaw_deg(policy, clouds: np.ndarray, states: np.ndarray) -> np.ndarray:
    model = policy.model
    with torch.no_grad():
        ref = model._reference(torch.from_numpy(states.astype(np.float32)))
        R = model.encoder.pose(torch.from_numpy(clouds), reference=ref)[2].numpy()
    return np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def plan_errors_mm(policy, store, episodes: np.ndarray) -> np.ndarray:
    """Position error of every moving arm's keypose, mm, over the given episodes."""
    clouds, labels = store.clouds("object"), store.array("meta/point_object")
    states, keyposes, moved = store.initial_state(), store.keyposes(), store.array("data/moved")
    K = store.info.keyframe_count
    out = []
    for e in episodes:
        plan = policy.plan(clouds[e], states[e], seed=int(e), labels=labels[e])
        d = np.linalg.norm(plan.paired[..., :3] - keyposes[e][..., :3], axis=-1) * 1000
        out.append(d[moved[e * K:(e + 1) * K].astype(bool)])
    return np.concatenate(out) if out else np.zeros(0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", default=str(REPO / "runs" / "pull_drawer" / "augmented_dataset"))
    ap.add_argument("--task", default="pull_drawer")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--epochs", type=int, default=None, help="override the profile's epochs")
    ap.add_argument("--variants", default="gravity/cloud,workcell/cloud,workcell/object")
    ap.add_argument("--sample", type=int, default=60, help="episodes per split whose plans are scored")
    ap.add_argument("--closed-loop", default=None, help="an injected_motion folder: also evaluate in the sim")
    a = ap.parse_args()
    task = load_task(REPO / "task_specs" / f"{a.task}.yaml")
    profile = task.spec.training.profiles[a.profile]
    rng = np.random.default_rng(0)
    print("| frame / anchor | steps | final loss | training episodes: mm mean / median / p90 | held-out instances: "
          "mm mean / median / p90 | frame yaw spread, deg |" + (" closed loop ID | OOD |" if a.closed_loop else ""))
    print("|---|---|---|---|---|---|" + ("---|---|" if a.closed_loop else ""))
    for variant in a.variants.split(","):
        frame, anchor = variant.split("/")
        upd = {"threads": 1, "encoder.frame": frame, "action_anchor": anchor}
        if a.epochs:
            upd["optim.epochs"] = a.epochs
        cfg = method_config("bidp", a.profile, profile, 0).with_updates(**upd)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            s = train(a.dataset, task, cfg, a.profile, out, resume=False)
            policy = load_policy(out)
            data = prepare_data(a.dataset, task.spec, cfg)
            store = data.store
            trained = data.episodes
            held = np.setdiff1d(np.arange(store.info.num_episodes), trained)
            pick = lambda ep: np.sort(rng.choice(ep, min(a.sample, len(ep)), replace=False)) if len(ep) else ep  # noqa: E731
            tr, ho = plan_errors_mm(policy, store, pick(trained)), plan_errors_mm(policy, store, pick(held))
            fmt = lambda e: f"{e.mean():.1f} / {np.median(e):.1f} / {np.percentile(e, 90):.1f}" if len(e) else "-"  # noqa: E731
            yaw = frame_yaw_deg(policy, store.clouds("object")[trained][:, :cfg.num_points].astype(np.float32),
                                store.initial_state()[trained])
            spread = float(np.max(np.abs((yaw - yaw[0] + 180) % 360 - 180)))
            loop = ""
            if a.closed_loop:
                from yoto_pipeline.evaluate.run import evaluate
                rep = evaluate(task, {"bidp": Path(out)}, a.profile, Path(out) / "eval", injected=Path(a.closed_loop),
                               videos_per_outcome=0)
                sp = rep.methods["bidp"].splits
                loop = "".join(f" {sp[k].successes}/{sp[k].n} |" if k in sp else " - |" for k in ("id", "ood"))
            print(f"| {frame} / {anchor} | {s.step} | {s.final_loss:.4f} | {fmt(tr)} | {fmt(ho)} | {spread:.1f} |"
                  f"{loop}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

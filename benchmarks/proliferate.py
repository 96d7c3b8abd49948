"""Proliferation throughput (paper Table I's auto-rollout and geometric-transform rows), as markdown.

    python benchmarks/proliferate.py [--tasks pull_drawer,...] [--rollouts 8] [--workers 2] [--no-video]
                                     [--verify 4] [--out DIR]

Per task (default: the paper's five): the reference keyframes (the teaching) are injected and
replayed; `rollouts` partitions (rollout.select_partitions: spread over grid and instances) are
auto-rolled out by `workers` processes -- the whole stage: scene, stereo observation through the
perception code, execution with substep scoring, arrays, mp4 (unless --no-video) -- and timed
from the first to the last result (the workers are started and warmed up first). Then the
datasets stage runs for the quick and the paper profile on those rollouts (plain + augmented
stores), and random batches of 64 episodes are read back from the paper store through zarr.
--verify N re-executes N augmented episodes in simulation (objects placed as the transform says,
the augmented keyposes) and counts those whose substeps all pass.

Table 1 (rollouts): verified rollouts per minute, successes, mean wall seconds per phase, the
workers' CPU seconds per rollout and the rate they allow when the workers have their cores to
themselves (workers x 60 / CPU s: on a shared machine the wall-clock rate is the other jobs' too).
Table 2 (datasets): augmented demonstrations per second of the transform + zarr write (and with
the per-rollout reach check, also by CPU time), the reach check's seconds, bytes per
demonstration, random-batch read rate.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
# Mesa's software rasterizer renders in the calling thread: with every core busy with a worker, its
# helper threads only add CPU (a 320x240 frame: 13 ms of CPU instead of 20; 640x480: 27 instead of 48)
os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402

PAPER_TASKS = ["pull_drawer", "pour_water", "unscrew_bottle", "uncover_lid", "open_box"]
_W: dict = {}


def _init(task_file: str, injected_dir: str) -> None:
    from yoto_pipeline.proliferate.inject import InjectedMotion
    from yoto_pipeline.proliferate.rollout import warm_up_rendering
    from yoto_pipeline.spec import load_task
    _W["task"] = load_task(task_file)
    _W["injected"] = InjectedMotion.load(injected_dir)
    warm_up_rendering()


def _warm(key: str) -> int:
    """A worker's warm-up (not timed): its GL context, the imports and first calls of the
    perception stack (OpenCV, open3d), the video encoder -- one observation of a partition's scene."""
    if _W.get("warm"):
        return os.getpid()
    import imageio_ffmpeg  # noqa: F401
    from yoto_pipeline.proliferate.rollout import RolloutCamera, observe_initial, parse_partition
    from yoto_pipeline.world.scene import build_scene
    task = _W["task"]
    grid, instances = parse_partition(task.spec, key)
    poses = {n: task.spec.placement.objects[n].grid[grid[n]] for n in grid}
    scene = build_scene(task, instances, poses)
    camera = RolloutCamera(scene)
    try:
        observe_initial(task, scene, scene.make_data(), instances, poses, renderer=camera)
    finally:
        camera.close()
    _W["warm"] = True
    return os.getpid()


def _rollout(args: tuple[str, str, bool]) -> dict:
    from yoto_pipeline.proliferate.rollout import run_rollout
    key, out_dir, video = args
    c0 = time.process_time()
    r = run_rollout(_W["task"], _W["injected"], key, out_dir, video=video)
    return {"key": key, "success": r.success, "timings": {**r.timings, "cpu_s": time.process_time() - c0},
            "summary": r.summary()}


def _verify(args: tuple) -> bool:
    from yoto_pipeline.proliferate.rollout import execute_rollout
    from yoto_pipeline.spec.models import Pose2D
    instances, poses = args
    p = {n: Pose2D(xy=(x, y), yaw_deg=yaw) for n, (x, y, yaw) in poses.items()}
    return execute_rollout(_W["task"], _W["injected"], instances, p, None, partition="augmented", video=False).success


def read_rate(store: Path, batch: int = 64, batches: int = 30, seed: int = 0) -> float:
    """Episodes per second of random batches read through zarr: the object and scene clouds and the
    episodes' action and state rows."""
    import zarr
    g = zarr.open_group(str(store), mode="r")
    E = g["meta/episode_ends"].shape[0]
    K = int(g.attrs["keyframe_count"])
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    n = 0
    for _ in range(batches):
        idx = np.sort(rng.choice(E, min(batch, E), replace=False))
        steps = (idx[:, None] * K + np.arange(K)).ravel()
        g["meta/point_cloud"].get_orthogonal_selection((idx, slice(None), slice(None)))
        g["meta/scene_point_cloud"].get_orthogonal_selection((idx, slice(None), slice(None)))
        g["meta/point_object"].get_orthogonal_selection((idx, slice(None)))
        g["data/action"].get_orthogonal_selection((steps, slice(None)))
        g["data/state"].get_orthogonal_selection((steps, slice(None)))
        n += len(idx)
    return n / (time.perf_counter() - t0)


def bench_task(name: str, args, root: Path) -> tuple[dict, list[dict]]:
    from yoto_pipeline.dataset import layout
    from yoto_pipeline.proliferate.augment import build_datasets
    from yoto_pipeline.proliferate.inject import inject
    from yoto_pipeline.proliferate.reference import reference_keyframes
    from yoto_pipeline.proliferate.rollout import select_partitions
    from yoto_pipeline.spec import load_task

    task_file = REPO / "task_specs" / f"{name}.yaml"
    task = load_task(task_file)
    inj_dir = root / name / "injected_motion"
    t0 = time.perf_counter()
    motion = inject(task, reference_keyframes(task), inj_dir, video=False)
    inject_s = time.perf_counter() - t0
    keys = select_partitions(task.spec, args.rollouts)
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers, initializer=_init, initargs=(str(task_file), str(inj_dir))) as pool:
        pool.map(_warm, [keys[0]] * (args.workers * 2), chunksize=1)
        t1 = time.perf_counter()
        results = pool.map(_rollout, [(k, str(root / name / "rollouts" / k), not args.no_video) for k in keys],
                           chunksize=1)
        wall = time.perf_counter() - t1
        ok = [r for r in results if r["success"]]
        verified = None
        folders = [root / name / "rollouts" / r["key"] for r in results]
        datasets = {}
        for prof in ("quick", "paper"):
            datasets[prof] = build_datasets(task, folders, prof, root / name / f"augmented_dataset_{prof}")
        if args.verify and ok:
            import zarr
            g = zarr.open_group(str(root / name / "augmented_dataset_paper" / layout.AUGMENTED_STORE), mode="r")
            E = g["meta/episode_ends"].shape[0]
            pick = np.random.default_rng(1).choice(E, min(args.verify, E), replace=False)
            src = g["meta/source_rollout"][:]
            tr = g["meta/object_transform"][:]
            inst = g["meta/instance"][:]
            used = datasets["paper"].rollouts_used
            from yoto_pipeline.proliferate.rollout import RolloutResult
            jobs = []
            for e in pick:
                r = RolloutResult.load(root / name / "rollouts" / used[src[e]])
                instances = {o.name: o.instances[int(inst[e, j])].category for j, o in enumerate(task.spec.objects)}
                poses = {o.name: (r.poses[o.name][0] + float(tr[e, j, 0]), r.poses[o.name][1] + float(tr[e, j, 1]),
                                  r.poses[o.name][2] + float(np.degrees(tr[e, j, 2])))
                         for j, o in enumerate(task.spec.objects)}
                jobs.append((instances, poses))
            verified = (sum(pool.map(_verify, jobs, chunksize=1)), len(jobs))
    row = {"task": name, "inject_s": inject_s, "replay": motion.substeps_passed, "n": len(keys), "ok": len(ok),
           "wall_s": wall, "per_min": len(ok) / wall * 60.0,
           "phases": {p: statistics.mean(r["timings"].get(p, 0.0) for r in results)
                      for p in ("observe_s", "execute_s", "write_s", "total_s", "cpu_s")},
           "fails": [r["summary"] for r in results if not r["success"]], "verified": verified}
    drows = []
    for prof, s in datasets.items():
        tm = s.timings
        store = root / name / f"augmented_dataset_{prof}" / layout.AUGMENTED_STORE
        drows.append({"task": name, "profile": prof, "rollouts": len(s.rollouts_used), "multiplier": s.multiplier,
                      "points": s.num_points, "episodes": s.augmented.episodes,
                      "write_rate": s.augmented.episodes / tm["augment_write_s"],
                      "with_reach_rate": s.augmented.episodes / (tm["augment_write_s"] + tm["reach_s"]),
                      "cpu_rate": s.augmented.episodes / (tm["augment_write_cpu_s"] + tm["reach_cpu_s"]),
                      "reach_s": tm["reach_s"],
                      "stage_rate": s.augmented.episodes / tm["total_s"],
                      "bytes": s.augmented.bytes / s.augmented.episodes, "read": read_rate(store)})
    return row, drows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=",".join(PAPER_TASKS))
    ap.add_argument("--rollouts", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--verify", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="keep the outputs here (default: a temporary folder)")
    args = ap.parse_args(argv)
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    tmp = None
    root = args.out
    if root is None:
        tmp = tempfile.TemporaryDirectory(prefix="yoto-bench-prolif-")
        root = Path(tmp.name)
    rows, drows = [], []
    for name in [t for t in args.tasks.split(",") if t]:
        r, d = bench_task(name, args, root)
        rows.append(r)
        drows += d
        print(f"# {name}: {r['ok']}/{r['n']} rollouts, {r['per_min']:.1f}/min; fails: {r['fails']}", file=sys.stderr,
              flush=True)
    print(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{args.workers} rollout workers, video {'off' if args.no_video else 'on'}\n")
    print("| task | replay substeps | rollouts ok / run | verified rollouts per minute | observe s | execute s "
          "| write+video s | total s per rollout | CPU s per rollout | per minute, CPU-bound on the free cores "
          "| augmented re-executed ok |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        p = r["phases"]
        v = "" if r["verified"] is None else f"{r['verified'][0]}/{r['verified'][1]}"
        cpu_rate = min(args.workers, os.cpu_count() or 1) * 60.0 / p["cpu_s"] if p["cpu_s"] > 0 else 0.0
        print(f"| {r['task']} | {r['replay']} | {r['ok']}/{r['n']} | {r['per_min']:.1f} | {p['observe_s']:.2f} | "
              f"{p['execute_s']:.2f} | {p['write_s']:.2f} | {p['total_s']:.2f} | {p['cpu_s']:.2f} | {cpu_rate:.1f} "
              f"| {v} |")
    print("\n| task | profile | rollouts x multiplier | points | augmented demos/s (transform + zarr write) "
          "| with reach check | with reach check, CPU time | reach s | whole stage | bytes/demo "
          "| random-batch read (episodes/s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for d in drows:
        print(f"| {d['task']} | {d['profile']} | {d['rollouts']} x {d['multiplier']} | {d['points']} | "
              f"{d['write_rate']:.0f} | {d['with_reach_rate']:.0f} | {d['cpu_rate']:.0f} | {d['reach_s']:.3f} | "
              f"{d['stage_rate']:.0f} | {d['bytes']:.0f} | {d['read']:.0f} |")
    if tmp is not None:
        tmp.cleanup()
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

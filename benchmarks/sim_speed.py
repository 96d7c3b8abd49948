"""Simulation and rendering speed of every task's workcell, printed as a markdown table.

    python benchmarks/sim_speed.py [FOLDER ...] [--repeats 3] [--sim-seconds 2] [--frames 10]

For each task file that builds (default folder: $YOTO_TASK_SPECS or task_specs/): idle physics
steps per second (arms holding home, objects at the teaching placement; sim_seconds of simulated
time, median of `repeats`) and offscreen render time per frame at the camera size (left RGB and
left depth, median over `frames` after one warm-up frame). Files that do not build are listed
with the reason. Exits 1 when no task builds.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # works before `pip install -e .` too
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from yoto_pipeline.artifacts import step_rate  # noqa: E402
from yoto_pipeline.spec import SpecError, discover_task_files, load_task  # noqa: E402
from yoto_pipeline.world.render import SceneRenderer  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _median_ms(fn, frames: int) -> float:
    fn()  # warm-up: the first frame uploads textures and compiles shaders
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def bench_task(path: Path, repeats: int, sim_seconds: float, frames: int) -> dict:
    task = load_task(path)
    scene = build_scene(task)
    model = scene.model
    rates = []
    for _ in range(repeats):
        data = scene.make_data()
        rates.append(step_rate(model, data, sim_seconds=sim_seconds)["steps_per_s"])
    steps = statistics.median(rates)
    data = scene.make_data()
    with SceneRenderer.for_scene(scene) as r:
        rgb_ms = _median_ms(lambda: r.rgb(data, "left"), frames)
        depth_ms = _median_ms(lambda: r.depth(data, "left"), frames)
    cam = task.workcell.camera
    return {"task": task.name, "file": path.name, "nbody": model.nbody, "ngeom": model.ngeom, "nu": model.nu,
            "steps_per_s": steps, "realtime": steps * model.opt.timestep, "spread": (min(rates), max(rates)),
            "size": f"{cam.width}x{cam.height}", "rgb_ms": rgb_ms, "depth_ms": depth_ms}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="*", type=Path,
                    default=[Path(os.environ.get("YOTO_TASK_SPECS") or REPO / "task_specs")])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sim-seconds", type=float, default=2.0)
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args(argv)

    rows, failed = [], []
    for folder in args.folders:
        for path in discover_task_files(folder):
            try:
                rows.append(bench_task(path, args.repeats, args.sim_seconds, args.frames))
            except (SpecError, ValueError, RuntimeError, ImportError) as exc:
                failed.append((path, f"{type(exc).__name__}: {str(exc).splitlines()[0]}"))

    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    print(f"## Simulation and rendering speed ({now})\n")
    print(f"Machine: {cpu_model()}, nproc {usable_cpus()} (os.cpu_count {os.cpu_count()}), "
          f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}.")
    print(f"Idle physics: {args.sim_seconds:g} s simulated, median of {args.repeats} (min-max in brackets); "
          f"render: median of {args.frames} frames after one warm-up.\n")
    print("| task | bodies | geoms | actuators | steps/s | x real time | image | RGB ms/frame | depth ms/frame |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lo, hi = r["spread"]
        print(f"| {r['task']} | {r['nbody']} | {r['ngeom']} | {r['nu']} | {r['steps_per_s']:,.0f} "
              f"({lo:,.0f}-{hi:,.0f}) | {r['realtime']:.1f} | {r['size']} | {r['rgb_ms']:.1f} | {r['depth_ms']:.1f} |")
    for path, why in failed:
        print(f"\nNot built: {path} -- {why}")
    if not rows:
        print(f"\nNo task file builds in {', '.join(str(f) for f in args.folders)}.", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

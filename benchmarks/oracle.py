"""Oracle check of every task: the teaching keyposes executed by the robots, printed as markdown.

    python benchmarks/oracle.py [FOLDER ...] [--teaching-only] [--idle-seconds 2]

For each task file (default folder: $YOTO_TASK_SPECS or task_specs/) and every instance
combination (product over the objects' instances; --teaching-only: the teaching instances only),
the scene is built at the nominal placement, the teaching keyposes run through the bimanual
executor and each substep is scored at its end keyframe, CALVIN style (world/predicates.py).
Table 1: task, instances, substeps passed / total, first failure, sim seconds, wall seconds.
Table 2, per task scene: idle physics steps/s (arms holding home) and steps/s while executing
(physics only, and including the executor's per-step Python), plus the oracle's average length
and success rate. A task whose objects cannot be built yet is listed with the reason and skipped.
Exits 1 when no task could be run.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # works before `pip install -e .` too

import mujoco  # noqa: E402

from yoto_pipeline.oracle import (OracleError, instance_combinations, run_oracle,  # noqa: E402
                                  teaching_instances)
from yoto_pipeline.spec import SpecError, discover_task_files, load_task  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402


def idle_steps_per_s(scene, sim_seconds: float) -> float:
    data = scene.make_data()
    n = max(1, int(round(sim_seconds / scene.model.opt.timestep)))
    t0 = time.perf_counter()
    mujoco.mj_step(scene.model, data, nstep=n)
    return n / (time.perf_counter() - t0)


def _short(text: str, n: int = 90) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= n else text[: n - 1] + "…"


def bench_task(path: Path, teaching_only: bool, idle_seconds: float) -> tuple[list[dict], dict]:
    task = load_task(path)
    combos = [teaching_instances(task.spec)] if teaching_only else instance_combinations(task.spec)
    scene = build_scene(task, combos[0])  # fails early when an object kind is not buildable
    idle = statistics.median(idle_steps_per_s(scene, idle_seconds) for _ in range(3))
    rows = []
    for combo in combos:
        result = run_oracle(task, combo)
        ex = result.execution
        first = next((s for s in result.substeps if not s.passed), None)
        rows.append({
            "task": task.name, "instances": ", ".join(combo.values()), "passed": result.length,
            "total": result.total, "first_failure": "" if first is None else f"{first.name}: {first.detail}",
            "sim_s": result.sim_time_s, "wall_s": result.wall_time_s, "steps": ex.sim_steps,
            "physics_wall_s": ex.stepping_wall_time_s, "exec_wall_s": ex.wall_time_s,
        })
    steps = sum(r["steps"] for r in rows)
    physics = sum(r["physics_wall_s"] for r in rows)
    wall = sum(r["exec_wall_s"] for r in rows)
    summary = {"task": task.name, "idle": idle, "exec_physics": steps / physics if physics else 0.0,
               "exec_total": steps / wall if wall else 0.0, "runs": len(rows),
               "avg_len": sum(r["passed"] for r in rows) / len(rows),
               "success": sum(r["passed"] == r["total"] for r in rows) / len(rows),
               "total": rows[0]["total"], "wall": sum(r["wall_s"] for r in rows)}
    return rows, summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="*", type=Path,
                    default=[Path(os.environ.get("YOTO_TASK_SPECS") or REPO / "task_specs")])
    ap.add_argument("--teaching-only", action="store_true", help="only the teaching instance combination")
    ap.add_argument("--idle-seconds", type=float, default=2.0)
    args = ap.parse_args(argv)

    all_rows, summaries, skipped = [], [], []
    for folder in args.folders:
        for path in discover_task_files(folder):
            t0 = time.perf_counter()
            try:
                rows, summary = bench_task(path, args.teaching_only, args.idle_seconds)
            except (SpecError, OracleError, ValueError, ImportError, KeyError) as exc:
                skipped.append((path, f"{type(exc).__name__}: {_short(str(exc).splitlines()[0], 160)}"))
                continue
            all_rows += rows
            summaries.append(summary)
            print(f"[{path.name}: {len(rows)} run(s) in {time.perf_counter() - t0:.1f} s]", file=sys.stderr)

    print("## Oracle: teaching keyposes executed by the robots\n")
    print(f"Machine: {platform.processor() or platform.machine()}, nproc {os.cpu_count()}, "
          f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}. Substeps scored CALVIN style "
          f"(a substep counts only if it and every earlier one passed).\n")
    print("| task | instances | substeps passed | first failure | sim s | wall s |")
    print("|---|---|---|---|---|---|")
    for r in all_rows:
        print(f"| {r['task']} | {r['instances']} | {r['passed']}/{r['total']} | {_short(r['first_failure'])} "
              f"| {r['sim_s']:.1f} | {r['wall_s']:.1f} |")
    print("\n| task | runs | avg length | success | idle steps/s | executing steps/s (physics) "
          "| executing steps/s (with executor) | oracle wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for s in summaries:
        print(f"| {s['task']} | {s['runs']} | {s['avg_len']:.2f}/{s['total']} | {s['success']:.0%} | {s['idle']:,.0f} "
              f"| {s['exec_physics']:,.0f} | {s['exec_total']:,.0f} | {s['wall']:.1f} |")
    for path, why in skipped:
        print(f"\nSkipped {path.name}: {why}")
    if not summaries:
        print("\nNo task could be run.", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How far an injected motion's keyposes can move before its execution fails, at evaluation placements.

For each arm and each group of substeps given, the arm's object-anchored keyposes of those substeps
move together by each offset along one axis of a named frame (at the trial's placement), the
oracle's object-relative edit puts the whole motion onto the trial's objects, and the sequence runs
and is scored like a trial (CALVIN). A policy whose plan is off by a shift of the whole plan fails
where this does, so the passing range is the tolerance that counts for it.

    .venv/bin/python benchmarks/keypose_tolerance.py --task open_box \\
        --injected runs/open_box/injected_motion --trials 1,6 --shifts=-8,-6,-4,-2,0,2,4,6,8 \\
        --group L:close_to_long_flaps,flick_open_long_flaps:flap_box/flap_long_a:y \\
        --group R:close_to_long_flaps,flick_open_long_flaps:flap_box/flap_long_b:y

Each --group is ARM:SUBSTEP[,SUBSTEP...]:FRAME:AXIS. Prints one line per trial and group: the
offsets (mm) and "ok" or the index of the first substep that failed.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from yoto_pipeline.evaluate.protocol import plan_trials  # noqa: E402
from yoto_pipeline.motion.executor import BimanualExecutor  # noqa: E402
from yoto_pipeline.motion.keyposes import scene_frames  # noqa: E402
from yoto_pipeline.proliferate.centring import keypose_groups  # noqa: E402
from yoto_pipeline.proliferate.inject import InjectedMotion, execute_scored  # noqa: E402
from yoto_pipeline.proliferate.rollout import edit_keyposes, frame_edits  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402
from yoto_pipeline.world.robot import ARMS  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "task_specs"


def parse_group(text: str) -> tuple[str, list[str], str, int]:
    arm, subs, frame, axis = text.split(":")
    if arm not in ARMS or axis not in ("x", "y", "z"):
        raise SystemExit(f"--group {text!r}: expected ARM:SUBSTEP[,SUBSTEP...]:FRAME:AXIS with ARM L or R, AXIS x|y|z")
    return arm, subs.split(","), frame, "xyz".index(axis)


def run_shifted(task, motion: InjectedMotion, trial, arm: str, keyframes: set[int], frame: str, axis: int,
                offset_mm: float) -> str:
    scene = build_scene(task, trial.instances, trial.pose2d())
    data = scene.make_data()
    frames = scene_frames(scene, data)
    poses = edit_keyposes(motion, frame_edits(motion, frames))
    i = ARMS.index(arm)
    for k in keyframes:
        poses[k, i, :3, 3] += frames[frame][:3, axis] * offset_mm / 1000.0
    sequence = motion.bimanual_keyframes(poses)
    _, subs = execute_scored(task, scene, sequence, data, executor=BimanualExecutor(scene, virtual_floor=True))
    first = next((i for i, s in enumerate(subs) if not s.passed), None)
    return "ok" if first is None else f"x{first}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", required=True)
    ap.add_argument("--injected", required=True, type=Path, help="an injected_motion folder")
    ap.add_argument("--trials", default="0", help="comma-separated in-distribution trial indices (cpu profile)")
    ap.add_argument("--profile", default="cpu")
    ap.add_argument("--shifts", default="-8,-6,-4,-2,0,2,4,6,8", help="offsets in mm")
    ap.add_argument("--group", action="append", required=True, help="ARM:SUBSTEP[,SUBSTEP...]:FRAME:AXIS")
    args = ap.parse_args()
    task = load_task(SPECS / f"{args.task}.yaml")
    motion = InjectedMotion.load(args.injected)
    anchors = [{a: kp[a].anchor for a in ARMS} for kp in motion.keyposes]
    trials = [t for t in plan_trials(task.spec, args.profile, "bidp", task.spec.evaluation.seed) if t.split == "id"]
    shifts = [float(s) for s in args.shifts.split(",")]
    for index in (int(t) for t in args.trials.split(",")):
        trial = trials[index]
        for text in args.group:
            arm, subs, frame, axis = parse_group(text)
            ks = {k for _, a, group in keypose_groups(task.spec.substeps, motion.split, anchors, only=subs)
                  if a == arm for k in group}
            results = [run_shifted(task, motion, trial, arm, ks, frame, axis, s) for s in shifts]
            print(f"trial {index} {'/'.join(trial.instances.values())} {text}: "
                  + " ".join(f"{s:+g}:{r}" for s, r in zip(shifts, results)), flush=True)


if __name__ == "__main__":
    main()

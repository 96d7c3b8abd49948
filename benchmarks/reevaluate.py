"""Re-run a finished pipeline run's evaluation protocol on the current code, checkpoints unchanged.

    python benchmarks/reevaluate.py RUNS TASK METHOD [--trials-profile PROFILE] [--seed-offsets 1,2,3,4]

RUNS is a `--runs` folder of scripts/demo.py (it holds <task>/injected_motion and
<task>/checkpoint/<method>/policy.pt). The task file's trials (evaluate.protocol) run through
evaluate.trial.run_trial one by one, without videos; a line per trial and the in-distribution and
held-out counts go to stdout. The trials are those of the cpu profile unless --trials-profile names
another (`paper`: the paper's trial counts, e.g. for cpu-trained checkpoints). --seed-offsets draws
the protocol's trials again with the evaluation seed plus each offset (default 0: the evaluation's
own trials): as many more placements, plan seeds and held-out draws per offset, disjoint from the
training placements as every draw is, for validation counts that a change is not chosen on the
evaluation's own trials, and for the spread behind a count of 20-36 trials. For A/B runs of an
execution-layer change on the same policies and trials (BENCHMARKS.md: the virtual floor on the
fifth session's pull_drawer checkpoints), and for a larger protocol on the same checkpoints.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("MUJOCO_GL", "egl")

from yoto_pipeline.evaluate.protocol import plan_trials  # noqa: E402
from yoto_pipeline.evaluate.trial import run_trial  # noqa: E402
from yoto_pipeline.policy.inference import load_policy  # noqa: E402
from yoto_pipeline.proliferate.inject import InjectedMotion  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402


def main(argv: list[str]) -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("task")
    ap.add_argument("method")
    ap.add_argument("--trials-profile", default="cpu", help="the profile whose trial counts run (default: cpu)")
    ap.add_argument("--seed-offsets", default="0",
                    help="comma-separated offsets added to the evaluation seed, one protocol of trials each (default 0)")
    args = ap.parse_args(argv)
    offsets = [int(v) for v in args.seed_offsets.split(",") if v.strip()]
    runs, task_name, method = args.runs, args.task, args.method
    specs = Path(os.environ.get("YOTO_TASK_SPECS") or REPO / "task_specs")
    task = load_task(specs / f"{task_name}.yaml")
    motion = InjectedMotion.load(runs / task_name / "injected_motion")
    policy = load_policy(runs / task_name / "checkpoint" / method / "policy.pt")
    ok, n = {"id": 0, "ood": 0}, {"id": 0, "ood": 0}
    trials = [(off, t) for off in offsets
              for t in plan_trials(task.spec, args.trials_profile, method, task.spec.evaluation.seed + off)]
    for off, trial in trials:
        res, _ = run_trial(task, motion, policy, trial, record_video=False)
        n[trial.split] += 1
        ok[trial.split] += bool(res.success)
        why = ""
        if res.failure:
            # the failing clauses of a predicate's report (its passing ones hide them past a line's length)
            clauses = [c.strip() for c in res.failure.detail.replace("all(", "").split(";") if "FAIL" in c]
            why = (f"{res.failure.reason} at {res.failure.substep}: "
                   f"{'; '.join(clauses)[:240] if clauses else res.failure.detail[:160]}")
        print(*([f"+{off}"] if offsets != [0] else []), trial.split, trial.index, res.success, why, flush=True)
    print(f"{task_name} {method}: in distribution {ok['id']}/{n['id']}, held out {ok['ood']}/{n['ood']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

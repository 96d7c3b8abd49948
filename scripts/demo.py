"""`make demo`: materialize every asset of one task's group on the persistent Dagster instance, then
print where the results are.

    python scripts/demo.py [--task pull_drawer] [--profile quick] [--methods bidp] [--max-trials N]
                           [--stages checkpoint,eval_report] [--specs DIR] [--runs DIR] [--dagster-home DIR]

Defaults: task_specs/ (or $YOTO_TASK_SPECS), runs/ (or $YOTO_RUNS), dagster_home/ (or $DAGSTER_HOME),
created with deploy/dagster.sqlite.yaml when missing. Runs appear in `make ui` afterwards.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _prepare_home(home: Path) -> None:
    home.mkdir(parents=True, exist_ok=True)
    config = home / "dagster.yaml"
    if not config.exists():
        shutil.copy(REPO / "deploy" / "dagster.sqlite.yaml", config)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="pull_drawer", help="task name (its group in Dagster)")
    ap.add_argument("--specs", default=os.environ.get("YOTO_TASK_SPECS") or str(REPO / "task_specs"),
                    help="task spec folder (default: $YOTO_TASK_SPECS or task_specs/)")
    ap.add_argument("--runs", default=os.environ.get("YOTO_RUNS") or str(REPO / "runs"),
                    help="run output folder (default: $YOTO_RUNS or runs/)")
    ap.add_argument("--dagster-home", default=os.environ.get("DAGSTER_HOME") or str(REPO / "dagster_home"),
                    help="persistent Dagster instance folder (default: $DAGSTER_HOME or dagster_home/)")
    ap.add_argument("--profile", default="quick",
                    help="training profile of the task file (rollout count, augmentation, epochs, trials)")
    ap.add_argument("--methods", default="bidp",
                    help="comma-separated checkpoint partitions to train and evaluate, or 'all' (training.methods)")
    ap.add_argument("--max-trials", type=int, default=None,
                    help="evaluate only the first N trials of each checkpoint's protocol (default: all)")
    ap.add_argument("--stages", default=None,
                    help="comma-separated stages to materialize (e.g. checkpoint,eval_report to add methods to "
                         "an existing run; earlier stages must be materialized already). Default: every stage")
    args = ap.parse_args(argv)

    specs, runs, home = (Path(p).expanduser().resolve() for p in (args.specs, args.runs, args.dagster_home))
    os.environ.update({"YOTO_TASK_SPECS": str(specs), "YOTO_RUNS": str(runs), "DAGSTER_HOME": str(home)})
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(REPO))  # works before `pip install -e .` too

    import dagster as dg

    import assets_defs  # builds the definitions from YOTO_TASK_SPECS, set above
    from assets_defs.factory import load_task_folder

    loaded = load_task_folder(specs)
    names = {t.name: t for t in loaded.tasks}
    if args.task not in names:
        broken = [b for b in loaded.invalid if b.file.stem == args.task]
        if broken:
            print(f"demo: the task file {broken[0].file} does not load:\n{broken[0].message}", file=sys.stderr)
        elif not (specs / f"{args.task}.yaml").exists():
            print(f"demo: task file {specs / (args.task + '.yaml')} is missing, so there is no {args.task!r} group "
                  f"to run. Tasks found in {specs}: {sorted(names) or 'none'}. Pass another --task, or "
                  f"--specs / YOTO_TASK_SPECS for another folder.", file=sys.stderr)
        else:
            print(f"demo: no task named {args.task!r} in {specs}; tasks found: {sorted(names) or 'none'}",
                  file=sys.stderr)
        return 2

    _prepare_home(home)
    defs = assets_defs.defs
    keys = sorted(s.key for s in defs.resolve_all_asset_specs() if s.group_name == args.task)
    print(f"demo: materializing group {args.task!r} ({len(keys)} assets: "
          f"{', '.join(k.to_user_string() for k in keys)}) on DAGSTER_HOME={home}", flush=True)
    start = time.perf_counter()
    from yoto_pipeline.proliferate.rollout import select_partitions

    task = names[args.task]
    if args.profile not in task.spec.training.profiles:
        print(f"demo: {task.path.name} has no training profile {args.profile!r}; it has "
              f"{sorted(task.spec.training.profiles)}", file=sys.stderr)
        return 2
    profile = task.spec.training.profiles[args.profile]
    known = list(task.spec.training.methods)
    methods = known if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in known]
    if unknown or not methods:
        print(f"demo: methods {unknown or methods} are not in {task.path.name}'s training.methods {known}",
              file=sys.stderr)
        return 2
    graph = defs.resolve_asset_graph()
    order = [k for k in graph.toposorted_asset_keys if k in set(keys)]
    if args.stages:
        wanted = {st.strip() for st in args.stages.split(",") if st.strip()}
        stages = {k.path[-1] for k in order}
        if not wanted or wanted - stages:
            print(f"demo: stages {sorted(wanted - stages) or '(none)'} are not in the group; it has "
                  f"{[k.path[-1] for k in order]}", file=sys.stderr)
            return 2
        order = [k for k in order if k.path[-1] in wanted]
    # consecutive unpartitioned assets run together; a partitioned one runs once per partition the
    # profile uses (the rollouts it keeps, the chosen methods' checkpoints); blocking checks stop the chain
    def demo_partitions(key) -> list[str]:
        stage = key.path[-1]
        if stage == "rollouts":
            return select_partitions(task.spec, profile.max_rollouts)
        if stage == "checkpoint":
            return methods
        return list(graph.get(key).partitions_def.get_partition_keys())

    # the assets that read a profile get the chosen one
    configured = {"augmented_dataset", "checkpoint", "eval_report"}

    def op_config(stage: str) -> dict:
        if stage == "eval_report" and args.max_trials is not None:
            return {"profile": args.profile, "max_trials": args.max_trials}
        return {"profile": args.profile}

    def run_config(selection) -> dict:
        ops = {f"{args.task}__{k.path[-1]}": {"config": op_config(k.path[-1])}
               for k in selection if k.path[-1] in configured}
        return {"loggers": {"console": {"config": {"log_level": "INFO"}}}, **({"ops": ops} if ops else {})}

    plan: list[tuple[list, str | None]] = []
    batch: list = []
    for key in order:
        if graph.get(key).partitions_def is None:
            batch.append(key)
            continue
        if batch:
            plan.append((batch, None))
            batch = []
        plan += [([key], pkey) for pkey in demo_partitions(key)]
    if batch:
        plan.append((batch, None))
    runs_done = []
    with dg.DagsterInstance.get() as instance:
        for selection, pkey in plan:
            label = ", ".join(k.path[-1] for k in selection) + (f" [{pkey}]" if pkey else "")
            print(f"demo: materializing {label}", flush=True)
            result = dg.materialize([*defs.assets, *(defs.asset_checks or [])], resources=defs.resources,
                                    instance=instance, selection=selection, partition_key=pkey,
                                    raise_on_error=False, tags={"yoto/entry": "make demo", "yoto/profile": args.profile},
                                    run_config=run_config(selection))
            runs_done.append(result.run_id)
            failed_checks = [ev for ev in result.get_asset_check_evaluations() if not ev.passed]
            if not result.success or failed_checks:
                for event in result.all_events:
                    if event.is_step_failure:
                        data = event.step_failure_data
                        print(f"demo: step {event.step_key} failed: {data.error.message if data.error else ''}"
                              f"{' ' + str(data.user_failure_data.description) if data.user_failure_data else ''}",
                              file=sys.stderr)
                for ev in failed_checks:
                    print(f"demo: check {ev.asset_key.to_user_string()}:{ev.check_name} failed: "
                          f"{dict((k, v.value) for k, v in ev.metadata.items())}", file=sys.stderr)
                print(f"demo: run {result.run_id} failed after {time.perf_counter() - start:.1f} s; see `make ui` "
                      f"for the logs", file=sys.stderr)
                return 1
    elapsed = time.perf_counter() - start
    result_id = ", ".join(runs_done)

    task_dir = runs / args.task
    print(f"\ndemo: {len(runs_done)} runs succeeded in {elapsed:.1f} s ({result_id}). Results:")
    for key in keys:
        folder = task_dir / key.path[-1]
        files = sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) if folder.is_dir() else []
        print(f"  {key.to_user_string():<28} {folder}/  {' '.join(files)}")
    preview = task_dir / "workcell" / "preview_left.png"
    if preview.is_file():
        print(f"  preview (left camera):       {preview}")
    print("\nBrowse the assets, their metadata and this run with `make ui` (http://127.0.0.1:3000).")
    return 0


if __name__ == "__main__":
    sys.exit(main())

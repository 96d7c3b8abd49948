"""The asset factory: one asset group per task YAML in the task-spec folder, no task-specific code.

Folder: $YOTO_TASK_SPECS, else the repository's task_specs/. Every task file becomes the group
<task> with the assets <task>/task_spec and <task>/workcell and the job <task>_pipeline. A file that
does not load becomes the asset invalid_specs/<file stem>, whose description shows the error (file,
line, field) and whose materialization fails with it; the other tasks load normally.

Asset bodies are thin: load the inputs, call one yoto_pipeline function, turn its result into
metadata. The code_version of each asset is the library's version of that stage plus the hash of
the spec sections it reads (yoto_pipeline.artifacts.stage_code_version).
"""
import logging
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dagster as dg

from yoto_pipeline.artifacts import stage_code_version, write_task_spec, write_workcell
from yoto_pipeline.spec import LoadedTask, SpecError, SpecIssue, discover_task_files, load_task

from .common import AUTOMATION, current_spec
from .metadata import code_references, issues_table, line_of as _line_of, md_png, md_table
from .resources import RunsResource
from .eval_assets import eval_assets, summary_asset
from .policy_assets import policy_assets
from .proliferate_assets import proliferate_assets, proliferate_checks
from .schedules import evaluation_sensor, retraining_schedule
from .video_assets import video_assets, video_checks

TASK_SPECS_ENV = "YOTO_TASK_SPECS"
GIT_URL_ENV = "YOTO_GIT_URL"
GIT_BRANCH_ENV = "YOTO_GIT_BRANCH"
REPO_ROOT = Path(__file__).resolve().parents[1]
INVALID_GROUP = "invalid_specs"
PREVIEW_WIDTH = 320  # width of the preview embedded in the asset metadata (the PNG files are full size)

log = logging.getLogger(__name__)


def task_specs_dir(folder: str | os.PathLike | None = None) -> Path:
    """The task-spec folder: the argument, else $YOTO_TASK_SPECS, else <repo>/task_specs."""
    chosen = folder if folder not in (None, "") else os.environ.get(TASK_SPECS_ENV) or REPO_ROOT / "task_specs"
    return Path(chosen).expanduser().resolve()


# --------------------------------------------------------------------------- loading the folder

@dataclass(frozen=True)
class InvalidSpec:
    file: Path
    issues: tuple[SpecIssue, ...]

    @property
    def message(self) -> str:
        return "\n".join(str(i) for i in self.issues)


@dataclass(frozen=True)
class TaskFolder:
    folder: Path
    tasks: tuple[LoadedTask, ...]
    invalid: tuple[InvalidSpec, ...]


def load_task_folder(folder: str | os.PathLike | None = None) -> TaskFolder:
    """Load every task file; a file that fails is recorded with its issues instead of raising."""
    root = task_specs_dir(folder)
    if not root.is_dir():
        issue = SpecIssue(str(root), None, "", f"task spec folder not found (set {TASK_SPECS_ENV})")
        return TaskFolder(root, (), (InvalidSpec(root, (issue,)),))
    tasks: dict[str, LoadedTask] = {}
    invalid: list[InvalidSpec] = []
    for file in discover_task_files(root):
        try:
            task = load_task(file)
        except SpecError as exc:
            invalid.append(InvalidSpec(file, tuple(exc.issues)))
            continue
        except Exception as exc:  # a loader bug must not take the other tasks down either
            invalid.append(InvalidSpec(file, (SpecIssue(str(file), None, "",
                                                        f"unexpected {type(exc).__name__} while loading: {exc}"),)))
            continue
        problem = None
        if task.name in tasks:
            problem = f"task name {task.name!r} is already used by {tasks[task.name].path.name}; names must be unique"
        elif task.name in (INVALID_GROUP, "summary"):
            problem = (f"task name {task.name!r} is reserved (group of files that do not load, cross-task "
                       f"summary)")
        if problem:
            invalid.append(InvalidSpec(file, (SpecIssue(str(file), _line_of(file, "name"), "name", problem),)))
        else:
            tasks[task.name] = task
    return TaskFolder(root, tuple(tasks.values()), tuple(invalid))


# --------------------------------------------------------------------------- per-task assets

def task_spec_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, "task_spec"]),
        group_name=name,
        code_version=stage_code_version(task, "task_spec"),
        description=(f"The validated, normalized spec of `{file.name}` (defaults filled in) together with "
                     f"its workcell, as JSON. {task.spec.description}").strip(),
        metadata={"source_file": dg.MetadataValue.path(str(file)),
                  **code_references((file, _line_of(file, "name") or 1, f"task spec {file.name}"),
                                    (task.workcell_path, 1, f"workcell {task.workcell_path.name}"))},
        kinds={"yaml", "json"}, automation_condition=AUTOMATION,
    )
    def _task_spec(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        result = write_task_spec(current_spec(task), runs.layout(name))
        context.log.info(f"wrote {result.path}")
        return dg.MaterializeResult(
            data_version=dg.DataVersion(result.spec_hash),
            metadata={
                "spec_file": dg.MetadataValue.path(str(result.path)),
                "spec_hash": result.spec_hash,
                **{k: dg.MetadataValue.int(v) for k, v in result.counts.items()},
                "motion_mask": dg.MetadataValue.md(md_table(
                    [{"keyframe": k + 1, "L": m[0], "R": m[1]} for k, m in enumerate(result.motion_mask)])),
                "substeps_table": dg.MetadataValue.md(md_table(result.substeps)),
                "rollout_partition_keys": dg.MetadataValue.json(result.partitions),
            })

    return _task_spec


def workcell_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path
    code_version = stage_code_version(task, "workcell")

    @dg.asset(
        key=dg.AssetKey([name, "workcell"]),
        group_name=name,
        code_version=code_version,
        description="The MuJoCo workcell at the teaching placement: MJCF, left/right camera previews, "
                    "model size and idle simulation speed.",
        metadata=code_references(
            (file, _line_of(file, "objects"), f"objects in {file.name}"),
            (file, _line_of(file, "placement"), f"placement in {file.name}"),
            (task.workcell_path, 1, f"workcell {task.workcell_path.name}")),
        kinds={"mujoco"}, automation_condition=AUTOMATION,
    )
    def _workcell(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        layout = runs.layout(name)
        spec = current_spec(task, "workcell")
        result = write_workcell(spec, layout, thumbnail_width=PREVIEW_WIDTH)
        context.log.info(f"wrote {result.mjcf.parent}")
        s = result.stats
        return dg.MaterializeResult(
            data_version=dg.DataVersion(s["mjcf_sha256"][:16]),
            metadata={
                "preview": dg.MetadataValue.md(md_png(result.thumbnail_png, f"{name}: left camera")),
                "preview_left": dg.MetadataValue.path(str(result.preview_left)),
                "preview_right": dg.MetadataValue.path(str(result.preview_right)),
                "mjcf": dg.MetadataValue.path(str(result.mjcf)),
                "summary": dg.MetadataValue.path(str(result.summary_path)),
                **{k: dg.MetadataValue.int(s[k]) for k in ("nbody", "ngeom", "njnt", "nq", "nv", "nu")},
                "timestep_s": dg.MetadataValue.float(s["timestep_s"]),
                "sim_steps_per_s": dg.MetadataValue.float(round(result.speed["steps_per_s"], 1)),
                "realtime_factor": dg.MetadataValue.float(round(result.speed["realtime_factor"], 2)),
                "instances": dg.MetadataValue.json(s["instances"]),
                "placement": dg.MetadataValue.json(s["placement"]),
            })

    return _workcell


def task_assets(task: LoadedTask) -> list[dg.AssetsDefinition]:
    return [task_spec_asset(task), workcell_asset(task), *video_assets(task), *proliferate_assets(task),
            *policy_assets(task), *eval_assets(task)]


def task_checks(task: LoadedTask) -> list[dg.AssetChecksDefinition]:
    return [*video_checks(task), *proliferate_checks(task)]


def task_jobs(task: LoadedTask, assets: list[dg.AssetsDefinition]) -> list:
    """<task>_pipeline: the task's unpartitioned assets; <task>_rollouts and <task>_train: the
    partitioned ones (one run per partition: a placement x instance, a method); <task>_evaluate: the
    eval_report alone (what the retraining sensor launches)."""
    plain = [k for a in assets if a.partitions_def is None for k in a.keys]
    jobs = [dg.define_asset_job(f"{task.name}_pipeline", selection=dg.AssetSelection.assets(*plain),
                                description=f"the unpartitioned assets of task {task.name} ({task.path.name})")]
    for a in assets:
        if a.partitions_def is not None:
            stage = a.key.path[-1]
            suffix = {"rollouts": "rollouts", "checkpoint": "train"}.get(stage, stage)
            jobs.append(dg.define_asset_job(f"{task.name}_{suffix}", selection=dg.AssetSelection.assets(a.key),
                                            description=f"{task.name}/{stage}, one run per partition"))
    report = [k for a in assets for k in a.keys if k.path[-1] == "eval_report"]
    if report:
        jobs.append(dg.define_asset_job(f"{task.name}_evaluate", selection=dg.AssetSelection.assets(*report),
                                        description=f"{task.name}/eval_report on the current checkpoints"))
    return jobs


# --------------------------------------------------------------------------- files that do not load

def _asset_name(stem: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_]", "_", stem) or "unnamed"
    out, i = base, 2
    while out in taken:
        out, i = f"{base}_{i}", i + 1
    taken.add(out)
    return out


def invalid_spec_asset(bad: InvalidSpec, asset_name: str) -> dg.AssetsDefinition:
    message = bad.message
    first_line = next((i.line for i in bad.issues if i.line), None)

    @dg.asset(
        key=dg.AssetKey([INVALID_GROUP, asset_name]),
        group_name=INVALID_GROUP,
        description=(f"**{bad.file.name} does not load**, so its task has no assets. Fix the file and "
                     f"reload the code location.\n\n```\n{message}\n```"),
        metadata={"file": dg.MetadataValue.path(str(bad.file)),
                  "errors": dg.MetadataValue.md(issues_table(bad.issues)),
                  **code_references((bad.file, first_line, f"first error in {bad.file.name}"))},
        kinds={"yaml"},
    )
    def _invalid() -> None:
        raise dg.Failure(description=f"{bad.file.name} does not load:\n{message}",
                         metadata={"errors": dg.MetadataValue.md(issues_table(bad.issues))},
                         allow_retries=False)

    return _invalid


# --------------------------------------------------------------------------- definitions

def build_definitions(folder: str | os.PathLike | None = None) -> dg.Definitions:
    loaded = load_task_folder(folder)
    assets: list[dg.AssetsDefinition] = []
    checks: list[dg.AssetChecksDefinition] = []
    for task in loaded.tasks:
        assets += task_assets(task)
        checks += task_checks(task)
    if loaded.tasks:
        assets.append(summary_asset(list(loaded.tasks)))
    taken: set[str] = set()
    for bad in loaded.invalid:
        log.warning("task spec not loaded:\n%s", bad.message)
        assets.append(invalid_spec_asset(bad, _asset_name(bad.file.stem, taken)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dg.BetaWarning)
        assets = list(dg.with_source_code_references(assets))
        if os.environ.get(GIT_URL_ENV):  # e.g. https://github.com/org/yoto-pipeline: links instead of local paths
            assets = list(dg.link_code_references_to_git(
                assets, git_url=os.environ[GIT_URL_ENV], git_branch=os.environ.get(GIT_BRANCH_ENV, "main"),
                file_path_mapping=dg.AnchorBasedFilePathMapping(
                    local_file_anchor=REPO_ROOT / "pyproject.toml", file_anchor_path_in_repository="pyproject.toml")))
    jobs = [job for t in loaded.tasks for job in task_jobs(t, [a for a in assets if a.group_names_by_key
                                                               and t.name in a.group_names_by_key.values()])]
    metadata: dict[str, Any] = {"task_specs_folder": dg.MetadataValue.path(str(loaded.folder)),
                                "tasks": dg.MetadataValue.json(sorted(t.name for t in loaded.tasks))}
    if loaded.invalid:
        metadata["invalid_task_specs"] = dg.MetadataValue.md(
            issues_table(i for bad in loaded.invalid for i in bad.issues))
    schedules = [retraining_schedule(t) for t in loaded.tasks]
    sensors = [evaluation_sensor(t) for t in loaded.tasks]
    return dg.Definitions(assets=assets, asset_checks=checks, jobs=jobs, schedules=schedules, sensors=sensors,
                          resources={"runs": RunsResource()}, metadata=metadata)

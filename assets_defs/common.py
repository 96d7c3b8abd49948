"""What every per-task asset shares: the spec as it is now, output data versions, automation."""
import hashlib
from pathlib import Path

import dagster as dg

from yoto_pipeline.artifacts import stage_code_version
from yoto_pipeline.spec import LoadedTask, SpecError, load_task

from .metadata import issues_table

# Materialize what is missing or became unsynced (an upstream update, a new code version: the
# library stage or the spec sections the asset reads), once nothing upstream is missing or running,
# and never past a failed blocking check.
AUTOMATION = ((dg.AutomationCondition.eager()
               | (dg.AutomationCondition.code_version_changed() & ~dg.AutomationCondition.in_progress()
                  & ~dg.AutomationCondition.any_deps_missing()))
              & dg.AutomationCondition.all_deps_blocking_checks_passed()).with_label("yoto_eager")


def current_spec(task: LoadedTask, stage: str | None = None) -> LoadedTask:
    """The task file as it is now. Fails if it no longer validates, or if what this asset reads of it
    (the stage's spec sections; everything for stage None) changed since the code location loaded."""
    try:
        now = load_task(task.path)
    except SpecError as exc:
        raise dg.Failure(description=f"{task.path.name} no longer validates:\n{exc}",
                         metadata={"errors": dg.MetadataValue.md(issues_table(exc.issues))}) from None
    same = (now.spec_hash == task.spec_hash if stage is None
            else stage_code_version(now, stage) == stage_code_version(task, stage))
    if not same:
        raise dg.Failure(description=f"{task.path} changed since the code location loaded it; "
                                     "reload the code location (Deployment > Reload) and materialize again")
    return now


def output_version(*paths: Path, skip: tuple[str, ...] = ()) -> dg.DataVersion:
    """Data version from the bytes of the output files (folders walked in name order): a rerun that
    writes the same bytes leaves everything downstream in sync."""
    h = hashlib.sha256()
    for root in paths:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for f in files:
            if f.name in skip or any(part.startswith(".") for part in f.relative_to(root.parent).parts):
                continue
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(f.read_bytes())
    return dg.DataVersion(h.hexdigest()[:16])


def stage_failure(exc: Exception) -> dg.Failure:
    """A library stage's own error (it says where) as a run failure that retrying would not fix."""
    return dg.Failure(description=str(exc), allow_retries=False)

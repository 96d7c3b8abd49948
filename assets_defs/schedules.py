"""Retraining on the task file's cron: one run per method whose checkpoint is missing or older than
the current augmented dataset or code; a tick with nothing new is skipped, with the reason."""
import dagster as dg

from yoto_pipeline.artifacts import stage_code_version
from yoto_pipeline.spec import LoadedTask

CHECKPOINT, DATASET = "checkpoint", "augmented_dataset"


def _latest(instance: dg.DagsterInstance, key: dg.AssetKey, partition: str | None = None):
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[partition] if partition else None), limit=1).records
    return records[0].asset_materialization if records else None


def retraining_requests(task: LoadedTask, instance: dg.DagsterInstance) -> list[dg.RunRequest] | dg.SkipReason:
    dataset = _latest(instance, dg.AssetKey([task.name, DATASET]))
    if dataset is None:
        return dg.SkipReason(f"{task.name}/{DATASET} was never materialized: nothing to train on")
    version = str(dataset.tags.get("dagster/data_version", ""))
    code = stage_code_version(task, CHECKPOINT)
    requests = []
    for method in task.spec.training.methods:
        ck = _latest(instance, dg.AssetKey([task.name, CHECKPOINT]), method)
        trained_on = str(ck.metadata["dataset_version"].value) if ck is not None and "dataset_version" in ck.metadata else ""
        if ck is None or not version.startswith(trained_on[:16]) or not trained_on \
                or ck.tags.get("dagster/code_version") != code:
            requests.append(dg.RunRequest(partition_key=method, run_key=f"{method}-{version}-{code}",
                                          tags={"yoto/reason": "retrain"}))
    return requests or dg.SkipReason(f"every checkpoint of {task.name} is trained on dataset {version} "
                                     f"with the current code")


def retraining_schedule(task: LoadedTask) -> dg.ScheduleDefinition:
    name = task.name

    @dg.schedule(name=f"{name}_retrain", cron_schedule=task.spec.schedule.cron, job_name=f"{name}_train",
                 execution_timezone=task.spec.schedule.timezone, default_status=dg.DefaultScheduleStatus.STOPPED,
                 description=f"Retrain the checkpoints of {name} on {task.path.name}'s cron "
                             f"({task.spec.schedule.cron}); skipped when nothing upstream changed.")
    def _schedule(context: dg.ScheduleEvaluationContext):
        return retraining_requests(task, context.instance)

    return _schedule

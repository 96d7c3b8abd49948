"""Retraining on the task file's cron: one run per method whose checkpoint is missing or older than
the current augmented dataset or code; a tick with nothing new is skipped, with the reason. The runs
of one tick share a batch tag; once all of them have finished, the <task>_evaluate_retrained sensor
re-runs the task's evaluation on the new checkpoints (once per batch)."""
import dagster as dg

from yoto_pipeline.artifacts import stage_code_version
from yoto_pipeline.spec import LoadedTask

CHECKPOINT, DATASET, REPORT = "checkpoint", "augmented_dataset", "eval_report"
REASON_TAG, BATCH_TAG = "yoto/reason", "yoto/retrain_batch"
UNFINISHED = [dg.DagsterRunStatus.QUEUED, dg.DagsterRunStatus.NOT_STARTED, dg.DagsterRunStatus.STARTING,
              dg.DagsterRunStatus.STARTED, dg.DagsterRunStatus.CANCELING]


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
    batch = f"{version}-{code}"
    for method in task.spec.training.methods:
        ck = _latest(instance, dg.AssetKey([task.name, CHECKPOINT]), method)
        trained_on = str(ck.metadata["dataset_version"].value) if ck is not None and "dataset_version" in ck.metadata else ""
        if ck is None or not version.startswith(trained_on[:16]) or not trained_on \
                or ck.tags.get("dagster/code_version") != code:
            requests.append(dg.RunRequest(partition_key=method, run_key=f"{method}-{batch}",
                                          tags={REASON_TAG: "retrain", BATCH_TAG: batch}))
    return requests or dg.SkipReason(f"every checkpoint of {task.name} is trained on dataset {version} "
                                     f"with the current code")


def evaluation_request(task: LoadedTask, instance: dg.DagsterInstance) -> dg.RunRequest | dg.SkipReason:
    """After the retraining runs of the newest batch have all finished: one <task>_evaluate run, unless
    the evaluation is already newer than every checkpoint (the automation sensor may have run it)."""
    train_job = f"{task.name}_train"
    runs = instance.get_runs(dg.RunsFilter(job_name=train_job, tags={REASON_TAG: "retrain"}), limit=1)
    if not runs or BATCH_TAG not in runs[0].tags:
        return dg.SkipReason(f"no retraining run of {train_job} yet")
    batch = runs[0].tags[BATCH_TAG]
    unfinished = instance.get_runs(dg.RunsFilter(job_name=train_job, tags={BATCH_TAG: batch}, statuses=UNFINISHED))
    if unfinished:
        return dg.SkipReason(f"retraining batch {batch}: {len(unfinished)} run(s) of {train_job} not finished")
    evaluating = instance.get_runs(dg.RunsFilter(job_name=f"{task.name}_evaluate", statuses=UNFINISHED), limit=1)
    if evaluating:
        return dg.SkipReason(f"an evaluation of {task.name} is already running ({evaluating[0].run_id})")
    key = dg.AssetKey([task.name, CHECKPOINT])
    newest = max((r.storage_id for m in task.spec.training.methods for r in instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=key, asset_partitions=[m]), limit=1).records), default=None)
    if newest is None:
        return dg.SkipReason(f"retraining batch {batch} produced no checkpoint of {task.name}")
    report = instance.fetch_materializations(dg.AssetKey([task.name, REPORT]), limit=1).records
    if report and report[0].storage_id > newest:
        return dg.SkipReason(f"{task.name}/{REPORT} is newer than every checkpoint")
    return dg.RunRequest(run_key=f"evaluate-{batch}", tags={REASON_TAG: "retrain", BATCH_TAG: batch})


def evaluation_sensor(task: LoadedTask) -> dg.SensorDefinition:
    @dg.sensor(name=f"{task.name}_evaluate_retrained", job_name=f"{task.name}_evaluate", minimum_interval_seconds=60,
               default_status=dg.DefaultSensorStatus.RUNNING,
               description=f"Re-run the evaluation of {task.name} once the runs of a retraining tick of "
                           f"{task.name}_retrain have all finished.")
    def _sensor(context: dg.SensorEvaluationContext):
        return evaluation_request(task, context.instance)

    return _sensor


def retraining_schedule(task: LoadedTask) -> dg.ScheduleDefinition:
    name = task.name

    @dg.schedule(name=f"{name}_retrain", cron_schedule=task.spec.schedule.cron, job_name=f"{name}_train",
                 execution_timezone=task.spec.schedule.timezone, default_status=dg.DefaultScheduleStatus.STOPPED,
                 description=f"Retrain the checkpoints of {name} on {task.path.name}'s cron "
                             f"({task.spec.schedule.cron}); skipped when nothing upstream changed.")
    def _schedule(context: dg.ScheduleEvaluationContext):
        return retraining_requests(task, context.instance)

    return _schedule

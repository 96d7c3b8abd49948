"""The checkpoint asset: one trained policy per task and method (partitions: training.methods)."""
from pathlib import Path

import dagster as dg

from yoto_pipeline.artifacts import stage_code_version
from yoto_pipeline.dataset.reader import DatasetError
from yoto_pipeline.dataset.remote import RemoteDatasetError, task_url
from yoto_pipeline.spec import LoadedTask

from .common import AUTOMATION, current_spec
from .metadata import code_references, line_of, md_png
from .resources import RunsResource

CHECKPOINT, DATASET = "checkpoint", "augmented_dataset"


class TrainConfig(dg.Config):
    profile: str = "quick"     # a profile of the task file's training.profiles
    resume: bool = True        # continue an unfinished run of the same config and dataset


def checkpoint_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, CHECKPOINT]), deps=[dg.AssetKey([name, DATASET])], group_name=name,
        partitions_def=dg.StaticPartitionsDefinition(list(task.spec.training.methods)),
        code_version=stage_code_version(task, CHECKPOINT), automation_condition=AUTOMATION, pool="training",
        description="A trained policy per method (BiDP, the DP3 and EquiBot baselines, ablations): weights with "
                    "their config and the dataset version they were trained on, resumable, deterministic given "
                    "the seed; the loss curve as a PNG.",
        metadata=code_references((file, line_of(file, "training"), f"training profiles in {file.name}")),
        kinds={"pytorch"},
    )
    def _checkpoint(context: dg.AssetExecutionContext, config: TrainConfig, runs: RunsResource) -> dg.MaterializeResult:
        from yoto_pipeline.policy.errors import PolicyError
        from yoto_pipeline.policy.train import train

        spec = current_spec(task, CHECKPOINT)
        layout = runs.layout(name)
        method = context.partition_key
        out = layout.asset_dir(CHECKPOINT) / method

        def progress(p) -> None:
            context.log.info(str(p))
        try:
            # published datasets are read from object storage, so a run pod needs no copy of the run folder
            source = task_url(runs.datasets, name) if runs.datasets else layout.task_dir / DATASET
            s = train(source, spec, method, config.profile, out, resume=config.resume,
                      progress=progress)
        except (PolicyError, DatasetError, RemoteDatasetError) as exc:
            raise dg.Failure(description=str(exc), allow_retries=False) from None
        meta = {"method": method, "profile": s.profile, "complete": s.complete, "steps": dg.MetadataValue.int(s.step),
                "epochs": dg.MetadataValue.int(s.epochs), "episodes": dg.MetadataValue.int(s.episodes),
                "final_loss": dg.MetadataValue.float(float(s.final_loss)) if s.final_loss is not None else "",
                "samples_per_s": dg.MetadataValue.float(float(s.samples_per_s or 0.0)),
                "train_seconds": dg.MetadataValue.float(round(s.train_seconds, 1)),
                "parameters": dg.MetadataValue.int(s.num_parameters),
                "checkpoint_bytes": dg.MetadataValue.int(s.checkpoint_bytes),
                "dataset_version": s.dataset_version, "dataset_store": s.store, "spec_hash": s.spec_hash,
                "checkpoint": dg.MetadataValue.path(s.checkpoint)}
        if s.loss_plot and Path(s.loss_plot).is_file():
            meta["loss_curve"] = dg.MetadataValue.md(md_png(Path(s.loss_plot).read_bytes(), f"{name} {method}: loss"))
        return dg.MaterializeResult(data_version=dg.DataVersion(s.checkpoint_sha256[:16]), metadata=meta)

    return _checkpoint


def policy_assets(task: LoadedTask) -> list[dg.AssetsDefinition]:
    return [checkpoint_asset(task)]

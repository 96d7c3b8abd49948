"""Assets of proliferation: injected_motion -> rollouts[placement x instance] -> augmented_dataset.

Thin bodies: each calls one yoto_pipeline.proliferate entry point and turns its typed result into
metadata; the blocking check on injected_motion stops the rollouts when a keypose cannot be
injected or the replay fails a substep.
"""
import dagster as dg

from yoto_pipeline.artifacts import rollout_partition_keys, stage_code_version
from yoto_pipeline.dataset.layout import AUGMENTED_STORE
from yoto_pipeline.dataset.remote import RemoteDatasetError, publish
from yoto_pipeline.proliferate import ProliferationError
from yoto_pipeline.proliferate.augment import DatasetSummary, build_datasets
from yoto_pipeline.proliferate.inject import InjectedMotion, inject
from yoto_pipeline.proliferate.rollout import RolloutResult, rollout_folders, run_rollout
from yoto_pipeline.spec import LoadedTask
from yoto_pipeline.stages import video

from .common import AUTOMATION, current_spec, output_version, stage_failure
from .metadata import centring_rows, code_references, line_of, md_table, repair_rows
from .resources import RunsResource

INJECTED, ROLLOUTS, DATASET = "injected_motion", "rollouts", "augmented_dataset"


class DatasetConfig(dg.Config):
    profile: str = "quick"   # a profile of the task file's training.profiles (quick: CI and make demo)


def rollout_partitions(task: LoadedTask) -> dg.StaticPartitionsDefinition:
    return dg.StaticPartitionsDefinition(rollout_partition_keys(task.spec))


def injected_motion_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, INJECTED]), deps=[dg.AssetKey([name, "keyframes"])], group_name=name,
        code_version=stage_code_version(task, INJECTED), automation_condition=AUTOMATION, pool="simulation",
        description="The extracted keyposes in each arm's base frame (hand-eye transform), split per arm by the "
                    "motion mask (paper Eq. 2), solved by IK, checked for collisions and replayed in the sim: "
                    "the automated stand-in for the paper's real-robot verification. mp4 of the replay.",
        metadata=code_references((file, line_of(file, "substeps"), f"substeps scored by the replay in {file.name}")),
        kinds={"json", "mp4"},
    )
    def _injected(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, INJECTED)
        layout = runs.layout(name)
        try:
            inj = inject(spec, video.load_keyframes(layout), layout.asset_dir(INJECTED), raise_on_failure=False)
        except ProliferationError as exc:
            raise stage_failure(exc) from None
        context.log.info(inj.summary())
        folder = layout.task_dir / INJECTED
        return dg.MaterializeResult(data_version=output_version(folder, skip=("replay.mp4",)), metadata={
            "passed": inj.passed, "substeps_passed": dg.MetadataValue.int(inj.substeps_passed),
            "split": dg.MetadataValue.json(inj.split),
            "substeps": dg.MetadataValue.md(md_table([{"substep": s.name, "passed": s.passed,
                                                        "detail": s.detail[:120]} for s in inj.substeps])),
            "issues": dg.MetadataValue.json([i.describe() for i in inj.issues]),
            "folder": dg.MetadataValue.path(str(folder)),
            **({"centring": dg.MetadataValue.md(md_table(centring_rows(inj.diagnostics["centring"])))}
               if "centring" in inj.diagnostics else {}),
            **({"centring_repair": dg.MetadataValue.md(md_table(repair_rows(inj.diagnostics["centring"])))}
               if inj.diagnostics.get("centring", {}).get("repair") else {}),
            **({"replay_video": dg.MetadataValue.path(str(folder / inj.video))} if inj.video else {})})

    return _injected


def injected_motion_check(task: LoadedTask) -> dg.AssetChecksDefinition:
    name = task.name

    @dg.asset_check(asset=dg.AssetKey([name, INJECTED]), name="feasible_and_replay_passes", blocking=True,
                    description="Every keypose has an IK solution and no collision, and the sim replay passes every "
                                "substep; a failure names the keyframe index, the arm and the reason.")
    def _check(runs: RunsResource) -> dg.AssetCheckResult:
        try:
            inj = InjectedMotion.load(runs.layout(name).task_dir / INJECTED)
        except ProliferationError as exc:
            return dg.AssetCheckResult(passed=False, metadata={"error": str(exc)})
        first = inj.issues[0].describe() if inj.issues else ""
        return dg.AssetCheckResult(passed=bool(inj.passed and not inj.issues), severity=dg.AssetCheckSeverity.ERROR,
                                   description=first or None,
                                   metadata={"substeps_passed": inj.substeps_passed, "issues": len(inj.issues),
                                             "first_issue": first})

    return _check


def rollouts_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, ROLLOUTS]), deps=[dg.AssetKey([name, INJECTED])], group_name=name,
        partitions_def=rollout_partitions(task), code_version=stage_code_version(task, ROLLOUTS),
        automation_condition=AUTOMATION, pool="simulation",
        description="One auto-rollout per (grid placement, instance combination): objects placed or swapped, "
                    "keyposes tied to each moved object edited by T_new T_src^-1 T_eef, executed in the sim; the "
                    "initial object cloud seen by the binocular camera, both arms' proprioception, per-substep "
                    "success, a short mp4. A failed rollout is recorded with its failing substep.",
        metadata=code_references((file, line_of(file, "placement"), f"placement grid in {file.name}")),
        kinds={"npz", "mp4"},
    )
    def _rollout(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, ROLLOUTS)
        layout = runs.layout(name)
        key = context.partition_key
        try:
            injected = InjectedMotion.load(layout.task_dir / INJECTED)
            out = layout.asset_dir(ROLLOUTS) / key
            r = run_rollout(spec, injected, key, out)
        except ProliferationError as exc:
            raise stage_failure(exc) from None
        (context.log.info if r.success else context.log.warning)(r.summary())
        return dg.MaterializeResult(data_version=output_version(out, skip=("rollout.mp4",)), metadata={
            "success": r.success, "length": dg.MetadataValue.int(r.length),
            "substeps": dg.MetadataValue.int(len(r.substeps)), "instances": dg.MetadataValue.json(r.instances),
            "poses": dg.MetadataValue.json(r.poses),
            "failure": r.failure.model_dump_json() if r.failure else "", "folder": dg.MetadataValue.path(str(out))})

    return _rollout


def augmented_dataset_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, DATASET]), deps=[dg.AssetKey([name, ROLLOUTS])], group_name=name,
        code_version=stage_code_version(task, DATASET), automation_condition=AUTOMATION,
        description="The successful rollouts and their geometric transforms (translation and yaw inside the "
                    "measured valid ranges and the arms' reach) with the matching keypose edits, farthest-point "
                    "sampled, in two zarr stores (ReplayBuffer layout, format 2): augmented and plain.",
        metadata=code_references((file, line_of(file, "augmentation"), f"augmentation in {file.name}"),
                                 (file, line_of(file, "training"), f"training profiles in {file.name}")),
        kinds={"zarr"},
    )
    def _dataset(context: dg.AssetExecutionContext, config: DatasetConfig, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, DATASET)
        layout = runs.layout(name)
        folder = layout.task_dir / ROLLOUTS
        done = rollout_folders(folder)
        if not done:
            raise dg.Failure(description=f"no rollouts in {folder}; materialize some {name}/rollouts partitions first")
        try:
            s: DatasetSummary = build_datasets(spec, done, config.profile, layout.asset_dir(DATASET))
        except ProliferationError as exc:
            raise stage_failure(exc) from None
        out = layout.task_dir / DATASET
        published = {}
        try:
            remote = publish(out, runs.datasets, name) if runs.datasets else None
        except RemoteDatasetError as exc:
            raise stage_failure(exc) from None
        if remote is not None:
            published = {"published_to": dg.MetadataValue.url(remote.stores[AUGMENTED_STORE]),
                         "published_stores": dg.MetadataValue.json(remote.stores)}
            context.log.info(f"published dataset {remote.dataset_version} to {remote.task_url}")
        return dg.MaterializeResult(data_version=dg.DataVersion(s.augmented.dataset_version[:16]), metadata={
            **published,
            "profile": s.profile, "multiplier": dg.MetadataValue.int(s.multiplier),
            "num_points": dg.MetadataValue.int(s.num_points),
            "rollouts_used": dg.MetadataValue.int(len(s.rollouts_used)),
            "rollouts_failed": dg.MetadataValue.json(s.rollouts_failed),
            "augmented_episodes": dg.MetadataValue.int(s.augmented.episodes),
            "plain_episodes": dg.MetadataValue.int(s.plain.episodes),
            "augmented_bytes": dg.MetadataValue.int(s.augmented.bytes),
            "dataset_version": s.augmented.dataset_version,
            "augmented_store": dg.MetadataValue.path(s.augmented.path), "plain_store": dg.MetadataValue.path(s.plain.path),
            "folder": dg.MetadataValue.path(str(out))})

    return _dataset


def proliferate_assets(task: LoadedTask) -> list[dg.AssetsDefinition]:
    return [injected_motion_asset(task), rollouts_asset(task), augmented_dataset_asset(task)]


def proliferate_checks(task: LoadedTask) -> list[dg.AssetChecksDefinition]:
    return [injected_motion_check(task), *dataset_checks(task)]


MIN_ROLLOUT_SUCCESS = 0.5   # below this fraction of the rollouts run, the injected motion is suspect


def dataset_checks(task: LoadedTask) -> list[dg.AssetChecksDefinition]:
    name = task.name
    key = dg.AssetKey([name, DATASET])

    @dg.asset_check(asset=key, name="stores_match_the_layout", blocking=True,
                    description="Both zarr stores open with the reader: schema, keys, shapes and dtypes of "
                                "yoto_pipeline/dataset/layout.py, at least one episode each.")
    def _schema(runs: RunsResource) -> dg.AssetCheckResult:
        from yoto_pipeline.dataset.reader import DatasetError, read_info, resolve_store

        folder = runs.layout(name).task_dir / DATASET
        meta, ok = {}, True
        for augmented in (True, False):
            label = "augmented" if augmented else "plain"
            try:
                _, info = read_info(resolve_store(folder, augmented))
                meta[f"{label}_episodes"] = int(info.num_episodes)
                ok &= info.num_episodes > 0
            except DatasetError as exc:
                meta[f"{label}_error"] = str(exc)
                ok = False
        return dg.AssetCheckResult(passed=ok, severity=dg.AssetCheckSeverity.ERROR, metadata=meta)

    @dg.asset_check(asset=key, name="rollout_success_rate", blocking=True,
                    description=f"At least {MIN_ROLLOUT_SUCCESS:.0%} of the rollouts that ran succeeded.")
    def _success(runs: RunsResource) -> dg.AssetCheckResult:
        results = [RolloutResult.load(p) for p in rollout_folders(runs.layout(name).task_dir / ROLLOUTS)]
        rate = sum(r.success for r in results) / len(results) if results else 0.0
        failed = [{"partition": r.partition, "substep": r.failure.substep if r.failure else None,
                   "reason": r.failure.reason if r.failure else None} for r in results if not r.success]
        return dg.AssetCheckResult(passed=bool(results) and rate >= MIN_ROLLOUT_SUCCESS,
                                   severity=dg.AssetCheckSeverity.ERROR,
                                   metadata={"rollouts": len(results), "success_rate": round(rate, 3),
                                             "failed": dg.MetadataValue.json(failed[:20])})

    return [_schema, _success]

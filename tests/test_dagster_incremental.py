"""Incremental recompute: which assets an edit of a task file marks unsynced, and what the
automation sensor would then materialize (issue: Dagster operations, points 1 and 2).

Materializations are recorded with the provenance Dagster itself writes (code version, the logical
data version it computes from code version and inputs, input data versions and event pointers), so
the staleness below is Dagster's own computation on our asset graph and code versions, without
running the simulation stages. Dagster 1.13 marks an asset unsynced when its own code version
changed or an upstream has a newer data version; everything downstream of an edit follows once
automation has re-materialized the assets above it (the last test).
"""
import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import dagster as dg  # noqa: E402
import pytest  # noqa: E402
from dagster._core.definitions.data_version import (CachingStaleStatusResolver, DataVersion,  # noqa: E402
                                                    StaleStatus, compute_logical_data_version,
                                                    get_input_data_version_tag, get_input_event_pointer_tag)
from dagster._core.loader import LoadingContextForTest  # noqa: E402

from assets_defs.factory import build_definitions  # noqa: E402
from assets_defs.schedules import evaluation_request, retraining_requests  # noqa: E402
from yoto_pipeline.spec import load_task  # noqa: E402

from test_dagster_defs import FIXTURE, REPO  # noqa: E402


def _folder(tmp_path):
    folder = tmp_path / "task_specs"
    folder.mkdir()
    text = FIXTURE.read_text().replace("workcell: ../../task_specs/workcell.yaml", "workcell: workcell.yaml")
    (folder / "pick_box.yaml").write_text(text)
    (folder / "other_box.yaml").write_text(text.replace("name: pick_box", "name: other_box"))
    shutil.copy(REPO / "task_specs" / "workcell.yaml", folder / "workcell.yaml")
    return folder


def _partitions(graph, key) -> list[str | None]:
    pdef = graph.get(key).partitions_def
    return [None] if pdef is None else list(pdef.get_partition_keys())


def _record_all(defs: dg.Definitions, instance: dg.DagsterInstance, only: set[str] | None = None) -> None:
    """Record a materialization of every asset (every partition), upstream first, as runs would;
    only: just these asset[partition] names."""
    graph = defs.resolve_asset_graph()
    for key in graph.toposorted_asset_keys:
        node = graph.get(key)
        for pkey in _partitions(graph, key):
            name = key.to_user_string() + (f"[{pkey}]" if pkey else "")
            if only is not None and name not in only:
                continue
            tags = {"dagster/code_version": node.code_version}
            inputs = {}
            for parent in node.parent_keys:
                record = instance.fetch_materializations(parent, limit=1).records[0]
                inputs[parent] = DataVersion(record.asset_materialization.tags["dagster/data_version"])
                tags[get_input_data_version_tag(parent)] = inputs[parent].value
                tags[get_input_event_pointer_tag(parent)] = str(record.storage_id)
            # the version Dagster computes for an asset that reports none: code version + inputs
            tags["dagster/data_version"] = compute_logical_data_version(node.code_version, inputs).value
            instance.report_runless_asset_event(dg.AssetMaterialization(asset_key=key, partition=pkey, tags=tags))


def _unsynced(defs: dg.Definitions, instance: dg.DagsterInstance) -> set[str]:
    """asset (or asset[partition]) names that are not in sync: stale, or never materialized."""
    graph = defs.resolve_asset_graph()
    resolver = CachingStaleStatusResolver(instance, graph, loading_context=LoadingContextForTest(instance))
    out = set()
    for k in graph.materializable_asset_keys:
        for pkey in _partitions(graph, k):
            if resolver.get_status(k, pkey) != StaleStatus.FRESH:
                out.add(k.to_user_string() + (f"[{pkey}]" if pkey else ""))
    return out


def _edit(folder, old: str, new: str) -> None:
    path = folder / "pick_box.yaml"
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


ROLLOUTS = {f"pick_box/rollouts[{k}]" for k in ("g0-0__wood_block-soda_can", "g1-0__wood_block-soda_can")}
PROLIFERATE = {"pick_box/injected_motion", "pick_box/augmented_dataset"} | ROLLOUTS
VIDEO = {"pick_box/raw_video", "pick_box/hand_tracks", "pick_box/keyframes"}
EDITS = {
    # what the edit touches -> the assets it must leave unsynced (the task_spec JSON holds everything)
    "schedule": ('cron: "0 3 * * 1"', 'cron: "0 4 * * 1"', {"pick_box/task_spec"}),
    "teaching": ("t: 1.0,", "t: 1.1,", {"pick_box/task_spec"} | VIDEO),
    "placement": ("teach: {xy: [0.0, 0.15]", "teach: {xy: [0.02, 0.15]",
                  {"pick_box/task_spec", "pick_box/workcell", "pick_box/eval_report"} | VIDEO),
    # the keyframe check reads the substeps (the motion mask follows from their arms), the replay and
    # the rollouts score them
    "substeps": ("min_height_m: 0.05}\n  - name: lift_can", "min_height_m: 0.06}\n  - name: lift_can",
                 {"pick_box/task_spec", "pick_box/keyframes", "pick_box/injected_motion", "pick_box/eval_report"}
                 | ROLLOUTS),
    "augmentation": ("yaw_deg: [-10, 10]}", "yaw_deg: [-12, 12]}", {"pick_box/task_spec", "pick_box/augmented_dataset"}),
}


@pytest.mark.parametrize("what", sorted(EDITS))
def test_an_edit_unsyncs_exactly_what_reads_it(tmp_path, what):
    folder = _folder(tmp_path)
    instance = dg.DagsterInstance.ephemeral()
    before = build_definitions(folder)
    _record_all(before, instance)
    assert _unsynced(before, instance) == set()
    old, new, expected = EDITS[what]
    _edit(folder, old, new)
    after = build_definitions(folder)
    assert _unsynced(after, instance) == expected  # other_box untouched


def test_automation_requests_exactly_the_unsynced_assets(tmp_path):
    folder = _folder(tmp_path)
    instance = dg.DagsterInstance.ephemeral()
    before = build_definitions(folder)
    _record_all(before, instance)
    first = dg.evaluate_automation_conditions(defs=before, instance=instance)
    assert first.total_requested == 0, [str(r.key) for r in first.results if r.true_subset.size]
    _edit(folder, "t: 1.0,", "t: 1.1,")
    after = build_definitions(folder)
    second = dg.evaluate_automation_conditions(defs=after, instance=instance, cursor=first.cursor)
    requested = {r.key.to_user_string() for r in second.results if r.true_subset.size}
    # the downstream assets follow in the same run once their upstream is requested
    # exactly the unsynced assets; injected_motion and below wait for the keyframes' blocking check
    # to pass on the new keyframes, then follow (their upstream has a new data version)
    assert requested == {"pick_box/task_spec"} | VIDEO, requested


def test_a_new_grid_point_adds_partitions_and_leaves_the_rest_in_sync(tmp_path):
    folder = _folder(tmp_path)
    instance = dg.DagsterInstance.ephemeral()
    before = build_definitions(folder)
    _record_all(before, instance)
    _edit(folder, "grid: [{xy: [0.0, -0.15]}]", "grid: [{xy: [0.0, -0.15]}, {xy: [0.03, -0.15]}]")
    after = build_definitions(folder)
    graph = after.resolve_asset_graph()
    keys = graph.get(dg.AssetKey(["pick_box", "rollouts"])).partitions_def.get_partition_keys()
    assert len(keys) == 4
    # the two new partitions are missing and the spec JSON changed; the existing rollouts, and what
    # reads them, stay in sync until the new ones are materialized
    # (the evaluation keeps its trials off every grid point, so it reads the grid too)
    assert _unsynced(after, instance) == {"pick_box/task_spec", "pick_box/rollouts[g0-1__wood_block-soda_can]",
                                          "pick_box/rollouts[g1-1__wood_block-soda_can]", "pick_box/eval_report"}


# --------------------------------------------------------------------------- retraining schedule

def _checkpoint_event(defs, method: str, dataset_version: str) -> dg.AssetMaterialization:
    node = defs.resolve_asset_graph().get(dg.AssetKey(["pick_box", "checkpoint"]))
    return dg.AssetMaterialization(asset_key=node.key, partition=method, metadata={"dataset_version": dataset_version},
                                   tags={"dagster/code_version": node.code_version})


def test_retraining_schedule_skips_unless_something_upstream_changed(tmp_path):
    folder = _folder(tmp_path)
    defs = build_definitions(folder)
    schedule = defs.resolve_schedule_def("pick_box_retrain")
    assert schedule.cron_schedule == "0 3 * * 1" and schedule.job_name == "pick_box_train"
    instance = dg.DagsterInstance.ephemeral()
    task = load_task(folder / "pick_box.yaml")

    def tick():
        out = retraining_requests(task, instance)
        return (out, None) if isinstance(out, list) else ([], out.skip_message)

    requests, skipped = tick()
    assert not requests and "never materialized" in skipped
    dataset = dg.AssetKey(["pick_box", "augmented_dataset"])
    instance.report_runless_asset_event(dg.AssetMaterialization(dataset, tags={"dagster/data_version": "aaaa1111"}))
    requests, _ = tick()
    assert sorted(r.partition_key for r in requests) == ["bidp", "dp3", "equibot"]  # none trained yet
    for method in ("bidp", "dp3", "equibot"):
        instance.report_runless_asset_event(_checkpoint_event(defs, method, "aaaa1111"))
    requests, skipped = tick()
    assert not requests and "trained on dataset aaaa1111" in skipped
    instance.report_runless_asset_event(dg.AssetMaterialization(dataset, tags={"dagster/data_version": "bbbb2222"}))
    requests, _ = tick()
    assert sorted(r.partition_key for r in requests) == ["bidp", "dp3", "equibot"]  # a new dataset


def test_evaluation_follows_once_the_retraining_batch_has_finished(tmp_path):
    from dagster._core.events import DagsterEvent, DagsterEventType
    from dagster._core.storage.dagster_run import DagsterRun
    folder = _folder(tmp_path)
    defs = build_definitions(folder)
    sensor = defs.resolve_sensor_def("pick_box_evaluate_retrained")
    assert sensor.job_name == "pick_box_evaluate" and sensor.default_status == dg.DefaultSensorStatus.RUNNING
    assert [k.to_user_string() for k in defs.resolve_job_def("pick_box_evaluate").asset_layer.selected_asset_keys] \
        == ["pick_box/eval_report"]
    instance = dg.DagsterInstance.ephemeral()
    task = load_task(folder / "pick_box.yaml")

    def sense():
        out = evaluation_request(task, instance)
        return (out, None) if isinstance(out, dg.RunRequest) else (None, out.skip_message)

    assert "no retraining run" in sense()[1]
    dataset = dg.AssetKey(["pick_box", "augmented_dataset"])
    instance.report_runless_asset_event(dg.AssetMaterialization(dataset, tags={"dagster/data_version": "aaaa1111"}))
    requests = retraining_requests(task, instance)
    batch = requests[0].tags["yoto/retrain_batch"]
    assert {r.tags["yoto/retrain_batch"] for r in requests} == {batch}
    runs = {}
    for r in requests:   # what the schedule's tick launches: one run per method, with the tick's tags
        run = DagsterRun(job_name="pick_box_train", run_id=f"train-{r.partition_key}", status=dg.DagsterRunStatus.STARTED,
                         tags={**r.tags, "dagster/partition": r.partition_key})
        runs[r.partition_key] = instance.add_run(run)
    assert "3 run(s) of pick_box_train not finished" in sense()[1]
    for i, method in enumerate(("bidp", "dp3", "equibot")):
        instance.report_runless_asset_event(_checkpoint_event(defs, method, "aaaa1111"))
        instance.run_storage.handle_run_event(runs[method].run_id, DagsterEvent(
            event_type_value=DagsterEventType.RUN_SUCCESS.value, job_name="pick_box_train"))
        request, skipped = sense()
        if i < 2:
            assert request is None and f"{2 - i} run(s) of pick_box_train not finished" in skipped
    assert request is not None and request.run_key == f"evaluate-{batch}"   # once all three have finished
    # an evaluation newer than every checkpoint (the automation sensor ran it): nothing to do
    instance.report_runless_asset_event(dg.AssetMaterialization(dg.AssetKey(["pick_box", "eval_report"])))
    assert "newer than every checkpoint" in sense()[1]
    # a retrained checkpoint after it: evaluate again (the run key dedups one request per batch)
    instance.report_runless_asset_event(_checkpoint_event(defs, "dp3", "aaaa1111"))
    assert sense()[0].run_key == f"evaluate-{batch}"

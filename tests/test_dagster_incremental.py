"""Incremental recompute: which assets an edit of a task file marks unsynced, and what the
automation sensor would then materialize (issue: Dagster operations, points 1 and 2).

Materializations are recorded with the provenance Dagster itself writes (code version, data
version, input data versions and event pointers), so the staleness below is Dagster's own
computation on our asset graph and code versions, without running the simulation stages.
"""
import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import dagster as dg  # noqa: E402
import pytest  # noqa: E402
from dagster._core.definitions.data_version import (CachingStaleStatusResolver, StaleStatus,  # noqa: E402
                                                    get_input_data_version_tag, get_input_event_pointer_tag)
from dagster._core.loader import LoadingContextForTest  # noqa: E402

from assets_defs.factory import build_definitions  # noqa: E402

from test_dagster_defs import FIXTURE, REPO  # noqa: E402


def _folder(tmp_path):
    folder = tmp_path / "task_specs"
    folder.mkdir()
    text = FIXTURE.read_text().replace("workcell: ../../task_specs/workcell.yaml", "workcell: workcell.yaml")
    (folder / "pick_box.yaml").write_text(text)
    (folder / "other_box.yaml").write_text(text.replace("name: pick_box", "name: other_box"))
    shutil.copy(REPO / "task_specs" / "workcell.yaml", folder / "workcell.yaml")
    return folder


def _record_all(defs: dg.Definitions, instance: dg.DagsterInstance) -> None:
    """Record a materialization of every asset, upstream first, as a run would."""
    graph = defs.resolve_asset_graph()
    for key in graph.toposorted_asset_keys:
        node = graph.get(key)
        tags = {"dagster/code_version": node.code_version, "dagster/data_version": f"{key.to_user_string()}-1"}
        for parent in node.parent_keys:
            record = instance.fetch_materializations(parent, limit=1).records[0]
            tags[get_input_data_version_tag(parent)] = record.asset_materialization.tags["dagster/data_version"]
            tags[get_input_event_pointer_tag(parent)] = str(record.storage_id)
        instance.report_runless_asset_event(dg.AssetMaterialization(asset_key=key, tags=tags))


def _unsynced(defs: dg.Definitions, instance: dg.DagsterInstance) -> set[str]:
    graph = defs.resolve_asset_graph()
    resolver = CachingStaleStatusResolver(instance, graph, loading_context=LoadingContextForTest(instance))
    return {k.to_user_string() for k in graph.materializable_asset_keys
            if resolver.get_status(k) != StaleStatus.FRESH}


def _edit(folder, old: str, new: str) -> None:
    path = folder / "pick_box.yaml"
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


VIDEO = {"pick_box/raw_video", "pick_box/hand_tracks", "pick_box/keyframes"}
EDITS = {
    # what the edit touches -> the assets it must leave unsynced (the task_spec JSON holds everything)
    "schedule": ('cron: "0 3 * * 1"', 'cron: "0 4 * * 1"', {"pick_box/task_spec"}),
    "teaching": ("t: 1.0,", "t: 1.1,", {"pick_box/task_spec"} | VIDEO),
    "placement": ("teach: {xy: [0.0, 0.15]", "teach: {xy: [0.02, 0.15]",
                  {"pick_box/task_spec", "pick_box/workcell"} | VIDEO),
    # the keyframe check reads the substeps (the motion mask follows from their arms)
    "substeps": ("min_height_m: 0.05}\n  - name: lift_can", "min_height_m: 0.06}\n  - name: lift_can",
                 {"pick_box/task_spec", "pick_box/keyframes"}),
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
    assert requested == {"pick_box/task_spec"} | VIDEO, requested

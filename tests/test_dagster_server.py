"""Adding a task is adding a YAML file, checked against a real `dagster dev` (tests/dagster_server.py):
drop a file into the task folder, reload the code location over GraphQL, see the new group, launch its
task_spec and watch it succeed; drop a broken file and the location still loads, the error (file, line,
field) shown on the invalid_specs asset. The server runs from a temp DAGSTER_HOME on a free port.
"""
from __future__ import annotations

import json

import pytest

from dagster_server import LOCATION, TERMINAL, dagster_dev, fixture_task_text, make_specs_folder

pytestmark = pytest.mark.slow

BASE_GROUPS = {"pick_box", "pull_drawer"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    work = tmp_path_factory.mktemp("dagster_dev")
    specs = make_specs_folder(work / "task_specs", repo_tasks=("pull_drawer",), fixture_tasks=("pick_box",))
    with dagster_dev(work, specs) as running:
        yield running


def _entries(node: dict) -> dict[str, dict]:
    return {e["label"]: e for e in node["metadataEntries"]}


def test_server_serves_one_group_per_task_file(server):
    groups = server.groups()
    assert BASE_GROUPS <= set(groups), groups
    assert "invalid_specs" not in groups, groups  # both files load
    for task in BASE_GROUPS:
        assert {f"{task}/task_spec", f"{task}/workcell"} <= set(groups[task]), groups[task]


def test_new_task_file_becomes_a_group_and_materializes(server):
    assert "place_box" not in server.groups()
    (server.specs / "place_box.yaml").write_text(fixture_task_text("place_box"))
    entry = server.reload()
    assert entry["loadStatus"] == "LOADED"
    groups = server.groups()
    assert {"place_box/task_spec", "place_box/workcell"} <= set(groups.get("place_box", [])), groups
    assert BASE_GROUPS <= set(groups)  # the others are still there

    nodes = {"/".join(n["assetKey"]["path"]): n for n in server.asset_nodes("place_box")}
    spec_node = nodes["place_box/task_spec"]
    assert "place_box.yaml" in spec_node["description"]
    assert _entries(spec_node)["source_file"]["path"] == str(server.specs / "place_box.yaml")
    assert "place_box_pipeline" in spec_node["jobNames"]

    run_id = server.launch_assets([["place_box", "task_spec"]])
    assert server.wait_run(run_id) == "SUCCESS"
    latest = server.latest_materialization(["place_box", "task_spec"])
    assert latest is not None and latest["runId"] == run_id
    spec = json.loads((server.runs / "place_box" / "task_spec" / "spec.json").read_text())
    assert spec["name"] == "place_box"
    assert {e["label"]: e for e in latest["metadataEntries"]}["spec_hash"]["text"] == spec["spec_hash"]
    # only the selected asset ran: the workcell of the new group has not been materialized
    assert server.latest_materialization(["place_box", "workcell"]) is None


BROKEN_ARM = fixture_task_text("broken_box").replace("    arm: R\n", "    arm: X\n")
NOT_YAML = "name: not_yaml\nobjects: [\n"


def test_broken_task_file_keeps_the_location_up_and_says_where(server):
    assert BROKEN_ARM != fixture_task_text("broken_box"), "the fixture no longer has a substep with arm: R"
    (server.specs / "broken.yaml").write_text(BROKEN_ARM)
    (server.specs / "not-yaml.yaml").write_text(NOT_YAML)
    server.reload()  # fails with the location's Python error if the location did not load
    groups = server.groups()
    assert BASE_GROUPS <= set(groups), groups
    assert set(groups.get("invalid_specs", [])) == {"invalid_specs/broken", "invalid_specs/not_yaml"}, groups

    nodes = {"/".join(n["assetKey"]["path"]): n for n in server.asset_nodes("invalid_specs")}
    broken = nodes["invalid_specs/broken"]
    arm_line = next(i for i, line in enumerate(BROKEN_ARM.splitlines(), 1) if "arm: X" in line)
    assert f"broken.yaml:{arm_line}: substeps[1].arm" in broken["description"], broken["description"]
    meta = _entries(broken)
    assert meta["file"]["path"] == str(server.specs / "broken.yaml")
    assert "substeps[1].arm" in meta["errors"]["mdStr"] and "broken.yaml" in meta["errors"]["mdStr"]
    syntax = nodes["invalid_specs/not_yaml"]
    assert "not-yaml.yaml" in syntax["description"] and "invalid YAML" in syntax["description"]

    # Materializing the error asset from the server fails with the same message.
    run_id = server.launch_assets([["invalid_specs", "broken"]])
    status = server.wait_for(f"run {run_id} to finish",
                             lambda: (s := server.run_status(run_id)) in TERMINAL and s, timeout=240, interval=1.0)
    assert status == "FAILURE"
    errors = server.run_errors(run_id)
    assert "broken.yaml" in errors and "substeps[1].arm" in errors, errors

    # Fixing the folder and reloading removes the error group again.
    (server.specs / "broken.yaml").unlink()
    (server.specs / "not-yaml.yaml").unlink()
    server.reload()
    assert "invalid_specs" not in server.groups()


def test_location_name_is_the_workspace_module():
    # The GraphQL calls above address the location by this name; workspace.yaml decides it.
    import yaml

    from dagster_server import WORKSPACE

    load_from = yaml.safe_load(WORKSPACE.read_text())["load_from"]
    assert [entry["python_module"]["module_name"] for entry in load_from] == [LOCATION]

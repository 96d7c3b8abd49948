"""The Dagster code location: definitions load and validate, one group per task file, a broken file is
isolated and reported with file/line/field, and one task's assets materialize into a temp instance."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json  # noqa: E402
import shutil  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import dagster as dg  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import assets_defs  # noqa: E402
from assets_defs.factory import INVALID_GROUP, TASK_SPECS_ENV, build_definitions, load_task_folder  # noqa: E402
from yoto_pipeline import artifacts  # noqa: E402
from yoto_pipeline.spec import discover_task_files  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "tests" / "fixtures" / "pick_box.yaml"
WORKCELL = REPO / "task_specs" / "workcell.yaml"


def _specs_folder(tmp_path: Path, **extra_files: str) -> Path:
    """A self-contained task folder: the shared workcell, pick_box.yaml, and any extra files."""
    folder = tmp_path / "task_specs"
    folder.mkdir(parents=True)
    shutil.copy(WORKCELL, folder / "workcell.yaml")
    text = FIXTURE.read_text().replace("workcell: ../../task_specs/workcell.yaml", "workcell: workcell.yaml")
    assert "workcell: workcell.yaml" in text
    (folder / "pick_box.yaml").write_text(text)
    for name, content in extra_files.items():
        (folder / name).write_text(content)
    return folder


def _specs(defs: dg.Definitions) -> dict[dg.AssetKey, dg.AssetSpec]:
    return {s.key: s for s in defs.resolve_all_asset_specs()}


def _code_refs(spec: dg.AssetSpec) -> list:
    return spec.metadata["dagster/code_references"].code_references


# --------------------------------------------------------------------------- the repository's definitions

def test_module_defs_validate_and_every_repo_task_has_its_group():
    dg.Definitions.validate_loadable(assets_defs.defs)
    folder = REPO / "task_specs"
    defs = build_definitions(folder)
    dg.Definitions.validate_loadable(defs)
    loaded = load_task_folder(folder)
    assert not loaded.invalid, "task files in task_specs/ that do not load:\n" + "\n".join(
        b.message for b in loaded.invalid)
    specs = _specs(defs)
    assert len(loaded.tasks) == len(discover_task_files(folder))
    for task in loaded.tasks:
        for asset in ("task_spec", "workcell"):
            key = dg.AssetKey([task.name, asset])
            assert key in specs, f"{task.path.name}: asset {key.to_user_string()} missing"
            assert specs[key].group_name == task.name
        assert defs.resolve_job_def(f"{task.name}_pipeline") is not None


# --------------------------------------------------------------------------- the factory on a fixture folder

def test_fixture_group_keys_deps_versions_and_code_references(tmp_path, monkeypatch):
    folder = _specs_folder(tmp_path)
    monkeypatch.setenv(TASK_SPECS_ENV, str(folder))
    defs = build_definitions()  # the folder comes from the environment
    dg.Definitions.validate_loadable(defs)
    specs = _specs(defs)
    ts, wc = dg.AssetKey(["pick_box", "task_spec"]), dg.AssetKey(["pick_box", "workcell"])
    rv, ht, kf, im, ro, ad, ck, ev = (dg.AssetKey(["pick_box", a]) for a in (
        "raw_video", "hand_tracks", "keyframes", "injected_motion", "rollouts", "augmented_dataset", "checkpoint",
        "eval_report"))
    summary = dg.AssetKey(["summary", "table_v"])
    assert set(specs) == {ts, wc, rv, ht, kf, im, ro, ad, ck, ev, summary}
    assert {d.asset_key for d in specs[ev].deps} == {ck, im} and [d.asset_key for d in specs[summary].deps] == [ev]
    assert [d.asset_key for d in specs[ck].deps] == [ad]
    assert specs[ck].partitions_def.get_partition_keys() == ["bidp", "dp3", "equibot"]
    assert {specs[k].group_name for k in specs} == {"pick_box", "summary"}
    # stages read their spec sections from the file (code versions), not through task_spec's data,
    # so an edit unsyncs only what reads it (tests/test_dagster_incremental.py)
    assert list(specs[wc].deps) == [] and list(specs[rv].deps) == []
    assert [d.asset_key for d in specs[ht].deps] == [rv]
    assert [d.asset_key for d in specs[kf].deps] == [ht]
    assert [d.asset_key for d in specs[im].deps] == [kf] and [d.asset_key for d in specs[ro].deps] == [im]
    assert [d.asset_key for d in specs[ad].deps] == [ro]
    assert specs[ro].partitions_def.get_partition_keys() == ["g0-0__wood_block-soda_can", "g1-0__wood_block-soda_can"]
    checks = {k for c in defs.asset_checks for k in c.check_keys}
    assert {dg.AssetCheckKey(kf, "count_and_mask_match_yaml"), dg.AssetCheckKey(im, "feasible_and_replay_passes")} <= checks
    assert specs[ts].code_version.startswith("0.1.0.task_spec")
    assert specs[wc].code_version.startswith("0.1.0.workcell")
    yaml_refs = [r for r in _code_refs(specs[wc]) if r.file_path == str(folder / "pick_box.yaml")]
    lines = FIXTURE.read_text().splitlines()
    assert sorted(lines[r.line_number - 1].split(":")[0] for r in yaml_refs) == ["objects", "placement"]
    assert any(r.file_path.endswith("factory.py") for r in _code_refs(specs[ts]))  # the Python body too


def test_code_version_follows_only_the_sections_an_asset_reads(tmp_path):
    base = _specs(build_definitions(_specs_folder(tmp_path / "a")))
    text = (tmp_path / "a" / "task_specs" / "pick_box.yaml").read_text()
    cron = _specs_folder(tmp_path / "b")
    (cron / "pick_box.yaml").write_text(text.replace('cron: "0 3 * * 1"', 'cron: "0 4 * * 1"'))
    moved = _specs_folder(tmp_path / "c")
    (moved / "pick_box.yaml").write_text(text.replace("teach: {xy: [0.0, 0.15]", "teach: {xy: [0.02, 0.15]"))
    by_cron, by_move = _specs(build_definitions(cron)), _specs(build_definitions(moved))
    ts, wc = dg.AssetKey(["pick_box", "task_spec"]), dg.AssetKey(["pick_box", "workcell"])
    assert by_cron[ts].code_version != base[ts].code_version
    assert by_cron[wc].code_version == base[wc].code_version  # the schedule does not change the scene
    assert by_move[ts].code_version != base[ts].code_version
    assert by_move[wc].code_version != base[wc].code_version


BROKEN = FIXTURE.read_text().replace("name: pick_box", "name: broken_box").replace(
    "    arm: R\n", "    arm: X\n")
NOT_YAML = "name: not_yaml\nobjects: [\n"


def test_broken_yaml_is_reported_and_does_not_stop_the_others(tmp_path, monkeypatch):
    dup = FIXTURE.read_text().replace("workcell: ../../task_specs/workcell.yaml", "workcell: workcell.yaml")
    folder = _specs_folder(tmp_path, **{"broken.yaml": BROKEN, "not-yaml.yaml": NOT_YAML, "pick_box_copy.yaml": dup})
    monkeypatch.setenv(TASK_SPECS_ENV, str(folder))
    defs = build_definitions()
    dg.Definitions.validate_loadable(defs)
    specs = _specs(defs)
    assert {dg.AssetKey(["pick_box", "task_spec"]), dg.AssetKey(["pick_box", "workcell"])} <= set(specs)

    broken = specs[dg.AssetKey([INVALID_GROUP, "broken"])]
    assert broken.group_name == INVALID_GROUP
    arm_line = next(i for i, line in enumerate(BROKEN.splitlines(), 1) if "arm: X" in line)
    assert f"broken.yaml:{arm_line}: substeps[1].arm:" in broken.description
    assert _code_refs(broken)[0].line_number == arm_line
    syntax = specs[dg.AssetKey([INVALID_GROUP, "not_yaml"])]
    assert "not-yaml.yaml" in syntax.description and "invalid YAML" in syntax.description
    dup_spec = specs[dg.AssetKey([INVALID_GROUP, "pick_box_copy"])]
    assert "already used by pick_box.yaml" in dup_spec.description
    assert "broken.yaml" in defs.metadata["invalid_task_specs"].value

    # materializing the error asset fails with the same message, naming file and field
    result = dg.materialize(list(defs.assets), resources=defs.resources, selection=[broken.key],
                            raise_on_error=False, instance=dg.DagsterInstance.ephemeral())
    assert not result.success
    failure = next(e for e in result.all_events if e.is_step_failure)
    text = failure.step_failure_data.error.message + str(failure.step_failure_data.user_failure_data)
    assert "broken.yaml" in text and "substeps[1].arm" in text


# --------------------------------------------------------------------------- materialization

def test_materialize_pick_box_group(tmp_path, monkeypatch):
    folder = _specs_folder(tmp_path)
    home, runs = tmp_path / "dagster_home", tmp_path / "runs"
    home.mkdir()
    shutil.copy(REPO / "deploy" / "dagster.sqlite.yaml", home / "dagster.yaml")
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    monkeypatch.setenv("YOTO_RUNS", str(runs))
    defs = build_definitions(folder)
    with dg.DagsterInstance.get() as instance:
        result = dg.materialize(list(defs.assets), resources=defs.resources, instance=instance,
                                selection=[dg.AssetKey(["pick_box", "task_spec"]), dg.AssetKey(["pick_box", "workcell"])])
        assert result.success
        ts_event = instance.get_latest_materialization_event(dg.AssetKey(["pick_box", "task_spec"]))
        wc_event = instance.get_latest_materialization_event(dg.AssetKey(["pick_box", "workcell"]))
    assert ts_event is not None and wc_event is not None

    spec_json = runs / "pick_box" / "task_spec" / "spec.json"
    data = json.loads(spec_json.read_text())
    assert data["name"] == "pick_box" and data["task"]["teaching"]["fps"] == 20  # a default filled in
    ts_meta = ts_event.asset_materialization.metadata
    assert ts_meta["spec_hash"].value == data["spec_hash"]
    assert (ts_meta["objects"].value, ts_meta["instances"].value, ts_meta["substeps"].value,
            ts_meta["keyframes"].value, ts_meta["rollout_partitions"].value) == (2, 2, 2, 6, 2)
    assert "| 2 | lift_can | R | can | 6 |" in ts_meta["substeps_table"].value

    wc_dir = runs / "pick_box" / "workcell"
    for name in ("scene.xml", "preview_left.png", "preview_right.png", "workcell.json"):
        assert (wc_dir / name).is_file(), name
    left = cv2.imread(str(wc_dir / "preview_left.png"))
    assert left.shape == (480, 640, 3) and left.std() > 10
    assert not [p for p in wc_dir.iterdir() if p.name.endswith(".tmp")]
    wc_meta = wc_event.asset_materialization.metadata
    assert wc_meta["preview"].value.startswith("![pick_box: left camera](data:image/png;base64,")
    stats = json.loads((wc_dir / "workcell.json").read_text())
    for k in ("nbody", "ngeom", "njnt", "nu"):
        assert wc_meta[k].value == stats[k] > 0, k
    assert stats["nu"] >= 14  # two 6-joint arms and two grippers at least
    assert stats["instances"] == {"block": "wood_block", "can": "soda_can"}
    assert wc_meta["timestep_s"].value == pytest.approx(0.002)
    assert wc_meta["sim_steps_per_s"].value > 500
    assert wc_meta["mjcf"].value == str(wc_dir / "scene.xml")

    # an asset refuses to run from a code location older than the task file it reads
    moved = folder / "pick_box.yaml"
    moved.write_text(moved.read_text().replace("teach: {xy: [0.0, 0.15]", "teach: {xy: [0.02, 0.15]"))
    with dg.DagsterInstance.get() as instance:
        again = dg.materialize(list(defs.assets), resources=defs.resources, instance=instance,
                               selection=[dg.AssetKey(["pick_box", "workcell"])], raise_on_error=False)
    assert not again.success
    failure = next(e for e in again.all_events if e.is_step_failure)
    assert "changed since the code location loaded it" in failure.step_failure_data.error.message + str(
        failure.step_failure_data.user_failure_data)


# --------------------------------------------------------------------------- run-output layout used by the assets

def test_runs_root_and_atomic_writes(tmp_path, monkeypatch):
    monkeypatch.setenv("YOTO_RUNS", str(tmp_path / "r"))
    layout = artifacts.RunLayout.for_task("t")
    assert layout.path("asset", "x.json") == tmp_path / "r" / "t" / "asset" / "x.json"
    target = artifacts.atomic_write_json(layout.path("asset", "x.json"), {"b": 1, "a": [1.5]})
    assert target.read_text() == '{\n  "a": [\n    1.5\n  ],\n  "b": 1\n}\n'
    with pytest.raises(artifacts.ArtifactError, match="strict JSON"):
        artifacts.atomic_write_json(target, {"a": float("nan")})
    assert json.loads(target.read_text()) == {"a": [1.5], "b": 1}  # previous version intact

    def failing_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(artifacts.os, "fsync", failing_fsync)
    with pytest.raises(artifacts.ArtifactError, match="x.json: write failed: No space left"):
        artifacts.atomic_write_bytes(target, b"partial")
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"a": [1.5], "b": 1}
    assert [p.name for p in target.parent.iterdir()] == ["x.json"]  # no temp file left behind
    with pytest.raises(artifacts.ArtifactError, match="not a PNG"):
        artifacts.atomic_write_png(layout.path("asset", "y.png"), b"GIF89a")
    png = artifacts.atomic_write_png(layout.path("asset", "y.png"), np.zeros((4, 6, 3), np.uint8))
    assert cv2.imread(str(png)).shape == (4, 6, 3)


@pytest.mark.slow
def test_materialize_video_stages_through_keyframes(tmp_path, monkeypatch):
    """raw_video (synthetic render) -> hand_tracks -> keyframes with its blocking check, for pick_box."""
    folder = _specs_folder(tmp_path)
    monkeypatch.setenv("YOTO_RUNS", str(tmp_path / "runs"))
    defs = build_definitions(folder)
    result = dg.materialize([*defs.assets, *defs.asset_checks], resources=defs.resources,
                            instance=dg.DagsterInstance.ephemeral(),
                            selection=[dg.AssetKey(["pick_box", a]) for a in ("raw_video", "hand_tracks", "keyframes")])
    assert result.success
    task_dir = tmp_path / "runs" / "pick_box"
    for rel in ("raw_video/left.mp4", "raw_video/right.mp4", "raw_video/calibration.json",
                "hand_tracks/hand_tracks.zarr", "hand_tracks/objects.npz", "keyframes/keyframes.json",
                "keyframes/keyframes_fig5.png", "keyframes/check.json"):
        assert (task_dir / rel).exists(), rel
    evals = result.get_asset_check_evaluations()
    assert [(ev.check_name, ev.passed) for ev in evals] == [("count_and_mask_match_yaml", True)], evals
    meta = result.asset_materializations_for_node("pick_box__keyframes")[0].metadata
    assert meta["count"].value == 6
    assert meta["figure"].value.startswith("![pick_box: Fig. 5](data:image/png;base64,")

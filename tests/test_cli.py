"""The `yoto` command line: validate, schema, kinds, and the subcommand registry."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from yoto_pipeline import cli
from yoto_pipeline.spec import KINDS, task_json_schema, workcell_json_schema

REPO = Path(__file__).resolve().parents[1]
TASKS = REPO / "task_specs"
BAD = Path(__file__).resolve().parent / "bad_specs"
TASK_FILES = sorted(p for p in TASKS.glob("*.yaml") if p.name != "workcell.yaml")


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under folder with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*"))}


# --------------------------------------------------------------------------- validate

def test_validate_accepts_every_task_file(capsys):
    code, out, _ = run(capsys, "validate", *map(str, TASK_FILES))
    assert code == 0
    lines = out.splitlines()
    assert lines[-1] == f"{len(TASK_FILES)} of {len(TASK_FILES)} files valid"
    assert [ln.split(": ok (")[0] for ln in lines[:-1]] == [str(p) for p in TASK_FILES]
    assert f"{TASKS / 'pull_drawer.yaml'}: ok (task pull_drawer: async, 2 object(s), 6 substeps, 10 keyframes " \
           f"[R R L R L L L L L R], 243 rollouts, 54 trials)" in lines


def test_validate_takes_a_folder_and_the_workcell(capsys):
    code, out, _ = run(capsys, "validate", str(TASKS), str(TASKS / "workcell.yaml"))
    assert code == 0
    assert out.splitlines()[-2] == f"{TASKS / 'workcell.yaml'}: ok (workcell yoto_bimanual_workcell, robot aubo_i5)"
    assert out.splitlines()[-1] == f"{len(TASK_FILES) + 1} of {len(TASK_FILES) + 1} files valid"


def test_validate_prints_every_issue_and_fails(capsys):
    bad = BAD / "demonstration_missing.yaml"
    code, out, _ = run(capsys, "validate", "-q", str(bad), str(TASKS / "uncover_lid.yaml"))
    assert code == 1
    assert out.splitlines() == [
        f"{bad}:85: demonstration.left_video: file not found: {BAD}/recordings/uncover_lid_left.mp4",
        f"{bad}:86: demonstration.right_video: file not found: {BAD}/recordings/uncover_lid_right.mp4",
        f"{bad}:87: demonstration.calibration: file not found: {BAD}/recordings/uncover_lid_calibration.json",
    ]


def test_validate_reports_valid_and_invalid_files_together(capsys):
    bad = BAD / "keyframe_count.yaml"
    code, out, _ = run(capsys, "validate", str(TASKS / "open_box.yaml"), str(bad))
    assert code == 1
    lines = out.splitlines()
    assert lines[0].startswith(f"{TASKS / 'open_box.yaml'}: ok (task open_box: sync")
    assert lines[1] == f"{bad}:105: keyframes.count: expected count 11 but the teaching has 10 keyframes"
    assert lines[2] == "1 of 2 files valid"


def test_validate_of_an_empty_folder_fails(capsys, tmp_path):
    code, out, _ = run(capsys, "validate", str(tmp_path))
    assert code == 1
    assert out == f"no task files found in {tmp_path}\n"


def test_console_script_exits_nonzero_and_writes_nothing(tmp_path):
    """`python -m yoto_pipeline.cli validate` on a bad file: exit 1, the issue on stdout, and no file
    created or touched in the working folder (no caches, no reports)."""
    work = tmp_path / "work"
    (work / "tests" / "bad_specs").mkdir(parents=True)
    (work / "task_specs").mkdir()
    shutil.copy(TASKS / "workcell.yaml", work / "task_specs" / "workcell.yaml")
    shutil.copy(BAD / "unknown_joint.yaml", work / "tests" / "bad_specs" / "unknown_joint.yaml")
    before = snapshot(work)
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, "-m", "yoto_pipeline.cli", "validate",
                           "tests/bad_specs/unknown_joint.yaml"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout == ("tests/bad_specs/unknown_joint.yaml:69: substeps[1].success.of[0].joint: object 'drawer' of kind "
                           "'drawer' has no joint 'hinge'; expected one of ['slide']\n")
    assert snapshot(work) == before
    ok = subprocess.run([sys.executable, "-m", "yoto_pipeline.cli", "validate", "-q", str(TASKS / "flip_basket.yaml")],
                        cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert (ok.returncode, ok.stdout) == (0, "")


# --------------------------------------------------------------------------- schema

def test_schema_to_stdout_is_valid_json_schema_for_every_task(capsys):
    jsonschema = pytest.importorskip("jsonschema")
    code, out, _ = run(capsys, "schema")
    assert code == 0
    schema = json.loads(out)
    assert schema == json.loads(json.dumps(task_json_schema()))
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for path in TASK_FILES:
        data = yaml.safe_load(path.read_text())
        assert not list(validator.iter_errors(data)), path.name
    broken = yaml.safe_load((TASKS / "uncover_lid.yaml").read_text())
    broken["substeps"][0]["arm"] = "both"
    assert [list(e.absolute_path) for e in validator.iter_errors(broken)] == [["substeps", 0, "arm"]]


def test_schema_written_to_a_file_atomically(capsys, tmp_path):
    target = tmp_path / "out" / "task.schema.json"
    code, out, _ = run(capsys, "schema", "-o", str(target))
    assert (code, out) == (0, "")
    assert json.loads(target.read_text()) == json.loads(json.dumps(task_json_schema()))
    assert sorted(p.name for p in target.parent.iterdir()) == ["task.schema.json"]  # no temporary left
    code, _, _ = run(capsys, "schema", "--workcell", "-o", str(target))
    assert code == 0
    assert json.loads(target.read_text()) == json.loads(json.dumps(workcell_json_schema()))


def test_atomic_write_keeps_the_old_file_when_it_fails(tmp_path, monkeypatch):
    target = tmp_path / "schema.json"
    target.write_text("old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(cli.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        cli.write_atomic(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["schema.json"]


# --------------------------------------------------------------------------- kinds

def test_kinds_table_lists_every_kind(capsys):
    code, out, _ = run(capsys, "kinds")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == ["kind", "sizes", "(cm)", "frames", "joints", "params", "(defaults)"]
    rows = {ln.split()[0]: ln for ln in lines[2:2 + len(KINDS)]}
    assert sorted(rows) == sorted(KINDS)
    assert "length x width x height" in rows["drawer"] and "body, handle, inner" in rows["drawer"]
    assert "slide" in rows["drawer"] and "travel_m=0.16" in rows["drawer"]
    assert "height x diameter" in rows["capped_bottle"] and "cap_turn, cap_rise" in rows["capped_bottle"]
    for name, info in KINDS.items():
        assert f"{name}: {info.description}" in lines


def test_kinds_json_matches_the_kind_table(capsys):
    code, out, _ = run(capsys, "kinds", "--json")
    assert code == 0
    table = {k["kind"]: k for k in json.loads(out)}
    assert sorted(table) == sorted(KINDS)
    for name, info in KINDS.items():
        assert table[name]["frames"] == list(info.frames)
        assert table[name]["joints"] == list(info.joints)
        assert table[name]["params"] == info.params
        assert table[name]["sizes_cm"] == list(info.size_labels)


# --------------------------------------------------------------------------- the registry

def test_registry_holds_the_subcommands_and_refuses_duplicates():
    assert {"validate", "schema", "kinds"} <= set(cli.COMMANDS)
    with pytest.raises(ValueError, match="registered twice"):
        cli.command("validate", "again")(lambda args: 0)


def test_a_registered_subcommand_is_reachable(capsys, monkeypatch):
    monkeypatch.setattr(cli, "COMMANDS", dict(cli.COMMANDS))
    seen = {}

    def configure(parser):
        parser.add_argument("--times", type=int, default=1)

    @cli.command("echo", "test subcommand", configure)
    def run_echo(args):
        seen["times"] = args.times
        return 3

    assert cli.main(["echo", "--times", "4"]) == 3
    assert seen == {"times": 4}


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        cli.main(["frobnicate"])
    assert exc.value.code == 2
    assert "invalid choice: 'frobnicate'" in capsys.readouterr().err

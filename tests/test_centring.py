"""Keypose centring (proliferate/centring.py): the search for the offsets a replay tolerates, the
shift to their middle, the passes over groups, the task file's section and the injection's use."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.proliferate.centring import centre_keyposes, keypose_groups, repair_keyposes, substep_of_keyframe
from yoto_pipeline.proliferate.inject import inject
from yoto_pipeline.proliferate.reference import reference_keyframes
from yoto_pipeline.spec import SpecError, load_task
from yoto_pipeline.spec.models import Injection, KeyposeCentring, Substep

SPECS = Path(__file__).resolve().parents[1] / "task_specs"


def _substeps(*ends: tuple[str, str, int]) -> list[Substep]:
    return [Substep.model_validate({"name": n, "arm": a, "object": "box", "end_keyframe": e,
                                    "success": {"type": "lifted", "object": "box", "min_height_m": 0.01}})
            for n, a, e in ends]


# keyframes 0-3; L executes 0, 1, 3 (its keyframe 1 in the world frame), R executes 2, 3
SUBSTEPS = _substeps(("reach", "L", 2), ("push", "LR", 4))
SPLIT = {"L": [0, 1, 3], "R": [2, 3]}
ANCHORS = [{"L": "box/top", "R": "world"}, {"L": "world", "R": "world"},
           {"L": "world", "R": "box/side"}, {"L": "box/top", "R": "box/side"}]
YAW = np.radians(30.0)
FRAMES = {"world": np.eye(4), "box/top": np.eye(4), "box/side": np.eye(4)}
FRAMES["box/side"][:3, :3] = [[np.cos(YAW), -np.sin(YAW), 0], [np.sin(YAW), np.cos(YAW), 0], [0, 0, 1]]


def _poses() -> np.ndarray:
    poses = np.tile(np.eye(4), (4, 2, 1, 1))
    poses[..., :3, 3] = np.arange(24).reshape(4, 2, 3) * 0.01
    return poses


def test_groups_are_an_arms_object_keyposes_of_a_substep():
    assert keypose_groups(SUBSTEPS, SPLIT, ANCHORS) == [("reach", "L", [0]), ("push", "L", [3]),
                                                        ("push", "R", [2, 3])]
    assert keypose_groups(SUBSTEPS, SPLIT, ANCHORS, only=["push"], group="keyframe") == [
        ("push", "L", [3]), ("push", "R", [2]), ("push", "R", [3])]


def test_each_group_moves_to_the_middle_of_its_window_axis_by_axis():
    base = _poses()
    side = FRAMES["box/side"][:3, :3]

    def offset_of_r(poses):  # R's keyposes of "push" in box/side coordinates, mm, relative to the start
        return side.T @ (poses[3, 1, :3, 3] - base[3, 1, :3, 3]) * 1000

    def failure(poses):
        # L's keyframe 0 passes along box/top x from -2 to +6 mm; R's group along box/side y from -7 to +1 mm
        lx = (poses[0, 0, 0, 3] - base[0, 0, 0, 3]) * 1000
        if not -2.5 < lx < 6.5:
            return "reach: L off the part"
        ry = offset_of_r(poses)[1]
        if not -7.5 < ry < 1.5:
            return "push: R slips"
        return None

    config = KeyposeCentring(step_mm=2, max_mm=8)
    poses, windows, replays = centre_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES, config, failure)
    by = {(w.substep, w.arm, w.axis): w for w in windows}
    assert len(windows) == 9
    lx = by[("reach", "L", "x")]
    assert (lx.low_mm, lx.high_mm, lx.limited, lx.shift_mm) == (-2, 6, True, 2)
    assert lx.below == lx.above == "reach: L off the part"
    assert by[("reach", "L", "y")].shift_mm == 0 and not by[("reach", "L", "y")].limited
    ry = by[("push", "R", "y")]
    # -6..0 found in steps of 2: the middle -3 is half-way between two tried offsets, tried, and taken
    assert (ry.low_mm, ry.high_mm, ry.shift_mm, ry.above) == (-6, 0, -3, "push: R slips")
    assert np.allclose((poses[0, 0, :3, 3] - base[0, 0, :3, 3]) * 1000, [2, 0, 0])
    assert np.allclose(offset_of_r(poses), [0, -3, 0])
    # R's keyframe 2 moves with its group; world-anchored keyposes and other arms do not move
    assert np.allclose(side.T @ (poses[2, 1, :3, 3] - base[2, 1, :3, 3]) * 1000, [0, -3, 0])
    assert np.allclose(poses[1], base[1]) and np.allclose(poses[3, 0], base[3, 0])
    assert np.allclose(poses[..., :3, :3], base[..., :3, :3])
    assert failure(poses) is None
    # each axis tries at most 4 steps either way, plus a half-step middle
    assert replays <= 9 * 8 + 9
    # a second pass over single keyposes finds every keypose centred already
    again, windows2, _ = centre_keyposes(poses, SUBSTEPS, SPLIT, ANCHORS, FRAMES,
                                         KeyposeCentring(step_mm=2, max_mm=8, groups=["keyframe"]), failure)
    assert len(windows2) == 3 * 4 and all(w.shift_mm == 0 for w in windows2)
    assert np.allclose(again, poses)


def test_a_window_with_no_room_either_way_leaves_the_group():
    base = _poses()
    poses, windows, _ = centre_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES,
                                        KeyposeCentring(step_mm=1, max_mm=3, substeps=["reach"]),
                                        lambda p: None if np.allclose(p, base) else "moved")
    assert np.allclose(poses, base)
    assert [(w.low_mm, w.high_mm, w.shift_mm, w.limited) for w in windows] == [(0, 0, 0, True)] * 3


def test_a_failing_substep_is_repaired_by_the_least_nudge_of_one_group():
    base = _poses()
    side = FRAMES["box/side"][:3, :3]

    def failure(poses):
        # "push" passes only with R's keyframe 3 at +3..+5 mm along box/side z (or its whole group at
        # -4 mm along y, a larger nudge that must not be the one taken)
        d3 = side.T @ (poses[3, 1, :3, 3] - base[3, 1, :3, 3]) * 1000
        d2 = side.T @ (poses[2, 1, :3, 3] - base[2, 1, :3, 3]) * 1000
        if 3.5 < d3[2] < 5.5 and np.allclose(d2, 0):
            return None
        if np.allclose(d3, d2) and np.isclose(d3[1], -4) and np.allclose(d3[[0, 2]], 0):
            return None
        return "push: R slips"

    config = KeyposeCentring(step_mm=1, max_mm=6, groups=["keyframe", "substep"], repair=True)
    assert substep_of_keyframe(SUBSTEPS, 3) == "push" and substep_of_keyframe(SUBSTEPS, 1) == "reach"
    poses, shift, replays = repair_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES, config, failure, "push")
    assert (shift.substep, shift.arm, shift.keyframes, shift.frame, shift.axis, shift.shift_mm) == (
        "push", "R", [3], "box/side", "z", 4)
    assert failure(poses) is None
    assert np.allclose(np.delete(poses, 3, axis=0), np.delete(base, 3, axis=0)) and np.allclose(poses[3, 0], base[3, 0])
    # smaller nudges first, over every group of the substep (L's 3, R's 2, R's 3, R's 2-3; L's substep
    # group is its keyframe 3 again) and axis
    assert replays == 3 * (4 * 3 * 2) + (2 * 3 * 2 + 2 * 2 + 1)
    # nothing within reach: no repair, and the motion is left to be reported; after "push" the
    # previous substep ("reach": L's 0) is tried
    none, no_shift, tried = repair_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES,
                                            KeyposeCentring(step_mm=1, max_mm=2, repair=True), failure, "push")
    assert none is None and no_shift is None and tried == 2 * 2 * 3 * 2 + 2 * 1 * 3 * 2
    # a substep outside config.substeps is not searched
    _, _, tried = repair_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES,
                                  KeyposeCentring(step_mm=1, max_mm=2, repair=True, substeps=["reach"]), failure, "push")
    assert tried == 2 * 1 * 3 * 2

    def reach_failure(poses):   # a failure in "push" that only L's keyframe 0 in "reach" can mend
        return None if np.isclose((poses[0, 0, 1, 3] - base[0, 0, 1, 3]) * 1000, -2) else "push: lid slips"

    mended, shift, _ = repair_keyposes(base, SUBSTEPS, SPLIT, ANCHORS, FRAMES, config, reach_failure, "push")
    assert (shift.substep, shift.arm, shift.keyframes, shift.axis, shift.shift_mm) == ("reach", "L", [0], "y", -2)
    assert reach_failure(mended) is None


def _write(tmp_path: Path, text: str) -> Path:
    for name in ("workcell.yaml",):
        (tmp_path / name).write_text((SPECS / name).read_text())
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return path


def test_the_task_file_section_is_checked(tmp_path):
    text = (SPECS / "uncover_lid.yaml").read_text()
    good = text.replace("\nevaluation:", "\ninjection:\n  centre_keyposes: {step_mm: 1, max_mm: 4, groups: "
                                          "[keyframe, substep], substeps: [lift_lid]}\n\nevaluation:", 1)
    spec = load_task(_write(tmp_path, good)).spec
    assert spec.injection.centre_keyposes == KeyposeCentring(step_mm=1, max_mm=4, groups=["keyframe", "substep"],
                                                             substeps=["lift_lid"])
    assert load_task(SPECS / "uncover_lid.yaml").spec.injection.centre_keyposes is None
    bad = good.replace("substeps: [lift_lid]", "substeps: [lift_the_lid]")
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, bad))
    names = [s.name for s in spec.substeps]
    assert [(i.path, i.message) for i in err.value.issues] == [
        ("injection.centre_keyposes.substeps[0]", f"unknown substep 'lift_the_lid'; expected one of {names}")]
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, good.replace("step_mm: 1, max_mm: 4", "step_mm: 5, max_mm: 4")))
    assert "step_mm (5.0) must not exceed max_mm (4.0)" in str(err.value)


def test_injection_centres_the_keyposes_and_reports_the_windows(tmp_path):
    lid = load_task(SPECS / "uncover_lid.yaml")
    first = lid.spec.substeps[0].name
    config = KeyposeCentring(step_mm=2, max_mm=2, substeps=[first])
    task = dataclasses.replace(lid, spec=lid.spec.model_copy(update={"injection": Injection(centre_keyposes=config)}))
    plain = inject(lid, reference_keyframes(lid), tmp_path / "plain", video=False)
    centred = inject(task, reference_keyframes(task), tmp_path / "centred", video=False)
    assert plain.passed and centred.passed, centred.summary()
    report = centred.diagnostics["centring"]
    windows = report["windows"]
    groups = keypose_groups(lid.spec.substeps, plain.split, [{a: kp[a].anchor for a in kp} for kp in plain.keyposes],
                            only=[first])
    assert len(windows) == 3 * len(groups) > 0
    assert report["replays"] >= 1 + 2 * len(windows)
    for w in windows:
        assert w["substep"] == first and w["low_mm"] <= w["shift_mm"] <= w["high_mm"]
        assert -2 <= w["low_mm"] <= 0 <= w["high_mm"] <= 2
    # every keypose moved by its group's shifts along its anchor frame's axes, and no other
    anchors = {f: np.asarray(T) for f, T in plain.anchors.items()}
    expected = {}
    for w in windows:
        for k in w["keyframes"]:
            kp = plain.keyposes[k][w["arm"]]
            axis = "xyz".index(w["axis"])
            expected[(k, w["arm"])] = expected.get((k, w["arm"]), 0) + anchors[kp.anchor][:3, axis] * w["shift_mm"] / 1000
    for k, (a, b) in enumerate(zip(plain.keyposes, centred.keyposes)):
        for arm in ("L", "R"):
            moved = np.asarray(b[arm].T_world)[:3, 3] - np.asarray(a[arm].T_world)[:3, 3]
            assert np.allclose(moved, expected.get((k, arm), 0), atol=1e-9), (k, arm)
    assert "centring" not in plain.diagnostics
    # the Dagster asset shows the windows as a table, keyframes 1-based as in the task file
    from assets_defs.metadata import centring_rows
    rows = centring_rows(report)
    assert len(rows) == len(windows)
    assert rows[0]["keyframes"] == ", ".join(str(k + 1) for k in windows[0]["keyframes"])
    assert (rows[0]["passes from mm"], rows[0]["to mm"], rows[0]["shift mm"]) == (
        windows[0]["low_mm"], windows[0]["high_mm"], windows[0]["shift_mm"])


def test_injection_repairs_a_grasp_read_too_far_off_and_reports_the_nudge(tmp_path):
    # uncover_lid's L grasp (keyframe 2, tied to lidded_box/skirt_py) lifts the lid with the grasp up
    # to +10 mm along the skirt's x (probed with the centring's search); read 12 mm off, lift_lid fails
    lid = load_task(SPECS / "uncover_lid.yaml")
    keyframes = reference_keyframes(lid)
    plain = inject(lid, keyframes, None, video=False)
    assert plain.keyposes[2]["L"].anchor == "lidded_box/skirt_py"
    axis = np.asarray(plain.anchors["lidded_box/skirt_py"])[:3, 0]
    kf = keyframes.keyframes[2]
    off = kf.poses["L"].model_copy(update={"position": list(np.asarray(kf.poses["L"].position) + 0.012 * axis),
                                           "position_camera": None, "rotation_camera": None})
    moved = keyframes.model_copy(update={"keyframes": [
        *keyframes.keyframes[:2], kf.model_copy(update={"poses": {**kf.poses, "L": off}}), *keyframes.keyframes[3:]]})
    first = lid.spec.substeps[0].name
    no_repair = KeyposeCentring(step_mm=4, max_mm=4, substeps=[first])
    task = dataclasses.replace(lid, spec=lid.spec.model_copy(update={"injection": Injection(centre_keyposes=no_repair)}))
    failed = inject(task, moved, None, video=False, raise_on_failure=False)
    assert not failed.passed and failed.issues[0].keyframe == lid.spec.substeps[1].end_keyframe - 1
    assert failed.diagnostics["centring"]["skipped"] and "repair" not in failed.diagnostics["centring"]

    repair = no_repair.model_copy(update={"repair": True})
    task = dataclasses.replace(lid, spec=lid.spec.model_copy(update={"injection": Injection(centre_keyposes=repair)}))
    mended = inject(task, moved, tmp_path, video=False)
    assert mended.passed, mended.summary()
    report = mended.diagnostics["centring"]["repair"]
    assert report["substep"] == lid.spec.substeps[1].name and "lift_lid" in report["failure"]
    # lift_lid's own keyposes are outside the task file's substeps: L's grasp group of close_to_lid
    # moves back along the skirt's x, the least nudge that passes
    assert report["shift"] == {"substep": first, "arm": "L", "keyframes": [0, 1, 2], "frame": "lidded_box/skirt_py",
                               "axis": "x", "shift_mm": -4.0}
    assert report["replays"] == 2
    assert mended.diagnostics["centring"]["windows"]
    from assets_defs.metadata import repair_rows
    assert repair_rows(mended.diagnostics["centring"])[0]["nudge"] == "L keyframes 1, 2, 3 -4 mm along lidded_box/skirt_py x"

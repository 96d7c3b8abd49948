"""The task DSL: the seven task files (paper facts, counts, placements, keyposes) and the corpus of
bad specs in tests/bad_specs, each of which must fail with exactly the expected messages."""
from __future__ import annotations

import itertools
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from yoto_pipeline.spec import KINDS, SpecError, load_task, task_json_schema
from yoto_pipeline.spec.loader import discover_task_files
from yoto_pipeline.spec.semantics import cron_problem

# Frame lists grow as builders gain frames; the messages quote the current table.
DRAWER_FRAMES = list(KINDS["drawer"].frames)

REPO = Path(__file__).resolve().parents[1]
TASKS = REPO / "task_specs"
BAD = Path(__file__).resolve().parent / "bad_specs"

TASK_NAMES = ["pull_drawer", "pour_water", "unscrew_bottle", "uncover_lid", "open_box", "reorient_pen",
              "flip_basket"]
PAPER_TASKS = TASK_NAMES[:5]


@pytest.fixture(scope="module")
def tasks():
    return {name: load_task(TASKS / f"{name}.yaml") for name in TASK_NAMES}


# --------------------------------------------------------------------------- the task files

def test_every_task_file_is_one_of_the_seven():
    assert sorted(p.stem for p in discover_task_files(TASKS)) == sorted(TASK_NAMES)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_task_file_validates(name):
    task = load_task(TASKS / f"{name}.yaml")
    assert task.spec.name == name
    assert task.workcell.name == "yoto_bimanual_workcell"


# Table II of the paper, plus the two appendix tasks (ours).
TABLE = {
    #  name:           sync,  substep arms,                     keyframes, instances,           grid,       rollouts, trials/comb, trials
    "pull_drawer":    (False, ["L", "R", "L", "L", "L", "R"], 10, {"drawer": 3, "item": 9}, {"drawer": 3, "item": 3}, 243, 2, 54),
    "pour_water":     (False, ["R", "L", "R", "L", "L", "R"], 11, {"water_bottle": 6, "mug": 3},
                       {"water_bottle": 3, "mug": 3}, 162, 2, 36),
    "unscrew_bottle": (False, ["L", "L", "R", "R", "L"], 12, {"capped_bottle": 6}, {"capped_bottle": 9}, 54, 5, 30),
    "uncover_lid":    (True, ["LR"] * 3, 12, {"lidded_box": 5}, {"lidded_box": 9}, 45, 5, 25),
    "open_box":       (True, ["LR"] * 4, 16, {"flap_box": 4}, {"flap_box": 9}, 36, 5, 20),
    "reorient_pen":   (False, ["L", "L", "L", "R", "R", "R"], 12, {"pen_l": 2, "pen_r": 2, "cup": 1},
                       {"pen_l": 3, "pen_r": 3, "cup": 1}, 36, 3, 12),
    "flip_basket":    (True, ["LR"] * 4, 12, {"basket": 3}, {"basket": 9}, 27, 5, 15),
}


@pytest.mark.parametrize("name", TASK_NAMES)
def test_task_statistics(tasks, name):
    spec = tasks[name].spec
    sync, arms, count, instances, grid, rollouts, per_combination, trials = TABLE[name]
    assert spec.synchronous is sync
    assert [s.arm for s in spec.substeps] == arms
    assert spec.keyframes.count == count == len(spec.teaching.keyframes)
    assert {o.name: len(o.instances) for o in spec.objects} == instances
    assert {n: len(p.grid) for n, p in spec.placement.objects.items()} == grid
    assert spec.rollout_partition_count == rollouts
    assert spec.evaluation.trials_per_combination == per_combination
    assert spec.evaluation_trial_count == trials


def test_pull_drawer_motion_mask_is_the_papers(tasks):
    spec = tasks["pull_drawer"].spec
    assert spec.motion_mask_string == "R R L R L L L L L R"
    assert spec.motion_mask == [(0, 1), (0, 1), (1, 0), (0, 1), (1, 0), (1, 0), (1, 0), (1, 0), (1, 0), (0, 1)]


@pytest.mark.parametrize("name", TASK_NAMES)
def test_motion_mask_matches_synchrony(tasks, name):
    spec = tasks[name].spec
    arms = spec.motion_mask_string.split()
    if spec.synchronous:
        assert set(arms) == {"LR"}
    else:
        assert set(arms) == {"L", "R"}


@pytest.mark.parametrize("name", TASK_NAMES)
def test_held_out_instances(tasks, name):
    """OOD evaluation on pull drawer and uncover lid only, holding out the last instance of each object."""
    for obj in tasks[name].spec.objects:
        expected = [obj.instances[-1].category] if name in ("pull_drawer", "uncover_lid") else []
        assert obj.held_out == expected, obj.name


@pytest.mark.parametrize("name", TASK_NAMES)
def test_training_profiles(tasks, name):
    spec = tasks[name].spec
    quick, paper = spec.training.profiles["quick"], spec.training.profiles["paper"]
    assert (quick.epochs, quick.batch_size, quick.augmentation_multiplier, quick.max_rollouts,
            quick.eval_trials_per_combination) == (3, 16, 5, 4, 1)
    assert paper.epochs == (500 if name in ("pull_drawer", "pour_water") else 1000)
    assert (paper.batch_size, paper.augmentation_multiplier, paper.num_points) == (64, 100, 1024)
    assert spec.augmentation.multiplier == 100


def test_schedules_are_weekly_and_staggered(tasks):
    days = []
    for name, task in tasks.items():
        cron = task.spec.schedule.cron
        assert cron_problem(cron) is None
        minute, hour, day, month, weekday = cron.split()
        assert (day, month) == ("*", "*") and weekday.isdigit(), f"{name}: {cron!r} is not weekly"
        days.append(int(weekday) % 7)
    assert len(set(days)) == len(days), f"two tasks retrain on the same weekday: {days}"


# Objects the jaws close across, and the size across them (cm) per instance.
GRASPED_ACROSS = {
    ("pull_drawer", "item"): lambda inst: min(inst.size_cm[:2]),
    ("pour_water", "water_bottle"): lambda inst: inst.size_cm[1],
    ("unscrew_bottle", "capped_bottle"): lambda inst: inst.size_cm[1],
    ("unscrew_bottle", "capped_bottle/cap"): lambda inst: inst.params.get(
        "cap_diameter_cm", KINDS["capped_bottle"].params["cap_diameter_cm"]),
    ("reorient_pen", "pen_l"): lambda inst: inst.size_cm[1],
    ("reorient_pen", "pen_r"): lambda inst: inst.size_cm[1],
}


@pytest.mark.parametrize("task_name, target", sorted(GRASPED_ACROSS))
def test_grasped_objects_fit_the_80mm_jaws(tasks, task_name, target):
    spec = tasks[task_name].spec
    obj = spec.object(target.split("/")[0])
    for inst in obj.instances:
        across = GRASPED_ACROSS[(task_name, target)](inst)
        assert 0.5 <= across <= 7.5, f"{obj.name}/{inst.category}: {across} cm across the jaws"


@pytest.mark.parametrize("name", TASK_NAMES)
def test_instances_are_plausible_and_distinct(tasks, name):
    for obj in tasks[name].spec.objects:
        colors = [tuple(i.color) for i in obj.instances]
        assert len(set(colors)) == len(colors), f"{obj.name}: two instances share a colour"
        for inst in obj.instances:
            assert 0.005 <= inst.mass_kg <= 2.0, f"{obj.name}/{inst.category}: {inst.mass_kg} kg"
            assert all(1.0 <= s <= 40.0 for s in inst.size_cm), f"{obj.name}/{inst.category}: {inst.size_cm} cm"


# Which arm uses each object: its side of the table follows (L on +y, R on -y, shared near y = 0).
SIDES = {
    "pull_drawer": {"drawer": "shared", "item": "L"},
    "pour_water": {"water_bottle": "L", "mug": "R"},
    "unscrew_bottle": {"capped_bottle": "L"},
    "uncover_lid": {"lidded_box": "shared"},
    "open_box": {"flap_box": "shared"},
    "reorient_pen": {"pen_l": "L", "pen_r": "R", "cup": "shared"},
    "flip_basket": {"basket": "shared"},
}
REACH_X, REACH_Y = (-0.25, 0.30), (-0.30, 0.30)


@pytest.mark.parametrize("name", TASK_NAMES)
def test_placements_within_reach_and_on_their_arms_side(tasks, name):
    spec = tasks[name].spec
    assert set(spec.placement.objects) == set(SIDES[name])
    shift = spec.augmentation.translation_m
    assert 0 < shift.x[1] - shift.x[0] <= 0.1 and 0 < shift.y[1] - shift.y[0] <= 0.1
    assert -30 <= spec.augmentation.yaw_deg[0] < spec.augmentation.yaw_deg[1] <= 30
    for obj_name, place in spec.placement.objects.items():
        area = place.valid_area
        assert REACH_X[0] <= area.x[0] and area.x[1] <= REACH_X[1], f"{obj_name}: x {area.x}"
        assert REACH_Y[0] <= area.y[0] and area.y[1] <= REACH_Y[1], f"{obj_name}: y {area.y}"
        side = SIDES[name][obj_name]
        if side == "L":
            assert area.y[0] > 0, f"{obj_name} is a left-arm object but its area reaches y={area.y[0]}"
        elif side == "R":
            assert area.y[1] < 0, f"{obj_name} is a right-arm object but its area reaches y={area.y[1]}"
        else:
            assert abs(sum(area.y) / 2) <= 0.17, f"shared {obj_name} is not near y=0: y {area.y}"
        assert place.teach in place.grid, f"{obj_name}: the teaching placement is not one of the rollouts'"


def _footprint(kind: str, size_cm, params, xy, yaw_deg) -> np.ndarray:
    """Corners (4 x 2, m) of an object's footprint on the table, handles and protrusions included."""
    size = np.asarray(size_cm, float) / 100.0
    if KINDS[kind].shape == "cuboid":
        lo, hi = np.array([-size[0] / 2, -size[1] / 2]), np.array([size[0] / 2, size[1] / 2])
        if kind == "drawer":
            hi[0] += 0.052  # the bar handle in front of the +x face
    elif kind == "pen":
        lo, hi = np.array([-size[0] / 2, -size[1] / 2]), np.array([size[0] / 2, size[1] / 2])
    else:
        r = size[1] / 2
        lo, hi = np.array([-r, -r]), np.array([r, r])
        if kind == "mug":
            hi[0] += params.get("handle_size_cm", KINDS["mug"].params["handle_size_cm"]) / 100.0
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(xy)


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


@pytest.mark.parametrize("name", [n for n in TASK_NAMES if len(TABLE[n][3]) > 1])
def test_rollout_placements_do_not_overlap(tasks, name):
    """Every grid combination of a multi-object task, with every pair of instances, leaves the
    objects' footprints apart."""
    spec = tasks[name].spec
    objs = spec.objects
    for combo in itertools.product(*[spec.placement.objects[o.name].grid for o in objs]):
        for (oa, pa), (ob, pb) in itertools.combinations(zip(objs, combo), 2):
            for ia, ib in itertools.product(oa.instances, ob.instances):
                fa = _footprint(oa.kind, ia.size_cm, ia.params, pa.xy, pa.yaw_deg)
                fb = _footprint(ob.kind, ib.size_cm, ib.params, pb.xy, pb.yaw_deg)
                assert not _overlap(fa, fb), (f"{oa.name}/{ia.category} at {pa.xy} overlaps "
                                              f"{ob.name}/{ib.category} at {pb.xy}")


@pytest.mark.parametrize("name", TASK_NAMES)
def test_task_file_is_valid_under_the_json_schema(name):
    jsonschema = pytest.importorskip("jsonschema")
    data = yaml.safe_load((TASKS / f"{name}.yaml").read_text())
    jsonschema.Draft202012Validator(task_json_schema()).validate(data)


# --------------------------------------------------------------------------- keyposes in the world

@pytest.fixture(scope="module")
def world_keyframes(tasks):
    """Teaching keyframes of every task as world TCP targets in its teaching scene, and IK solvers."""
    pytest.importorskip("mujoco")
    from yoto_pipeline.motion.ik import arm_solvers
    from yoto_pipeline.motion.keyposes import teaching_keyframes
    from yoto_pipeline.world.scene import build_scene
    out = {}
    for name, task in tasks.items():
        out[name] = (teaching_keyframes(build_scene(task)), arm_solvers(task.workcell), task.workcell)
    return out


@pytest.mark.parametrize("name", TASK_NAMES)
def test_teaching_keyposes_stay_above_the_table(world_keyframes, name):
    keyframes, _, cell = world_keyframes[name]
    tip = cell.robot.gripper.tcp_depth_m
    for kf in keyframes:
        for arm, target in kf.targets.items():
            T = target.pose
            where = f"{name} keyframe {kf.index + 1} arm {arm}"
            assert T[2, 3] >= 0.01, f"{where}: TCP {T[2, 3]:.3f} m above the table"
            fingertips = T[:3, 3] + tip * T[:3, 2]
            assert fingertips[2] >= 0.0, f"{where}: fingertips {fingertips[2]:.3f} m, below the table top"


@pytest.mark.parametrize("name", TASK_NAMES)
def test_teaching_keyposes_are_reachable_in_sequence(world_keyframes, name):
    """Each arm reaches every keypose of the teaching, each solve seeded from the previous one."""
    keyframes, solvers, _ = world_keyframes[name]
    q = {arm: solver.home for arm, solver in solvers.items()}
    for kf in keyframes:
        for arm, target in kf.targets.items():
            result = solvers[arm].solve(target.pose, q[arm])
            assert result.success, f"{name} keyframe {kf.index + 1} arm {arm}: {result.describe()}"
            q[arm] = result.q


# --------------------------------------------------------------------------- the bad-spec corpus

# file: ([(line, field path, message), ...], fix) -- fix is (text in the bad file, the valid text it
# replaces), applied once to prove the file differs from a valid task by exactly that mistake.
# "{dir}" stands for the corpus folder, "{repo}" for the repository root.
CORPUS = {
    "unknown_kind.yaml": (
        [(13, "objects[0].kind", "Input should be 'basket', 'box', 'capped_bottle', 'cup', 'cylinder', 'drawer', "
                                 "'flap_box', 'lidded_box', 'mug', 'pen' or 'water_bottle'")],
        ("kind: cupboard", "kind: drawer")),
    "substep_unknown_object.yaml": (
        [(64, "substeps[1].object", "unknown object 'cabinet'; expected one of ['drawer', 'item']")],
        ("object: cabinet", "object: drawer")),
    "bad_arm.yaml": (
        [(59, "substeps[1].arm", "Input should be 'L', 'R' or 'LR'")],
        ("arm: both", "arm: LR")),
    "negative_size.yaml": (
        [(23, "objects[1].instances[1].size_cm[1]", "Input should be greater than 0")],
        ("size_cm: [8.5, -6, 3.5]", "size_cm: [8.5, 6, 3.5]")),
    "held_out_missing.yaml": (
        [(18, "objects[0].held_out[0]", "held-out instance 'oak_drawer' does not exist; expected one of "
                                        "['gray_wooden_drawer', 'white_plastic_drawer', 'bamboo_drawer']")],
        ("held_out: [oak_drawer]", "held_out: [bamboo_drawer]")),
    "grid_outside_area.yaml": (
        [(40, "placement.objects.lidded_box.grid[8].xy", "grid position [0.03, 0.03] lies outside the valid area "
                                                         "x=[-0.11, -0.01], y=[-0.05, 0.05]")],
        ("- {xy: [0.03, 0.03]}", "- {xy: [-0.03, 0.03]}")),
    "unknown_field.yaml": (
        [(31, "objects[1].held_outt", "unknown field 'held_outt' (not part of the DSL); did you mean 'held_out'? "
                                      "expected one of ['name', 'kind', 'instances', 'held_out', 'teaching_instance']")],
        ("held_outt:", "held_out:")),
    "size_arity.yaml": (
        [(16, "objects[0].instances[1].size_cm", "kind 'drawer' takes 3 sizes (length x width x height, cm), got 2")],
        ("size_cm: [24, 19]", "size_cm: [24, 19, 10]")),
    "keyframe_count.yaml": (
        [(105, "keyframes.count", "expected count 11 but the teaching has 10 keyframes")],
        ("keyframes: {count: 11}", "keyframes: {count: 10}")),
    "async_both_hands.yaml": (
        [(122, "teaching.keyframes[1]", "asynchronous task: keyframe 2 moves both hands; one arm holds while the "
                                        "other moves")],
        ("grip: closed},\n       L: {ref: item, pos: [0, 0, 0.12], approach: [0, 0, -1], jaw: [0, -1, 0], grip: open}}",
         "grip: closed}}")),
    "sync_one_hand.yaml": (
        [(105, "teaching.keyframes[3]", "synchronous task: every keyframe moves both hands, keyframe 4 moves L")],
        ("pos: [0, 0.085, 0.019], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}\n",
         "pos: [0, 0.085, 0.019], approach: [0, 0, -1], jaw: [0, -1, 0], grip: closed}\n"
         "      R: {ref: lidded_box/lid, pos: [0, -0.085, 0.019], approach: [0, 0, -1], jaw: [0, 1, 0], grip: closed}\n")),
    "unknown_frame.yaml": (
        [(120, "teaching.keyframes[0].R.ref", "object 'drawer' of kind 'drawer' has no frame 'knob'; expected one of "
                                              f"{DRAWER_FRAMES}")],
        ("ref: drawer/knob", "ref: drawer/handle")),
    "unknown_joint.yaml": (
        [(69, "substeps[1].success.of[0].joint", "object 'drawer' of kind 'drawer' has no joint 'hinge'; expected one "
                                                 "of ['slide']")],
        ("joint: hinge", "joint: slide")),
    "keyframe_times.yaml": (
        [(124, "teaching.keyframes[2].t", "keyframe times must increase; 2.5 follows 3.0")],
        ("- {t: 2.5, L:", "- {t: 4.8, L:")),
    "bad_cron.yaml": (
        [(152, "schedule.cron", "cron hour value 25 outside 0-23")],
        ('cron: "0 25 * * 1"', 'cron: "0 2 * * 1"')),
    "missing_section.yaml": (
        [(3, "evaluation", "required field is missing")],
        ("\ntraining:\n", "\nevaluation:\n  trials_per_combination: 5\n\ntraining:\n")),
    "invalid_yaml.yaml": (
        [(41, "", "invalid YAML: expected ',' or ']', but got '}'")],
        ("x: [-0.11, -0.01, y:", "x: [-0.11, -0.01], y:")),
    "duplicate_key.yaml": (
        [(9, "", "invalid YAML: duplicate key 'synchronous' (first at line 8)")],
        ("synchronous: true\nsynchronous: false\n", "synchronous: true\n")),
    "jaw_parallel.yaml": (
        [(128, "teaching.keyframes[4].L.jaw", "jaw must not be parallel to approach (it sets the fingers' opening axis)")],
        ("approach: [0, 0, -1], jaw: [0, 0, 1], grip: open", "approach: [0, 0, -1], jaw: [0, -1, 0], grip: open")),
    "missing_workcell.yaml": (
        [(7, "workcell", "workcell file not found: {repo}/task_specs/no_such_workcell.yaml")],
        ("no_such_workcell.yaml", "workcell.yaml")),
    "demonstration_missing.yaml": (
        [(85, "demonstration.left_video", "file not found: {dir}/recordings/uncover_lid_left.mp4"),
         (86, "demonstration.right_video", "file not found: {dir}/recordings/uncover_lid_right.mp4"),
         (87, "demonstration.calibration", "file not found: {dir}/recordings/uncover_lid_calibration.json")],
        ("\ndemonstration:\n  left_video: recordings/uncover_lid_left.mp4\n  right_video: recordings/uncover_lid_right.mp4\n"
         "  calibration: recordings/uncover_lid_calibration.json\n", "")),
    "substep_order.yaml": (
        [(83, "substeps[3].end_keyframe", "substeps must end at increasing keyframes; 7 is not after the previous "
                                          "substep's end keyframe 7")],
        ("    object: item\n    end_keyframe: 7\n    success:\n      type: all\n      of:\n        - {type: in_region",
         "    object: item\n    end_keyframe: 8\n    success:\n      type: all\n      of:\n        - {type: in_region")),
    "substep_arm_mismatch.yaml": (
        [(58, "substeps[0].arm", "substep arm R does not move at its end keyframe 3 (moves L)")],
        ("- name: stabilise_drawer\n    arm: R", "- name: stabilise_drawer\n    arm: L")),
    "predicate_type.yaml": (
        [(65, "substeps[1].success.of[0].type", "unknown type 'raised'; expected one of ['joint', 'in_region', "
                                                "'lifted', 'near', 'particles_in', 'grasped', 'contact', 'still', "
                                                "'orientation', 'all', 'not']")],
        ("type: raised", "type: lifted")),
    "predicate_frame.yaml": (
        [(87, "substeps[3].success.of[0].ref", "object 'drawer' of kind 'drawer' has no frame 'tray'; expected one of "
                                               f"{DRAWER_FRAMES}")],
        ("ref: drawer/tray", "ref: drawer/inner")),
    "color_range.yaml": (
        [(16, "objects[0].instances[1].color", "color components must lie in [0, 1], got [0.8, 0.25, 1.25]")],
        ("color: [0.8, 0.25, 1.25]", "color: [0.8, 0.25, 0.25]")),
    "teaching_instance_held_out.yaml": (
        [(19, "objects[0].teaching_instance", "instance 'bamboo_drawer' is both the teaching instance and held out; "
                                              "the one teaching must use a training instance")],
        ("    teaching_instance: bamboo_drawer\n", "")),
    "augmentation_leaves_area.yaml": (
        [(37, "placement.objects.lidded_box.grid[5].xy", "grid position [-0.02, 0.0] shifted by the augmentation "
                                                         "translation reaches x=[-0.04, 0.0], y=[-0.02, 0.02], outside "
                                                         "the valid area x=[-0.11, -0.01], y=[-0.05, 0.05]")],
        ("- {xy: [-0.02, 0.0]}", "- {xy: [-0.03, 0.0]}")),
    "particles_wrong_object.yaml": (
        [(88, "substeps[3].success.object", "object 'mug' of kind 'mug' holds no particles")],
        ("type: particles_in, object: mug, container: mug",
         "type: particles_in, object: water_bottle, container: mug")),
    "missing_profile.yaml": (
        [(148, "training.profiles", "profiles must define ['paper'] (quick and paper are required)")],
        ("            eval_trials_per_combination: 1}\n",
         "            eval_trials_per_combination: 1}\n    paper: {epochs: 1000, batch_size: 64}\n")),
    "area_off_table.yaml": (
        [(48, "placement.objects.mug.valid_area", "valid area x=[0.04, 0.5], y=[-0.16, -0.08] leaves the table top "
                                                  "x=[-0.45, 0.45], y=[-0.65, 0.65] of workcell "
                                                  "'yoto_bimanual_workcell'")],
        ("x: [0.04, 0.5]", "x: [0.04, 0.16]")),
    "wrong_type.yaml": (
        [(18, "objects[0].instances[2].mass_kg", "Input should be a valid number, unable to parse string as a number")],
        ("mass_kg: light", "mass_kg: 0.28")),
    "placement_unknown_object.yaml": (
        [(29, "placement.objects.lid_box", "placement for unknown object 'lid_box'; expected one of ['lidded_box']"),
         (28, "placement.objects", "object 'lidded_box' has no placement")],
        ("    lid_box:\n", "    lidded_box:\n")),
    "zero_approach.yaml": (
        [(95, "teaching.keyframes[0].R.approach", "approach must be a non-zero vector")],
        ("approach: [0, 0, 0]", "approach: [0, 0, -1]")),
    "not_a_mapping.yaml": (
        [(1, "", "expected a mapping at the top level, got list")],
        None),  # fixed by taking the list's one entry, see below
}


def test_corpus_is_complete():
    assert sorted(p.name for p in BAD.glob("*.yaml")) == sorted(CORPUS)
    assert len(CORPUS) >= 20


@pytest.mark.parametrize("file", sorted(CORPUS))
def test_bad_spec_fails_with_exact_messages(file):
    path = BAD / file
    with pytest.raises(SpecError) as err:
        load_task(path)
    expected = [f"{path}:{line}: {field}: {message}" if field else f"{path}:{line}: {message}"
                for line, field, message in CORPUS[file][0]]
    expected = [e.replace("{dir}", str(BAD)).replace("{repo}", str(REPO)) for e in expected]
    assert [str(issue) for issue in err.value.issues] == expected
    assert str(err.value) == "\n".join(expected)


@pytest.mark.parametrize("file", sorted(CORPUS))
def test_bad_spec_has_exactly_one_mistake(file, tmp_path):
    """Undoing the mistake gives a file that loads: the corpus entry tests what it says it tests."""
    text = (BAD / file).read_text()
    fix = CORPUS[file][1]
    if fix is None:
        fixed = yaml.safe_dump(yaml.safe_load(text)[0], sort_keys=False)
    else:
        bad, good = fix
        assert text.count(bad) == 1, f"{file}: the fix's text occurs {text.count(bad)} times"
        fixed = text.replace(bad, good)
    folder = tmp_path / "tests" / "bad_specs"
    folder.mkdir(parents=True)
    (tmp_path / "task_specs").mkdir()
    shutil.copy(TASKS / "workcell.yaml", tmp_path / "task_specs" / "workcell.yaml")
    (folder / file).write_text(fixed)
    load_task(folder / file)


# --------------------------------------------------------------------------- loader details

def _write(tmp_path: Path, text: str, name: str = "task.yaml") -> Path:
    shutil.copy(TASKS / "workcell.yaml", tmp_path / "workcell.yaml")
    path = tmp_path / name
    path.write_text(text)
    return path


def test_missing_file_is_a_spec_error(tmp_path):
    with pytest.raises(SpecError) as err:
        load_task(tmp_path / "nope.yaml")
    assert str(err.value) == f"{tmp_path / 'nope.yaml'}: cannot read file: No such file or directory"


def test_every_issue_of_a_file_is_reported_at_once(tmp_path):
    text = (TASKS / "uncover_lid.yaml").read_text()
    text = text.replace("kind: lidded_box", "kind: lidded").replace('cron: "0 2 * * 4"', 'cron: "0 2 * *"')
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, text))
    # the kind is a field error (the model cannot be built), so semantic rules wait for it
    assert [i.path for i in err.value.issues] == ["objects[0].kind"]
    text = (TASKS / "uncover_lid.yaml").read_text().replace('cron: "0 2 * * 4"', 'cron: "0 2 * *"').replace(
        "keyframes: {count: 12}", "keyframes: {count: 13}")
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, text))
    assert [(i.path, i.message) for i in err.value.issues] == [
        ("keyframes.count", "expected count 13 but the teaching has 12 keyframes"),
        ("schedule.cron", "expected 5 cron fields (minute hour day month weekday), got 4")]


def test_predicates_take_frames_except_joint_and_particles(tmp_path):
    text = (TASKS / "uncover_lid.yaml").read_text()
    ok = text.replace("{type: lifted, object: lidded_box/lid, min_height_m: 0.08}",
                      "{type: lifted, object: lidded_box/lid, min_height_m: 0.07}")
    assert load_task(_write(tmp_path, ok)).spec.substeps[1].success.of[0].object == "lidded_box/lid"
    bad = text.replace("{type: lifted, object: lidded_box/lid, min_height_m: 0.08}",
                       "{type: lifted, object: lidded_box/handle, min_height_m: 0.08}")
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, bad))
    assert [(i.path, i.message) for i in err.value.issues] == [
        ("substeps[1].success.of[0].object",
         "object 'lidded_box' of kind 'lidded_box' has no frame 'handle'; expected one of "
         f"{list(KINDS['lidded_box'].frames)}")]
    joint = (TASKS / "open_box.yaml").read_text().replace(
        "{type: joint, object: flap_box, joint: flap_long_a, min: 150}\n        - {type: joint, object: flap_box, "
        "joint: flap_long_b, min: 150}\n  - name: close_to_short_flaps",
        "{type: joint, object: flap_box/flap_long_a, joint: flap_long_a, min: 150}\n        - {type: joint, "
        "object: flap_box, joint: flap_long_b, min: 150}\n  - name: close_to_short_flaps")
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, joint))
    assert [(i.path, i.message) for i in err.value.issues] == [
        ("substeps[1].success.of[0].object", "unknown object 'flap_box/flap_long_a'; expected one of ['flap_box']")]


def test_error_lines_point_into_flow_and_block_style(tmp_path):
    text = (TASKS / "pull_drawer.yaml").read_text().replace("mass_kg: 0.15,", "mass_kg: -0.15,")
    with pytest.raises(SpecError) as err:
        load_task(_write(tmp_path, text))
    (issue,) = err.value.issues
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "mass_kg: -0.15" in ln)
    assert (issue.line, issue.path) == (line, "objects[1].instances[6].mass_kg")


def test_json_schema_is_a_valid_draft_2020_12_schema():
    jsonschema = pytest.importorskip("jsonschema")
    schema = task_json_schema()
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(schema)
    data = yaml.safe_load((TASKS / "pull_drawer.yaml").read_text())
    data["objects"][0]["kind"] = "cupboard"
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(data))
    assert errors and all(list(e.absolute_path)[:3] == ["objects", 0, "kind"] for e in errors)

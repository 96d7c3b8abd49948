"""Success predicates on constructed MuJoCo states: each type passes and fails where it should and
says what it measured; CALVIN-style substep scoring."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from pydantic import TypeAdapter

from yoto_pipeline.spec import load_task
from yoto_pipeline.spec.models import Predicate
from yoto_pipeline.world import state
from yoto_pipeline.world.objects.base import ObjectXml
from yoto_pipeline.world.predicates import (PredicateResult, StateError, SubstepTracker, score_substeps,
                                            substep_mask)
from yoto_pipeline.world.scene import build_scene

FIXTURE = Path(__file__).parent / "fixtures" / "objects_articulated.yaml"
PRED = TypeAdapter(Predicate)


def P(**kw):
    return PRED.validate_python(kw)


@pytest.fixture(scope="module")
def task():
    return load_task(FIXTURE)


@pytest.fixture(scope="module")
def scene(task):
    return build_scene(task)


def _qadr(m, joint):
    return m.jnt_qposadr[m.joint(joint).id]


def set_free(m, d, obj, pos=None, quat=None, joint=None):
    adr = _qadr(m, joint or f"{obj}/free")
    if pos is not None:
        d.qpos[adr:adr + 3] = pos
    if quat is not None:
        d.qpos[adr + 3:adr + 7] = quat
    mujoco.mj_forward(m, d)


def fresh(scene):
    d = scene.make_data()
    return d, SubstepTracker(scene, d)


def test_joint_predicate_relative_and_absolute(scene):
    m = scene.model
    d = scene.make_data()
    d.qpos[_qadr(m, "drawer/slide")] = 0.05
    mujoco.mj_forward(m, d)
    tracker = SubstepTracker(scene, d)
    d.qpos[_qadr(m, "drawer/slide")] = 0.192 - 0.05
    mujoco.mj_forward(m, d)
    rel = tracker.evaluate(P(type="joint", object="drawer", joint="slide", min=0.1), d)
    assert not rel.passed and "drawer/slide moved 0.092 m" in rel.detail and ">= 0.1 m" in rel.detail
    ok = tracker.evaluate(P(type="joint", object="drawer", joint="slide", min=0.05, max=0.1), d)
    assert ok.passed and "in [0.05, 0.1] m" in ok.detail
    absolute = tracker.evaluate(P(type="joint", object="drawer", joint="slide", min=0.1, relative=False), d)
    assert absolute.passed and "is at 0.142 m" in absolute.detail
    closed = tracker.evaluate(P(type="joint", object="drawer", joint="slide", max=0.01, relative=False), d)
    assert not closed.passed


def test_in_region_follows_the_moving_reference_frame(scene):
    m = scene.model
    d, tracker = fresh(scene)
    d.qpos[_qadr(m, "drawer/slide")] = 0.14
    mujoco.mj_forward(m, d)
    inner = state.frame_pose(m, d, "drawer/inner")
    region = dict(type="in_region", object="item", ref="drawer/inner", min=(-0.12, -0.1, -0.01), max=(0.14, 0.1, 0.03))
    set_free(m, d, "item", pos=inner[:3, 3] + inner[:3, 0] * 0.1)
    inside = tracker.evaluate(P(**region), d)
    assert inside.passed and "inside" in inside.detail
    set_free(m, d, "item", pos=inner[:3, 3] + inner[:3, 0] * 0.1 + [0, 0, 0.05])
    above = tracker.evaluate(P(**region), d)
    assert not above.passed and "z=0.050 not in [-0.01, 0.03]" in above.detail
    world = tracker.evaluate(P(type="in_region", object="item", min=(0.2, 0.0, -0.01), max=(0.4, 0.2, 0.01)), scene.make_data())
    assert world.passed


def test_lifted_measures_the_named_frame(scene):
    m = scene.model
    d, tracker = fresh(scene)
    lid0 = state.frame_position(m, d, "lid_box/lid")
    set_free(m, d, "lid_box", pos=lid0 + [0, 0, 0.06], joint="lid_box/lid_free")
    lid = tracker.evaluate(P(type="lifted", object="lid_box/lid", min_height_m=0.05), d)
    assert lid.passed and "lid_box/lid rose 0.060 m" in lid.detail
    assert not tracker.evaluate(P(type="lifted", object="lid_box", min_height_m=0.05), d).passed
    set_free(m, d, "lid_box", pos=lid0 + [0, 0, 0.03], joint="lid_box/lid_free")
    assert not tracker.evaluate(P(type="lifted", object="lid_box/lid", min_height_m=0.05), d).passed


def test_near_in_space_and_in_the_plane(scene):
    m = scene.model
    d, tracker = fresh(scene)
    mouth = state.frame_position(m, d, "cup/mouth")
    set_free(m, d, "item", pos=mouth + [0.03, 0.0, 0.1])
    near = dict(type="near", object="item", to="cup/mouth", max_distance_m=0.05)
    far = tracker.evaluate(P(**near), d)
    assert not far.passed and "0.104 m from cup/mouth (xyz)" in far.detail
    assert tracker.evaluate(P(**near, axes="xy"), d).passed


def test_particles_in_counts_the_fraction_inside_the_container(scene):
    m0 = scene.model
    d0 = scene.make_data()
    mug = state.frame_position(m0, d0, "mug")
    bodies, names = [], []
    for k in range(10):
        p = mug + [0.0, 0.0, 0.012 + 0.011 * k] if k < 6 else mug + [0.1, 0.2 + 0.02 * k, 0.005]
        names.append(f"water/p{k}")
        bodies.append(f'<body name="{names[-1]}" pos="{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"><freejoint/>'
                      f'<geom type="sphere" size="0.005" mass="0.0005" condim="1"/></body>')
    xml = scene.xml.replace("</worldbody>", "".join(bodies) + "</worldbody>", 1)
    objects = dict(scene.objects, water=ObjectXml("", particle_bodies=names))
    sc = dataclasses.replace(scene, xml=xml, model=mujoco.MjModel.from_xml_string(xml), objects=objects)
    d, tracker = fresh(sc)
    ok = tracker.evaluate(P(type="particles_in", object="water", container="mug", min_fraction=0.6), d)
    assert ok.passed and "6/10 particles of water in mug (0.60)" in ok.detail
    assert not tracker.evaluate(P(type="particles_in", object="water", container="mug", min_fraction=0.7), d).passed
    assert not tracker.evaluate(P(type="particles_in", object="water", container="cup", min_fraction=0.1), d).passed
    # above the rim is not inside
    spec = state.container_of(sc, "mug")
    rim = mug + [0, 0, 0.101]
    assert not state.points_in_container(sc.model, d, spec, rim)[0]
    with pytest.raises(StateError, match="not a container"):
        tracker.evaluate(P(type="particles_in", object="water", container="pen", min_fraction=0.5), d)
    with pytest.raises(StateError, match="no particle bodies"):
        tracker.evaluate(P(type="particles_in", object="item", container="mug", min_fraction=0.5), d)


def test_basket_interior_runs_from_its_floor_towards_the_mouth(scene):
    m = scene.model
    d = scene.make_data()
    spec = state.container_of(scene, "basket")
    c = state.frame_position(m, d, "basket")
    inside_upside_down = c + [0, 0, 0.05]
    assert state.points_in_container(m, d, spec, inside_upside_down)[0]
    assert not state.points_in_container(m, d, spec, c + [0, 0, 0.12])[0]


def _hold_item_in(scene, d, arm, q, shift=0.0):
    """Fingers of `arm` at q (pad inner faces at +-q along the TCP's y), the 4 cm wide item centred
    between them (moved by `shift` along the jaw axis)."""
    m = scene.model
    for side in ("left", "right"):
        d.qpos[_qadr(m, f"{arm}/finger_{side}")] = q
    mujoco.mj_forward(m, d)
    tcp = state.frame_pose(m, d, f"{arm}/tcp")
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, tcp[:3, :3].flatten())  # the item's width (its y) along the jaws
    set_free(m, d, "item", pos=tcp[:3, 3] + tcp[:3, 1] * shift - tcp[:3, 2] * 0.02, quat=quat)


def test_grasped_needs_both_pads_and_contact_any_gripper_part(scene):
    d, tracker = fresh(scene)
    grasped = P(type="grasped", object="item", arm="L")
    contact = P(type="contact", object="item", arm="L")
    _hold_item_in(scene, d, "L", 0.0195)
    both = tracker.evaluate(grasped, d)
    assert both.passed and "pad_left, pad_right touching item" in both.detail
    assert tracker.evaluate(contact, d).passed
    assert not tracker.evaluate(P(type="grasped", object="item", arm="R"), d).passed
    assert not tracker.evaluate(P(type="contact", object="item", arm="R"), d).passed
    _hold_item_in(scene, d, "L", 0.0205, shift=0.0015)
    one = tracker.evaluate(grasped, d)
    assert not one.passed and "needs both pads" in one.detail
    assert tracker.evaluate(contact, d).passed
    _hold_item_in(scene, d, "L", 0.03)
    assert not tracker.evaluate(grasped, d).passed
    none = tracker.evaluate(contact, d)
    assert not none.passed and "nothing of the gripper" in none.detail
    with pytest.raises(StateError, match="unknown arm"):
        state.pad_contacts(scene, d, "X", "item")


def test_still_compares_with_the_initial_pose(scene):
    m = scene.model
    d, tracker = fresh(scene)
    x0 = state.object_position(m, d, "drawer")
    still = P(type="still", object="drawer", max_translation_m=0.02, max_rotation_deg=10)
    assert tracker.evaluate(still, d).passed
    set_free(m, d, "drawer", pos=x0 + [0.01, 0, 0])
    assert tracker.evaluate(still, d).passed
    set_free(m, d, "drawer", pos=x0 + [0.03, 0, 0])
    moved = tracker.evaluate(still, d)
    assert not moved.passed and "moved 0.030 m" in moved.detail
    a = np.radians(15) / 2
    set_free(m, d, "drawer", pos=x0, quat=(np.cos(a), 0, 0, np.sin(a)))
    turned = tracker.evaluate(still, d)
    assert not turned.passed and "turned 15.0 deg" in turned.detail


def test_orientation_of_an_object_axis(scene):
    m = scene.model
    d, tracker = fresh(scene)
    flipped = P(type="orientation", object="basket", axis=(0, 0, -1), target=(0, 0, 1), tolerance_deg=20)
    rim_up = P(type="orientation", object="basket/rim", tolerance_deg=20)
    assert not tracker.evaluate(flipped, d).passed and not tracker.evaluate(rim_up, d).passed
    x0 = state.object_position(m, d, "basket")
    a = np.radians(170) / 2  # flipped about the world x axis, 10 degrees short
    set_free(m, d, "basket", pos=x0 + [0, 0, 0.1], quat=(np.cos(a), np.sin(a), 0, 0))
    r = tracker.evaluate(flipped, d)
    assert r.passed and "10.0 deg from" in r.detail
    assert tracker.evaluate(rim_up, d).passed
    assert not tracker.evaluate(P(type="orientation", object="basket/rim", tolerance_deg=5), d).passed


def test_all_and_not_combine(scene):
    m = scene.model
    d, tracker = fresh(scene)
    d.qpos[_qadr(m, "drawer/slide")] = 0.12
    mujoco.mj_forward(m, d)
    opened = dict(type="joint", object="drawer", joint="slide", min=0.1)
    lifted = dict(type="lifted", object="item", min_height_m=0.05)
    both = tracker.evaluate(P(type="all", of=[opened, lifted]), d)
    assert not both.passed and both.detail.startswith("all(ok: drawer/slide") and "FAIL: item rose" in both.detail
    assert tracker.evaluate(P(type="all", of=[opened, dict(type="not", of=lifted)]), d).passed
    neg = tracker.evaluate(P(type="not", of=opened), d)
    assert not neg.passed and neg.detail.startswith("not(")


def test_substeps_of_the_task_evaluate_by_name(task, scene):
    m = scene.model
    d, tracker = fresh(scene)
    first = task.spec.substeps[0]
    before = tracker.evaluate(first, d)
    assert isinstance(before, PredicateResult) and not before
    assert before.detail.startswith("substep 'pull_drawer': all(")
    d.qpos[_qadr(m, "drawer/slide")] = 0.12
    mujoco.mj_forward(m, d)
    assert tracker.evaluate(first, d).passed
    results = tracker.evaluate_all(task.spec.substeps, d)
    assert [r.passed for r in results] == [True, False, False, False]
    # lid lifted off: substep 2 (not near) passes; substep 3 still fails, so the score stops at 2
    set_free(m, d, "lid_box", pos=state.frame_position(m, d, "lid_box/lid") + [0, 0.0, 0.2], joint="lid_box/lid_free")
    passed = [r.passed for r in tracker.evaluate_all(task.spec.substeps, d)]
    assert passed[:2] == [True, True] and score_substeps(passed) == (2, 2.0)


def test_score_substeps_counts_only_the_leading_run():
    assert score_substeps([True, True, False, True]) == (2, 2.0)
    assert score_substeps([False, True, True]) == (0, 0.0)
    assert score_substeps([True] * 6).passed_count == 6
    assert score_substeps([]) == (0, 0.0)
    assert substep_mask([True, False, True]) == [True, False, False]


def test_unknown_names_raise_state_errors(scene):
    d, tracker = fresh(scene)
    with pytest.raises(StateError, match="no joint 'drawer/hinge'"):
        tracker.evaluate(P(type="joint", object="drawer", joint="hinge", min=1.0), d)
    with pytest.raises(StateError, match="no frame 'drawer/knob'"):
        state.frame_pose(scene.model, d, "drawer/knob")
    with pytest.raises(StateError, match="no object 'ghost'"):
        state.object_position(scene.model, d, "ghost")

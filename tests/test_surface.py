"""Instance.surface: a printed object's faces carry a fine random print that stereo can match.

uncover_lid's red cookie box is the case that asked for it: evenly lit, its flat red top clips to
one value, and the binocular camera saw only the box's near end (BiDP then anchored its keyposes
at a box middle that jumped with what stereo happened to see).
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from yoto_pipeline.proliferate.rollout import observe_initial  # noqa: E402
from yoto_pipeline.spec import SpecError, load_task  # noqa: E402
from yoto_pipeline.spec.models import Pose2D  # noqa: E402
from yoto_pipeline.world.objects.base import ObjectXml  # noqa: E402
from yoto_pipeline.world.objects.surface import apply_surface, material_name  # noqa: E402
from yoto_pipeline.world.scene import build_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UNCOVER = ROOT / "task_specs" / "uncover_lid.yaml"


def _task_with_surface(tmp_path: Path, surface: str | None, source: Path = UNCOVER):
    data = yaml.safe_load(source.read_text())
    for inst in data["objects"][0]["instances"]:
        inst.pop("surface", None)
        if surface is not None:
            inst["surface"] = surface
    tmp_path.mkdir(parents=True, exist_ok=True)
    (tmp_path / "workcell.yaml").write_text((ROOT / "task_specs" / "workcell.yaml").read_text())
    path = tmp_path / source.name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_task(path)


def test_a_printed_instance_gives_every_solid_geom_the_print_and_leaves_loose_contents_plain():
    xml = ObjectXml(body='<body name="b"><geom name="b/wall" class="object" rgba="1 0 0 1"/>'
                         '<geom name="b/glass" class="object" material="glass"/>'
                         '<geom name="b/water" type="sphere" rgba="0 0 1 1"/></body>')
    printed = apply_surface("b", "printed", xml)
    assert f'<geom material="{material_name("b")}" name="b/wall"' in printed.body
    assert 'material="glass"' in printed.body and printed.body.count("material=") == 2
    assert '<geom name="b/water" type="sphere"' in printed.body
    assert material_name("b") in printed.assets
    assert apply_surface("b", "plain", xml) is xml
    with pytest.raises(ValueError, match="no geom of class 'object'"):
        apply_surface("b", "printed", ObjectXml(body='<body name="b"><geom name="b/x"/></body>'))


def test_the_scene_compiles_the_print_onto_the_box_and_its_lid():
    task = load_task(UNCOVER)
    scene = build_scene(task, {"lidded_box": "cookie_box"})
    m = scene.model
    mat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, material_name("lidded_box"))
    assert mat >= 0 and m.mat_texid[mat].max() >= 0
    bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) for g in range(m.ngeom)
              if m.geom_matid[g] == mat}
    assert {"lidded_box", "lidded_box/lid"} <= bodies


def test_a_plain_instance_has_no_print(tmp_path):
    task = _task_with_surface(tmp_path, "plain")
    plain = build_scene(task, {"lidded_box": "cookie_box"}).model
    assert mujoco.mj_name2id(plain, mujoco.mjtObj.mjOBJ_MATERIAL, material_name("lidded_box")) == -1


def test_the_default_surface_leaves_a_task_hash_unchanged_and_printed_changes_it(tmp_path):
    none = _task_with_surface(tmp_path / "a", None)
    plain = _task_with_surface(tmp_path / "b", "plain")
    printed = _task_with_surface(tmp_path / "c", "printed")
    assert none.spec_hash == plain.spec_hash != printed.spec_hash
    assert none.section_hash("objects") == plain.section_hash("objects") != printed.section_hash("objects")


def test_an_unknown_surface_is_refused_with_its_place(tmp_path):
    with pytest.raises(SpecError, match=r"instances.*surface"):
        _task_with_surface(tmp_path, "glossy")


def test_stereo_sees_the_top_of_a_printed_red_box_that_it_misses_plain(tmp_path):
    """The cookie box at one of the evaluation's placements: plain, the observed cloud covers only
    the box's near end; printed, its whole top."""
    pose = {"lidded_box": Pose2D(xy=(-0.054269, -0.045491), yaw_deg=-1.5451)}
    spans = {}
    for surface in ("plain", "printed"):
        task = _task_with_surface(tmp_path / surface, surface)
        scene = build_scene(task, {"lidded_box": "cookie_box"}, pose)
        data = scene.make_data()
        points = observe_initial(task, scene, data, {"lidded_box": "cookie_box"}, pose)[0]
        body = data.body("lidded_box")
        local = (points - body.xpos) @ body.xmat.reshape(3, 3)
        top = local[local[:, 2] > local[:, 2].max() - 0.012]
        spans[surface] = float(np.ptp(top[:, 0])) if len(top) else 0.0
    length = 0.22
    assert spans["plain"] < 0.3 * length, spans
    assert spans["printed"] > 0.85 * length, spans

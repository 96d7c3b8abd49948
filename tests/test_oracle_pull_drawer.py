"""Oracle check of pull_drawer: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every (cabinet, object) pair -- the left hand presses the
cabinet top, the right hand pinches the bar handle (jaws opening vertically) and pulls the drawer
out 13 cm, the left hand picks the boxed object, carries it high over the cabinet's corner, drops
it into the open part of the tray and presses the cabinet again while the right hand pushes the
drawer shut (friction grasps only).

Beyond the substeps' end checks: the cabinet must stay put all along (not only at the substeps'
ends), the object must never touch the cabinet's shell (a low carry drags it over the top and the
cabinet with it), and without the stabilising press the pull must drag the cabinet instead of
opening the drawer (the drawer kind's slide friction exceeds the cabinet's hold on the table).
About 1.5-4 s of wall time per pair on one core.
"""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from yoto_pipeline.motion.executor import BimanualExecutor
from yoto_pipeline.motion.keyposes import ArmTarget, BimanualKeyframe, teaching_keyframes
from yoto_pipeline.oracle import instance_combinations, run_oracle, teaching_instances
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.predicates import SubstepTracker
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "pull_drawer.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
SHELL = ("foot", "top", "side_py", "side_ny", "back")  # the cabinet's geoms (drawer.py), not the tray
MAX_CABINET_SHIFT_M = 0.005  # the cabinet's largest displacement over the run; measured 1.4-1.8 mm


def _run(task, combo: dict[str, str]):
    """The oracle run, plus the cabinet's largest displacement over the run and every contact of
    the object with the cabinet's shell."""
    scene = build_scene(task, combo)
    m = scene.model
    cabinet = m.body("drawer").id
    item = m.geom("item/geom").id
    shell = {m.geom(f"drawer/{g}").id for g in SHELL}
    d0 = scene.make_data()
    cab0 = d0.xpos[cabinet].copy()
    rec: dict = {"cabinet_shift_m": 0.0, "shell_contacts": []}

    def on_frame(step, d):
        rec["cabinet_shift_m"] = max(rec["cabinet_shift_m"], float(np.linalg.norm(d.xpos[cabinet] - cab0)))
        for c in d.contact[:d.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if item in pair and pair & shell:
                other = (pair - {item}).pop()
                rec["shell_contacts"].append(f"t={d.time:.2f} s with {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, other)}")

    result = run_oracle(task, combo, scene=scene, on_frame=on_frame, frame_every=10)
    return result, rec


def _describe(result, rec=None) -> str:
    lines = result.report()
    if rec is not None:
        lines.append(f"  cabinet shift {rec['cabinet_shift_m'] * 1000:.1f} mm; object-shell contacts: "
                     f"{rec['shell_contacts'][:3] or 'none'}")
    return "\n".join(lines)


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(TASK, combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert rec["cabinet_shift_m"] <= MAX_CABINET_SHIFT_M, (
        f"the cabinet moved {rec['cabinet_shift_m'] * 1000:.1f} mm during the run\n" + _describe(result, rec))
    assert not rec["shell_contacts"], "the object touched the cabinet's shell\n" + _describe(result, rec)


@pytest.mark.parametrize("drawer", [i.category for i in TASK.spec.objects[0].instances])
def test_pull_without_stabilising_drags_the_cabinet(drawer):
    """Keyframe 3's press lifted 5 cm (the left hand hovers above the cabinet): pulling the handle
    slides the whole cabinet across the table, the drawer hardly opens, and both the stabilise and
    the pull substeps fail."""
    scene = build_scene(TASK, {**teaching_instances(TASK.spec), "drawer": drawer})
    keyframes = teaching_keyframes(scene)
    press = keyframes[2].targets["L"]
    hover = press.pose.copy()
    hover[2, 3] += 0.05
    keyframes[2] = BimanualKeyframe(2, {"L": ArmTarget(hover, press.grip, press.object, press.ref)}, keyframes[2].t)
    data = scene.make_data()
    tracker = SubstepTracker(scene, data)
    execution = BimanualExecutor(scene).run(keyframes[:4], data)
    assert execution.completed, execution.summary()
    stabilise, pull = (tracker.evaluate(s, data) for s in TASK.spec.substeps[:2])
    assert not stabilise.passed, stabilise.detail
    assert not pull.passed, pull.detail
    slide = float(data.joint("drawer/slide").qpos[0])
    moved = float(np.linalg.norm(data.body("drawer").xpos - scene.make_data().body("drawer").xpos))
    assert slide < 0.05 and moved > 0.08, f"slide {slide:.3f} m, cabinet moved {moved:.3f} m; {pull.detail}"

"""Oracle check of uncover_lid: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every lidded box -- both hands come down beside the lid's long
skirts, squeeze them with their closed fingers (friction only), lift the lid 11 cm, carry it
26 cm along +x and set it down beside the box.

The paper's failure cases must show: the box body must stay on the table all along (not only at
the substeps' ends: lifted with the lid and dropped back it would pass the end checks), and an
uncoordinated lift (one hand rising while the other stays) must fail the lift substep. Besides,
the lid must not slip between the hands while it is up. About 1-2 s of wall time per box on one
core.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.oracle import instance_combinations, run_oracle
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "uncover_lid.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
OBJ = "lidded_box"
MAX_BOX_SHIFT_M = 0.003   # the box body's largest displacement over the run; measured 0.3 mm
MAX_LID_SLIP_M = 0.005    # the lid's shift between the hands while it is up; measured 0.7-0.8 mm


def _run(task, combo: dict[str, str]):
    """The oracle run, plus the box body's largest displacement over the whole run and the lid's
    largest shift relative to the midpoint of the two TCPs while it is more than 5 mm above its
    starting height (lifted, carried, until it is lowered beside the box)."""
    scene = build_scene(task, combo)
    m = scene.model
    box, lid = m.body(OBJ).id, m.body(f"{OBJ}/lid").id
    tcp = [m.site(f"{a}/tcp").id for a in "LR"]
    d0 = scene.make_data()
    box0, lid_z0 = d0.xpos[box].copy(), float(d0.xpos[lid][2])
    rec: dict = {"box_shift_m": 0.0, "lid_slip_m": 0.0, "ref": None}

    def on_frame(step, d):
        rec["box_shift_m"] = max(rec["box_shift_m"], float(np.linalg.norm(d.xpos[box] - box0)))
        if d.xpos[lid][2] - lid_z0 < 0.005:
            return
        rel = d.xpos[lid] - 0.5 * (d.site_xpos[tcp[0]] + d.site_xpos[tcp[1]])
        if rec["ref"] is None:
            rec["ref"] = rel.copy()
        rec["lid_slip_m"] = max(rec["lid_slip_m"], float(np.linalg.norm(rel - rec["ref"])))

    result = run_oracle(task, combo, scene=scene, on_frame=on_frame, frame_every=20)
    return result, rec


def _describe(result, rec=None) -> str:
    lines = result.report()
    if rec is not None:
        lines.append(f"  box shift {rec['box_shift_m'] * 1000:.2f} mm, lid slip {rec['lid_slip_m'] * 1000:.2f} mm")
    return "\n".join(lines)


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(TASK, combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert rec["ref"] is not None, "the lid never came up\n" + _describe(result, rec)
    assert rec["box_shift_m"] <= MAX_BOX_SHIFT_M, (
        f"the box body moved {rec['box_shift_m'] * 1000:.1f} mm during the run\n" + _describe(result, rec))
    assert rec["lid_slip_m"] <= MAX_LID_SLIP_M, (
        f"the lid slipped {rec['lid_slip_m'] * 1000:.1f} mm between the hands\n" + _describe(result, rec))


def test_uncoordinated_lift_fails_the_lift_substep():
    """The paper's first failure: the right hand stays at its squeeze pose through keyframes 4-6
    while the left one lifts; the lid is not lifted by both hands, and the lift substep fails."""
    kfs = list(TASK.spec.teaching.keyframes)
    for i in (3, 4, 5):
        kfs[i] = kfs[i].model_copy(update={"R": kfs[2].R})
    teaching = TASK.spec.teaching.model_copy(update={"keyframes": kfs})
    task = dataclasses.replace(TASK, spec=TASK.spec.model_copy(update={"teaching": teaching}))
    result, _ = _run(task, COMBOS[0])
    outcome = {s.name: s for s in result.substeps}
    assert outcome["close_to_lid"].passed, _describe(result)
    assert not outcome["lift_lid"].passed and outcome["lift_lid"].evaluated, _describe(result)
    assert result.length == 1, _describe(result)

"""Oracle check of reorient_pen: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every pair of pens -- each hand picks its pen from above,
turns it upright on the way to the cup (the hand pointing horizontally), lowers it in and lets go;
the left pen stands on the cup's far half, the right one on its near half.

Beyond the substeps' end checks: the cup must stay put all along, and the first pen, once let go
in the cup, must stay where it stands while the right hand brings, lowers and releases the second
one (jaws that open toward it, or a lowering onto it, knock it over -- which the end checks' 40
deg tolerance could hide). About 2-3 s of wall time per pair on one core.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.oracle import instance_combinations, run_oracle
from yoto_pipeline.spec import load_task
from yoto_pipeline.world import state
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "reorient_pen.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
MAX_CUP_SHIFT_M = 0.003        # the cup's largest displacement over the run; measured 0.12 mm
MAX_PEN_DISTURBANCE_M = 0.004  # pen_l's shift after it settled in the cup; measured < 0.1 mm
MAX_PEN_TILT_DEG = 5.0         # pen_l's tilt from vertical after it settled in the cup; measured < 0.1 deg


def _run(task, combo: dict[str, str]):
    """The oracle run, plus the cup's largest displacement and what happened to pen_l after it
    settled in the cup: its largest shift from where it stood when the right hand first grasped
    pen_r, and its largest tilt from vertical from then on."""
    scene = build_scene(task, combo)
    m = scene.model
    cup, pen = m.body("cup").id, m.body("pen_l").id
    d0 = scene.make_data()
    cup0 = d0.xpos[cup].copy()
    rec: dict = {"cup_shift_m": 0.0, "pen_ref": None, "pen_shift_m": 0.0, "pen_tilt_deg": 0.0}

    def on_frame(step, d):
        rec["cup_shift_m"] = max(rec["cup_shift_m"], float(np.linalg.norm(d.xpos[cup] - cup0)))
        if rec["pen_ref"] is None:
            if state.pad_contacts(scene, d, "R", "pen_r") != set(state.PADS):
                return
            rec["pen_ref"] = d.xpos[pen].copy()
        rec["pen_shift_m"] = max(rec["pen_shift_m"], float(np.linalg.norm(d.xpos[pen] - rec["pen_ref"])))
        axis = d.xmat[pen].reshape(3, 3)[:, 0]  # the pen's length axis (body x)
        tilt = float(np.degrees(np.arccos(np.clip(axis[2], -1.0, 1.0))))
        rec["pen_tilt_deg"] = max(rec["pen_tilt_deg"], tilt)

    result = run_oracle(task, combo, scene=scene, on_frame=on_frame, frame_every=10)
    return result, rec


def _describe(result, rec=None) -> str:
    lines = result.report()
    if rec is not None:
        lines.append(f"  cup shift {rec['cup_shift_m'] * 1000:.2f} mm; pen_l after settling: shift "
                     f"{rec['pen_shift_m'] * 1000:.2f} mm, tilt up to {rec['pen_tilt_deg']:.1f} deg")
    return "\n".join(lines)


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(TASK, combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert rec["cup_shift_m"] <= MAX_CUP_SHIFT_M, (
        f"the cup moved {rec['cup_shift_m'] * 1000:.1f} mm during the run\n" + _describe(result, rec))
    assert rec["pen_ref"] is not None, "the right hand never grasped pen_r\n" + _describe(result, rec)
    assert rec["pen_shift_m"] <= MAX_PEN_DISTURBANCE_M and rec["pen_tilt_deg"] <= MAX_PEN_TILT_DEG, (
        "the first pen was disturbed while the second went in\n" + _describe(result, rec))

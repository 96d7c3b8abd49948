"""Oracle check of pour_water: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every (water bottle, mug) pair -- the right hand pinches the
mug's handle bar and lifts it, the left hand grasps the bottle 11 cm below its mouth and lifts it,
the mug is held beside the bottle, the bottle is rolled 110 deg so its 40 water particles pour
into the mug, and both are put down upright with the water still in the mug.

Besides the substeps: the water stays in the bottle until the bottle is tilted (no particle is
outside it while the bottle has never leaned more than 30 deg), and the mug stays upright in the
hand (a mug that swings in the pinch would spill). About 4-5 s of CPU per pair (23.7 s simulated
at ~3k steps/s; 5-10 s of wall time on the shared 2-core machine).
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

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "pour_water.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
BOTTLE, MUG = "water_bottle", "mug"
POUR_TILT_DEG = 30.0       # the bottle has started pouring once it leaned this far
MAX_MUG_TILT_DEG = 6.0     # measured 0.4-1.9 deg


def _tilt_deg(data, body_id: int) -> float:
    return float(np.degrees(np.arccos(np.clip(data.xmat[body_id][8], -1.0, 1.0))))


def _run(combo: dict[str, str]):
    """The oracle run, plus the particles seen outside the bottle before it first leaned
    POUR_TILT_DEG and the mug's largest tilt."""
    scene = build_scene(TASK, combo)
    m = scene.model
    bottle, mug = m.body(BOTTLE).id, m.body(MUG).id
    interior = state.container_of(scene, BOTTLE)
    rec = {"poured": False, "early_spill": 0, "mug_tilt_deg": 0.0, "bottle_tilt_deg": 0.0}

    def on_frame(step, d):
        tilt = _tilt_deg(d, bottle)
        rec["bottle_tilt_deg"] = max(rec["bottle_tilt_deg"], tilt)
        rec["mug_tilt_deg"] = max(rec["mug_tilt_deg"], _tilt_deg(d, mug))
        if tilt >= POUR_TILT_DEG:
            rec["poured"] = True
        if not rec["poured"]:
            pts = state.particle_positions(scene, d, BOTTLE)
            out = int((~state.points_in_container(m, d, interior, pts)).sum())
            rec["early_spill"] = max(rec["early_spill"], out)

    result = run_oracle(TASK, combo, scene=scene, on_frame=on_frame, frame_every=25)
    return result, rec


def _describe(result, rec) -> str:
    return "\n".join([*result.report(),
                      f"  bottle leaned up to {rec['bottle_tilt_deg']:.1f} deg; {rec['early_spill']} particle(s) "
                      f"out of it before it leaned {POUR_TILT_DEG:g} deg; mug tilted up to "
                      f"{rec['mug_tilt_deg']:.2f} deg"])


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert rec["poured"], "the bottle never leaned far enough to pour\n" + _describe(result, rec)
    assert rec["early_spill"] == 0, "water left the bottle before the pour\n" + _describe(result, rec)
    assert rec["mug_tilt_deg"] <= MAX_MUG_TILT_DEG, (
        f"the mug tilted {rec['mug_tilt_deg']:.2f} deg in the hand\n" + _describe(result, rec))

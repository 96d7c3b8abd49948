"""Oracle check of unscrew_bottle: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every bottle -- the left hand picks the bottle up and holds it
out, the right hand unscrews the cap in four 170-degree regrasp strokes until it comes free after
1.5 turns, carries it away and puts it down, and the left hand puts the bottle back.

Besides the substeps, the bottle must not spin in the left hand while the right hand twists the
cap (the left grip resists the thread's friction torque by friction alone), and the cap must come
free only during the fourth stroke (three strokes do not reach 1.5 turns).
About 2 s of wall time per bottle on one core.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yoto_pipeline.oracle import instance_combinations, run_oracle
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.predicates import SubstepTracker
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "unscrew_bottle.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
OBJ = "capped_bottle"
LAST_STROKE = 10             # 1-based keyframe of the fourth stroke
MAX_SPIN_IN_HAND_DEG = 3.0    # measured ~0.3-1.1 deg over the four strokes
MAX_SLIP_IN_HAND_M = 0.008    # measured 0.2-4.2 mm (a slow downward creep while twisting)


def _run(combo: dict[str, str]):
    """The oracle run, plus the bottle's largest turn and shift relative to the left TCP from the
    end of the bring substep until the cap comes free, and the time the cap came free."""
    scene = build_scene(TASK, combo)
    m = scene.model
    bottle, tcp = m.body(OBJ).id, m.site("L/tcp").id
    thread = m.equality(f"{OBJ}/thread").id
    rec: dict = {"spin_deg": 0.0, "slip_m": 0.0, "freed_at": None, "ref": None, "held_out": False}

    def tracker(scene_, data):
        t = SubstepTracker(scene_, data)
        evaluate = t.evaluate

        def evaluate_and_mark(item, d):
            if getattr(item, "name", None) == "bring_bottle_to_right_arm":
                rec["held_out"] = True
            return evaluate(item, d)
        t.evaluate = evaluate_and_mark
        return t

    def on_frame(step, d):
        if rec["freed_at"] is None and not d.eq_active[thread]:
            rec["freed_at"] = float(d.time)
        if not rec["held_out"] or rec["freed_at"] is not None:
            return
        R_tcp = d.site_xmat[tcp].reshape(3, 3)
        R_rel = R_tcp.T @ d.xmat[bottle].reshape(3, 3)
        p_rel = R_tcp.T @ (d.xpos[bottle] - d.site_xpos[tcp])
        if rec["ref"] is None:
            rec["ref"] = (R_rel.copy(), p_rel.copy())
        R0, p0 = rec["ref"]
        spin = float(np.linalg.norm(Rotation.from_matrix(R0.T @ R_rel).as_rotvec(degrees=True)))
        rec["spin_deg"] = max(rec["spin_deg"], spin)
        rec["slip_m"] = max(rec["slip_m"], float(np.linalg.norm(p_rel - p0)))

    result = run_oracle(TASK, combo, scene=scene, on_frame=on_frame, frame_every=20, tracker_factory=tracker)
    ends = [r.sim_time_s for r in result.execution.keyframes]
    return result, rec, ends


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec, ends = _run(combo)
    lines = result.report()
    assert result.success, "\n".join(lines)
    assert rec["freed_at"] is not None and rec["ref"] is not None, "the cap never came free\n" + "\n".join(lines)
    # keyframe k (1-based) runs from ends[k-2] to ends[k-1]: the cap frees in the last stroke
    assert ends[LAST_STROKE - 2] < rec["freed_at"] <= ends[LAST_STROKE - 1], (
        f"cap freed at t={rec['freed_at']:.2f} s, outside the fourth stroke "
        f"[{ends[LAST_STROKE - 2]:.2f}, {ends[LAST_STROKE - 1]:.2f}] s")
    assert rec["spin_deg"] <= MAX_SPIN_IN_HAND_DEG, (
        f"the bottle turned {rec['spin_deg']:.2f} deg in the left hand while the cap was unscrewed")
    assert rec["slip_m"] <= MAX_SLIP_IN_HAND_M, (
        f"the bottle slipped {rec['slip_m'] * 1000:.1f} mm in the left hand while the cap was unscrewed")

"""Oracle check of flip_basket: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every basket -- both hands squeeze the mouth-down basket's long
walls with their closed fingers (friction only: it is too wide for either gripper), lift it 11 cm,
roll it over 180 degrees between them and set it down mouth up.

Besides the substeps, the basket must turn with the hands, not in them: while it is up, its pose
relative to the left TCP stays put (it does not slip or swing between the fingertips). And a
basket that drops and lands mouth up by chance must not count as turned over. About 2 s of wall
time per basket on one core.
"""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yoto_pipeline.oracle import instance_combinations, run_oracle
from yoto_pipeline.spec import load_task
from yoto_pipeline.world.predicates import SubstepTracker
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "flip_basket.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
OBJ = "basket"
MAX_TURN_IN_HAND_DEG = 3.0   # measured 0.9-1.0 deg
MAX_SLIP_IN_HAND_M = 0.004   # measured 1.3-1.4 mm


def _run(combo: dict[str, str]):
    """The oracle run, plus the basket's largest turn and shift relative to the left TCP while its
    half-height frame is more than 5 mm above its starting height."""
    scene = build_scene(TASK, combo)
    m = scene.model
    basket, tcp, mid = m.body(OBJ).id, m.site("L/tcp").id, m.site(f"{OBJ}/wall_py").id
    z0 = float(scene.make_data().site_xpos[mid][2])
    rec: dict = {"turn_deg": 0.0, "slip_m": 0.0, "ref": None}

    def on_frame(step, d):
        if d.site_xpos[mid][2] - z0 < 0.005:
            return
        R_tcp = d.site_xmat[tcp].reshape(3, 3)
        R_rel = R_tcp.T @ d.xmat[basket].reshape(3, 3)
        p_rel = R_tcp.T @ (d.xpos[basket] - d.site_xpos[tcp])
        if rec["ref"] is None:
            rec["ref"] = (R_rel.copy(), p_rel.copy())
        R0, p0 = rec["ref"]
        turn = float(np.linalg.norm(Rotation.from_matrix(R0.T @ R_rel).as_rotvec(degrees=True)))
        rec["turn_deg"] = max(rec["turn_deg"], turn)
        rec["slip_m"] = max(rec["slip_m"], float(np.linalg.norm(p_rel - p0)))

    result = run_oracle(TASK, combo, scene=scene, on_frame=on_frame, frame_every=20)
    return result, rec


def _describe(result, rec) -> str:
    return "\n".join([*result.report(),
                      f"  in the hands: turned {rec['turn_deg']:.2f} deg, slipped {rec['slip_m'] * 1000:.2f} mm"])


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert rec["ref"] is not None, "the basket never came up\n" + _describe(result, rec)
    assert rec["turn_deg"] <= MAX_TURN_IN_HAND_DEG, (
        f"the basket turned {rec['turn_deg']:.2f} deg in the hands\n" + _describe(result, rec))
    assert rec["slip_m"] <= MAX_SLIP_IN_HAND_M, (
        f"the basket slipped {rec['slip_m'] * 1000:.1f} mm in the hands\n" + _describe(result, rec))


def test_a_basket_dropped_mouth_up_is_not_turned_over():
    """The turn substep needs the basket up in both hands: one lying mouth up on the table (as if
    it had dropped out of the hands and landed so) fails it, on the lift and on the contacts."""
    scene = build_scene(TASK, COMBOS[0])
    m = scene.model
    d = scene.make_data()
    tracker = SubstepTracker(scene, d)
    height = TASK.spec.objects[0].instances[0].size_cm[2] / 100.0
    adr = m.jnt_qposadr[m.joint(f"{OBJ}/free").id]
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, d.qpos[adr + 3:adr + 7].copy(), np.array([0.0, 1.0, 0.0, 0.0]))  # 180 deg about x
    d.qpos[adr + 2] = height  # the floor on the table, the mouth up
    d.qpos[adr + 3:adr + 7] = quat
    mujoco.mj_forward(m, d)
    turn = next(s for s in TASK.spec.substeps if s.name == "turn_basket_over")
    result = tracker.evaluate(turn, d)
    assert not result.passed, result.detail
    assert "ok: basket/rim axis" in result.detail  # the mouth does face up ...
    assert "FAIL: basket/wall_py rose 0.000 m" in result.detail, result.detail  # ... but it is down

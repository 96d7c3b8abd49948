"""Oracle check of open_box: the teaching keyposes, executed by the two arms at the nominal
placement, pass every substep for every delivery box -- both hands dip their closed fingertips into
the gap between the long flaps, press them lightly against the free edges and carry the edges along
their arcs over the hinges past the toggle point (friction only, the spring swings each flap on
against the wall), then do the same with the short flaps.

The box must not be dragged, tipped or lifted at any time of the run (the still predicate checks
only the end), and a flick that stops with the flaps upright, short of the toggle point, must fail
the flick substep: the springs pull the flaps shut again. About 2-3 s of wall time per box on one
core.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.oracle import instance_combinations, run_oracle
from yoto_pipeline.spec import load_task
from yoto_pipeline.world import state
from yoto_pipeline.world.scene import build_scene

pytestmark = pytest.mark.slow

TASK_FILE = Path(__file__).resolve().parents[1] / "task_specs" / "open_box.yaml"
TASK = load_task(TASK_FILE)
COMBOS = instance_combinations(TASK.spec)
OBJ = "flap_box"
FLAPS = ("flap_long_a", "flap_long_b", "flap_short_a", "flap_short_b")
MAX_BOX_SHIFT_M = 0.005   # the box body's largest displacement over the run; measured 0.2-0.4 mm
MAX_BOX_TURN_DEG = 5.0    # its largest rotation (a yaw from the two offset pushes); measured 1.0-2.2 deg


def _run(task, combo: dict[str, str]):
    """The oracle run, plus the box body's largest displacement and rotation over the whole run and
    each flap's largest and last opening angle (the last frame, every 20 steps)."""
    scene = build_scene(task, combo)
    m = scene.model
    box = m.body(OBJ).id
    d0 = scene.make_data()
    p0, R0 = d0.xpos[box].copy(), d0.xmat[box].reshape(3, 3).copy()
    rec: dict = {"box_shift_m": 0.0, "box_turn_deg": 0.0, "peak_deg": {f: 0.0 for f in FLAPS},
                 "last_deg": {}}

    def on_frame(step, d):
        rec["box_shift_m"] = max(rec["box_shift_m"], float(np.linalg.norm(d.xpos[box] - p0)))
        cos = (np.trace(R0.T @ d.xmat[box].reshape(3, 3)) - 1.0) / 2.0
        rec["box_turn_deg"] = max(rec["box_turn_deg"], float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
        for f in FLAPS:
            rec["last_deg"][f] = state.joint_value(m, d, f"{OBJ}/{f}")
            rec["peak_deg"][f] = max(rec["peak_deg"][f], rec["last_deg"][f])

    result = run_oracle(task, combo, scene=scene, on_frame=on_frame, frame_every=20)
    return result, rec


def _describe(result, rec=None) -> str:
    lines = result.report()
    if rec is not None:
        peaks = ", ".join(f"{f} {v:.0f}" for f, v in rec["peak_deg"].items())
        lines.append(f"  box shift {rec['box_shift_m'] * 1000:.2f} mm, turn {rec['box_turn_deg']:.2f} deg; "
                     f"peak flap angles (deg): {peaks}")
    return "\n".join(lines)


@pytest.mark.parametrize("combo", COMBOS, ids=lambda c: "-".join(c.values()))
def test_teaching_passes_every_substep(combo):
    result, rec = _run(TASK, combo)
    print(_describe(result, rec))
    assert result.success, _describe(result, rec)
    assert all(r.method.startswith(("linear", "joint")) for r in result.execution.keyframes[1:]), (
        "a flick move left its straight line\n" + _describe(result, rec))
    assert rec["box_shift_m"] <= MAX_BOX_SHIFT_M, (
        f"the box moved {rec['box_shift_m'] * 1000:.1f} mm during the run\n" + _describe(result, rec))
    assert rec["box_turn_deg"] <= MAX_BOX_TURN_DEG, (
        f"the box turned {rec['box_turn_deg']:.1f} deg during the run\n" + _describe(result, rec))


def test_flick_stopping_upright_fails_the_flick_substep():
    """The hands stop with the long flaps upright and rise away (keyframe 7 repeats keyframe 6,
    keyframe 8 is 10 cm above it): short of the toggle point the springs pull the flaps shut again,
    and the flick fails."""
    kfs = list(TASK.spec.teaching.keyframes)
    for i, rise in ((6, 0.0), (7, 0.10)):
        up = {a: getattr(kfs[5], a).model_copy(update={"pos": tuple(np.add(getattr(kfs[5], a).pos, [0, 0, rise]))})
              for a in "LR"}
        kfs[i] = kfs[i].model_copy(update=up)
    teaching = TASK.spec.teaching.model_copy(update={"keyframes": kfs})
    task = dataclasses.replace(TASK, spec=TASK.spec.model_copy(update={"teaching": teaching}))
    result, rec = _run(task, COMBOS[0])
    outcome = {s.name: s for s in result.substeps}
    assert outcome["close_to_long_flaps"].passed, _describe(result, rec)
    assert not outcome["flick_open_long_flaps"].passed and outcome["flick_open_long_flaps"].evaluated, (
        _describe(result, rec))
    assert 80.0 < rec["peak_deg"]["flap_long_a"] < 140.0, _describe(result, rec)
    assert all(abs(rec["last_deg"][f]) < 5.0 for f in ("flap_long_a", "flap_long_b")), (
        "the flaps did not fall shut\n" + _describe(result, rec))
    assert result.length == 1, _describe(result, rec)

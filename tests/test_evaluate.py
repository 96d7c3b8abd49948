"""Evaluation protocol and reports without the simulator: seeded trial placements (deterministic,
inside the valid areas, away from the training grid, split into in-distribution and held-out
OOD), CALVIN metrics, the tables / charts / markdown / HTML, save-load, byte determinism, the
cross-task summary, and the plan checks of a trial."""
from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pytest

from yoto_pipeline.evaluate import EvaluationError
from yoto_pipeline.evaluate.metrics import (average_length, calvin_length, split_eval, substep_success,
                                            substeps_from_flags, success_rate)
from yoto_pipeline.evaluate.protocol import EXCLUDE_RADIUS_M, combinations, plan_trials, training_positions
from yoto_pipeline.evaluate.report import EvalReport, MethodEval, SummaryReport, TrialFailure, TrialResult
from yoto_pipeline.evaluate.run import summarize, write_report
from yoto_pipeline.spec import load_task

SPECS = Path(__file__).resolve().parents[1] / "task_specs"
DRAWER = load_task(SPECS / "pull_drawer.yaml")
LID = load_task(SPECS / "uncover_lid.yaml")


# --------------------------------------------------------------------------- protocol

def test_trial_counts_follow_the_protocol():
    spec = DRAWER.spec
    # in-distribution: the non-held-out instances (2 drawers x 8 items), paper 2 per pair
    assert len(combinations(spec, "id")) == 16
    assert all(c["drawer"] != "bamboo_drawer" and c["item"] != "medicine_box" for c in combinations(spec, "id"))
    assert combinations(spec, "ood") == [{"drawer": "bamboo_drawer", "item": "medicine_box"}]
    paper = plan_trials(spec, "paper", "bidp")
    assert sum(t.split == "id" for t in paper) == 2 * 16
    assert sum(t.split == "ood" for t in paper) == 2 * 4          # Table VI: 8 for pull drawer
    quick = plan_trials(spec, "quick", "bidp")                     # eval_trials_per_combination 1
    assert sum(t.split == "id" for t in quick) == 16 and sum(t.split == "ood" for t in quick) == 4
    lid = plan_trials(LID.spec, "paper", "bidp")
    assert sum(t.split == "ood" for t in lid) == 5 * 4             # Table VI: 20 for uncover lid
    assert [t.index for t in paper] == list(range(len(paper)))
    with pytest.raises(EvaluationError, match="not one of training.profiles"):
        plan_trials(spec, "nope", "bidp")


def test_placements_are_seeded_inside_the_valid_area_and_off_the_training_grid():
    spec = DRAWER.spec
    a = plan_trials(spec, "paper", "bidp", seed=0)
    assert a == plan_trials(spec, "paper", "bidp", seed=0)                     # same inputs, same trials
    assert [t.poses for t in a] != [t.poses for t in plan_trials(spec, "paper", "bidp", seed=1)]
    assert [t.poses for t in a] != [t.poses for t in plan_trials(spec, "paper", "dp3", seed=0)]
    yaw_lo, yaw_hi = spec.augmentation.yaw_deg
    for o in spec.objects:
        place = spec.placement.objects[o.name]
        xy = np.array([t.poses[o.name][:2] for t in a])
        assert all(place.valid_area.contains(tuple(p)) for p in xy)
        d = np.linalg.norm(xy[:, None, :] - training_positions(spec, o.name)[None], axis=-1)
        assert d.min() >= EXCLUDE_RADIUS_M
        yaw = np.array([t.poses[o.name][2] for t in a]) - place.teach.yaw_deg
        assert yaw.min() >= yaw_lo - 1e-9 and yaw.max() <= yaw_hi + 1e-9
        # spread over the area, not a constant
        assert xy[:, 0].std() > 0.1 * (place.valid_area.x[1] - place.valid_area.x[0])
    assert len({t.plan_seed for t in a}) == len(a)


# --------------------------------------------------------------------------- metrics

def test_calvin_metrics():
    assert calvin_length([True, True, False, True]) == 2
    assert calvin_length([False, True]) == 0 and calvin_length([]) == 0
    lengths = [6, 6, 5, 3, 0, 1]
    assert substep_success(lengths, 6) == [5, 4, 4, 3, 3, 2]
    assert average_length(lengths) == pytest.approx(21 / 6)
    # average length is the sum of the step-wise counts over N (Table IV's Avg. Len.)
    assert average_length(lengths) == pytest.approx(sum(substep_success(lengths, 6)) / 6)
    assert success_rate(lengths, 6) == pytest.approx(2 / 6)
    subs = substeps_from_flags(["a", "b", "c"], ["L", "R", "LR"], [True, False, True])
    assert [s.passed for s in subs] == [True, False, False] and [s.evaluated for s in subs] == [True, True, False]


# --------------------------------------------------------------------------- reports

SUBS = [s.name for s in DRAWER.spec.substeps]
ARMS = [s.arm for s in DRAWER.spec.substeps]


def _trial(i: int, length: int, split: str = "id") -> TrialResult:
    S = len(SUBS)
    fail = None if length == S else TrialFailure(substep=SUBS[length], keyframe=i % 10, arm="L",
                                                 reason="collision" if i % 2 else "substep_failed", detail="x")
    return TrialResult(index=i, split=split, instances={"drawer": "gray_wooden_drawer", "item": "tea_box"},
                       poses={"drawer": (0.1, 0.12, -90.0), "item": (-0.2, 0.15, 0.0)}, plan_seed=i,
                       success=length == S, length=length,
                       substeps=substeps_from_flags(SUBS, ARMS, [j < length for j in range(S)]), failure=fail)


def _method(key: str, lengths: list[int], ood: list[int] | None = None, *, family="bidp", observation="object",
            actions="keyframes", arrangement="reorganized", augmented=True, scale=None) -> MethodEval:
    splits = {"id": split_eval("id", [_trial(i, L) for i, L in enumerate(lengths)], len(SUBS))}
    if ood:
        splits["ood"] = split_eval("ood", [_trial(100 + i, L, "ood") for i, L in enumerate(ood)], len(SUBS))
    return MethodEval(key=key, method=key.split("@")[0], family=family, observation=observation, actions=actions,
                      arrangement=arrangement, augmented=augmented, scale=scale, checkpoint=f"/ck/{key}",
                      dataset_version="abc", splits=splits)


def _report(task="pull_drawer") -> EvalReport:
    methods = {
        "dp3": _method("dp3", [1, 2, 0, 6], [0, 1], family="dp3", observation="scene", arrangement="paired",
                       augmented=False),
        "bidp": _method("bidp", [6, 6, 5, 3], [6, 2], scale=100),
        "bidp_table3_id4": _method("bidp_table3_id4", [6, 2, 1, 0], arrangement="paired", augmented=False, scale=0),
        "bidp@x5": _method("bidp@x5", [3, 6, 2, 0], scale=5),
        # a scale-study method (policy.factory: bidp_x0 trains on the plain store)
        "bidp_x0": _method("bidp_x0", [6, 6, 6, 0], augmented=False, scale=0),
    }
    return EvalReport(task=task, profile="quick", seed=0, substeps=SUBS, substep_arms=ARMS, methods=methods)


def test_report_tables_markdown_html_and_roundtrip(tmp_path):
    rep = write_report(_report(), tmp_path)
    md = (tmp_path / "eval_report.md").read_text()
    # Table IV: step-wise counts per substep and Avg. Len.
    assert "Table IV" in md and "| BiDP (Ours) | 4/4 | 4/4 | 4/4 | 3/4 | 3/4 | 2/4 | 5.00 | 2/4 (50.0%) |" in md
    assert "| Method | " + " | ".join(f"{n} ({a})" for n, a in zip(SUBS, ARMS)) + " | Avg. Len. | Success |" in md
    assert "| DP3 | 3/4 | 2/4 | 1/4 | 1/4 | 1/4 | 1/4 | 2.25 | 1/4 (25.0%) |" in md
    # Table VI on held-out instances, Table III with the id-4 and id-7 rows, the scale study
    assert "Table VI" in md and "| BiDP (Ours) | 2/2 | 2/2 | 1/2 | 1/2 | 1/2 | 1/2 | 4.00 | 1/2 (50.0%) |" in md
    assert "Table III" in md and "| 4 | ✓ | ✓ | ✗ | ✗ | 1/4 (25.0%) | 2.25 |" in md
    assert "| 7 | ✓ | ✓ | ✓ | ✓ | 2/4 (50.0%) | 5.00 |" in md
    assert "Fig. 6" in md and "| x5 | 1/4 (25.0%) | 2.75 |" in md and "| x100 | 2/4 (50.0%) | 5.00 |" in md
    assert "| not expanded | 3/4 (75.0%) | 4.50 |" in md and "| BiDP (Ours) @x0 |" in md
    assert "| 5 |" not in md            # a scale-study checkpoint is no Table III row
    assert "| BiDP (Ours) | id | collision | 1 |" in md
    html = (tmp_path / "eval_report.html").read_text()
    assert html.count("data:image/png;base64,") == len(rep.figures) == 3
    assert "src='stepwise_id.png'" not in html and "<td>4/4</td>" in html
    png = base64.b64decode(html.split("data:image/png;base64,")[1].split("'")[0])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(rep.figures) == {"stepwise_id", "stepwise_ood", "scaling_bidp"}
    back = EvalReport.load(tmp_path)
    assert back == rep
    (tmp_path / "other.json").write_text('{"schema": "yoto.rollout/1"}')
    with pytest.raises(EvaluationError, match="not a yoto.eval_report/1"):
        EvalReport.load(tmp_path / "other.json")


def test_report_files_are_deterministic(tmp_path):
    write_report(_report(), tmp_path / "a")
    write_report(_report(), tmp_path / "b")
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir()) and "eval_report.html" in names
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes(), n


def test_summary_gathers_table_v(tmp_path):
    a = write_report(_report("pull_drawer"), tmp_path / "a")
    lid = _report("uncover_lid").model_copy(update={"methods": {"bidp": _method("bidp", [6, 0])}})
    b = write_report(lid, tmp_path / "b")
    s = summarize([a, b], tmp_path / "s")
    rows = {r.method: r for r in s.rows}
    assert s.tasks == ["pull_drawer", "uncover_lid"]
    assert rows["bidp"].per_task == {"pull_drawer": 0.5, "uncover_lid": 0.5} and rows["bidp"].average == 0.5
    assert rows["dp3"].per_task["uncover_lid"] is None and rows["dp3"].average == 0.25
    assert rows["bidp"].ood_average == 0.5 and rows["dp3"].ood_per_task == {"pull_drawer": 0.0, "uncover_lid": None}
    md = (tmp_path / "s" / "eval_summary.md").read_text()
    assert "Table V" in md and "| BiDP (Ours) | 50.0% | 50.0% | 50.0% |" in md and "| DP3 | 25.0% | - | 25.0% |" in md
    assert SummaryReport.load(tmp_path / "s") == s
    assert "data:image/png;base64," in (tmp_path / "s" / "eval_summary.html").read_text()
    with pytest.raises(EvaluationError, match="several reports of one task"):
        summarize([a, a], tmp_path / "t")


# --------------------------------------------------------------------------- plan checks

def test_plan_checks_name_the_problem():
    from yoto_pipeline.evaluate.trial import action_pose
    T = action_pose(np.array([0.1, 0.2, 0.3, 0.0, 0.0, np.pi / 2, 1.0]))
    assert np.allclose(T[:3, 3], [0.1, 0.2, 0.3]) and np.allclose(T[:3, 0], [0, 1, 0], atol=1e-12)
    with pytest.raises(EvaluationError, match="non-finite keypose"):
        action_pose(np.array([np.nan, 0, 0, 0, 0, 0, 0]))


def test_incompatible_policies_are_refused_with_the_reason():
    from types import SimpleNamespace

    from yoto_pipeline.evaluate.trial import check_compatible
    from yoto_pipeline.policy.actions import ActionLayout

    mask = tuple(tuple(m) for m in DRAWER.spec.motion_mask)
    motion = SimpleNamespace(task="pull_drawer", motion_mask=list(mask))
    dense = SimpleNamespace(layout=ActionLayout("dense", "paired", mask, False, 64))
    check_compatible(motion, dense, "pull_drawer", "dp3")          # dense plans run as waypoints (dense.py)
    other = SimpleNamespace(layout=ActionLayout("keyframes", "reorganized", mask[:-1], False))
    with pytest.raises(EvaluationError, match="mask_mismatch"):
        check_compatible(motion, other, "pull_drawer", "bidp")
    check_compatible(motion, SimpleNamespace(layout=ActionLayout("keyframes", "reorganized", mask, False)),
                     "pull_drawer", "bidp")

"""evaluate() and summarize(): the eval_report asset and the cross-task summary.

evaluate(task, checkpoints, profile, out_dir) loads every checkpoint (key -> checkpoint folder),
runs the protocol's trials (protocol.py) for each with run_trial (trial.py), and writes into out_dir:

    eval_report.json   EvalReport (typed; EvalReport.load reads it back)
    eval_report.md     Tables IV / V / VI / III and the scale study, charts and videos linked
    eval_report.html   the same page, self-contained (charts inline as base64)
    stepwise_id.png, stepwise_ood.png, scaling_<method>.png
    videos/<key>_<split>_<trial>_<success|failure>.mp4: the first videos_per_outcome successes and
                       failures of each checkpoint (the rollout video recorder, 1 frame per
                       simulated second played at 4x)

The checkpoint key names the row: a method ("bidp", "dp3", "equibot", "bidp_table3_id4") or, for
Fig. 6's scale study, "<method>_x<multiplier>" ("bidp_x5", a method trained on that many transforms
per rollout) or "<method>@x<multiplier>"; a checkpoint's scale is taken from
`scales`, else such a key, else the multiplier attribute of the store it was trained on when that
store is still on disk (0 for a config that trains on the plain store).

The executed motion structure (Eq. 2 split, the object each keyframe refers to) comes from the
injected_motion asset (`injected`); without one, the task's teaching reference is injected here
(proliferate.reference), which has the same split and anchors.
"""
from __future__ import annotations

import json
import logging
import re
import time
from pathlib import Path
from typing import Callable

from ..artifacts import atomic_write_bytes, atomic_write_text
from ..spec.loader import LoadedTask
from . import EvaluationError
from .metrics import split_eval
from .protocol import plan_trials
from .render import Document, to_html, to_markdown
from .report import EvalReport, MethodEval, SummaryReport, SummaryRow, TrialResult

log = logging.getLogger("yoto_pipeline.evaluate")
MD_FILE, HTML_FILE = "eval_report.md", "eval_report.html"
SUMMARY_MD, SUMMARY_HTML = "eval_summary.md", "eval_summary.html"
VIDEO_DIR = "videos"
SCALE_KEY = re.compile(r"(?:@|_)x(\d+)$")


def _injected(task: LoadedTask, injected):
    from ..proliferate.inject import InjectedMotion, inject

    if isinstance(injected, InjectedMotion):
        return injected
    if injected is not None:
        return InjectedMotion.load(injected)
    from ..proliferate.reference import reference_keyframes

    log.info("%s: no injected motion given; injecting the teaching reference for the executed structure", task.name)
    return inject(task, reference_keyframes(task), None, video=False)


def checkpoint_scale(key: str, policy, scales: dict[str, int] | None) -> int | None:
    if scales and key in scales:
        return int(scales[key])
    m = SCALE_KEY.search(key)
    if m:
        return int(m.group(1))
    if not policy.config.augmented:
        return 0
    store = Path(str(policy.meta.get("dataset", {}).get("store", "")))
    try:
        return int(json.loads((store / ".zattrs").read_text())["multiplier"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def evaluate(task: LoadedTask, checkpoints: dict[str, Path], profile: str, out_dir: str | Path, *,
             injected=None, seed: int | None = None, videos_per_outcome: int = 1,
             scales: dict[str, int] | None = None, max_trials: int | None = None,
             progress: Callable[[str, int, int, TrialResult], None] | None = None) -> EvalReport:
    """Closed-loop evaluation of every checkpoint on the task (module docstring).

    seed: evaluation seed (default evaluation.seed); max_trials: keep only the first n trials of
    each checkpoint's protocol (smoke runs and benchmarks; None = the full protocol);
    progress(key, i, n, trial_result) after each trial."""
    from ..policy.inference import load_policy
    from ..proliferate.rollout import VIDEO_FPS
    from .trial import check_compatible, run_trial

    spec = task.spec
    if not checkpoints:
        raise EvaluationError("no checkpoints to evaluate", task=spec.name, reason="invalid_input")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    s = spec.evaluation.seed if seed is None else int(seed)
    motion = _injected(task, injected)
    t_start = time.perf_counter()
    names, arms = [x.name for x in spec.substeps], [x.arm for x in spec.substeps]
    methods: dict[str, MethodEval] = {}
    videos: list[str] = []
    timings: dict[str, dict] = {}
    for key, path in checkpoints.items():
        t0 = time.perf_counter()
        try:
            policy = load_policy(path)
        except Exception as exc:
            raise EvaluationError(f"{path}: cannot load the checkpoint: {exc}", task=spec.name, method=key,
                                  reason="checkpoint") from exc
        check_compatible(motion, policy, spec.name, key)
        trials = plan_trials(spec, profile, key, s)
        if max_trials is not None:
            trials = trials[:max(0, int(max_trials))]
        quota = {True: videos_per_outcome, False: videos_per_outcome}
        results: list[TrialResult] = []
        for i, tr in enumerate(trials):
            record = videos_per_outcome > 0 and (quota[True] > 0 or quota[False] > 0)
            res, rec = run_trial(task, motion, policy, tr, record_video=record)
            if rec is not None:
                if quota[res.success] > 0:
                    name = f"{VIDEO_DIR}/{key.replace('@', '_')}_{tr.split}_{tr.index:03d}_" \
                           f"{'success' if res.success else 'failure'}.mp4"
                    if rec.write(out / name, VIDEO_FPS) is not None:
                        quota[res.success] -= 1
                        videos.append(name)
                        res = res.model_copy(update={"video": name})
                else:
                    rec.renderer.close()
            results.append(res)
            if progress is not None:
                progress(key, i, len(trials), res)
        cfg = policy.config
        methods[key] = MethodEval(
            key=key, method=cfg.method, family=cfg.family, observation=cfg.observation, actions=cfg.actions,
            arrangement=cfg.arrangement, augmented=cfg.augmented, scale=checkpoint_scale(key, policy, scales),
            checkpoint=str(path), dataset_version=str(policy.dataset_version),
            splits={sp: split_eval(sp, [r for r in results if r.split == sp], len(names))
                    for sp in ("id", "ood") if any(r.split == sp for r in results)})
        wall = time.perf_counter() - t0
        timings[key] = {"wall_s": round(wall, 3), "trials": len(trials),
                        "trials_per_min": round(60.0 * len(trials) / wall, 3) if wall > 0 else None}
    report = EvalReport(task=spec.name, profile=profile, seed=s, substeps=names, substep_arms=arms,
                        methods=methods, videos=videos)
    report = write_report(report, out)
    timings["total_s"] = round(time.perf_counter() - t_start, 3)
    return report.model_copy(update={"timings": timings})


def write_report(report: EvalReport, out: Path) -> EvalReport:
    """Charts, markdown, HTML and the JSON of a report into out (returns it with the file names)."""
    from . import charts, tables

    figures: dict[str, str] = {}
    doc = Document(f"Closed-loop evaluation: {report.task} (profile {report.profile}, seed {report.seed})")
    doc.text("Trials run each policy from seeded placements inside the valid areas, away from the training grid; "
             "substeps are scored CALVIN-style (a substep counts only if every earlier one passed).")
    doc.heading("In-distribution")
    doc.table(tables.stepwise_table(report, "id"))
    doc.table(tables.average_table(report))
    for split in ("id", "ood"):
        png = charts.stepwise_chart(report, split)
        if png is not None:
            figures[f"stepwise_{split}"] = f"stepwise_{split}.png"
            atomic_write_bytes(out / f"stepwise_{split}.png", png)
    if "stepwise_id" in figures:
        doc.image(figures["stepwise_id"], "step-wise success, in-distribution")
    ood = tables.stepwise_table(report, "ood")
    if ood is not None:
        doc.heading("Out-of-distribution (held-out instances)")
        doc.table(ood)
        doc.image(figures["stepwise_ood"], "step-wise success, held-out instances")
    abl = tables.ablation_table(report)
    if abl is not None:
        doc.heading("Ablations")
        doc.table(abl)
    for meth, pts in tables.scaling_points(report).items():
        name = f"scaling_{meth}.png"
        atomic_write_bytes(out / name, charts.scaling_chart(report.task, meth, pts))
        figures[f"scaling_{meth}"] = name
    scale_tables = tables.scaling_tables(report)
    if scale_tables:
        doc.heading("Augmentation scale")
        for t, meth in zip(scale_tables, tables.scaling_points(report)):
            doc.table(t)
            doc.image(figures[f"scaling_{meth}"], f"{meth}: success vs augmentation scale")
    doc.heading("Failures")
    rows = []
    for key, m in report.methods.items():
        for sp, s in m.splits.items():
            for reason, n in s.failure_reasons.items():
                rows.append([tables.display_name(key), sp, reason, str(n)])
    doc.table(tables.Table("Failure causes", "The cause of each failed trial at the substep it stopped at.",
                           ["Method", "Split", "Cause", "Trials"], rows) if rows else None)
    if report.videos:
        doc.heading("Rollout videos")
        for v in report.videos:
            doc.video(v, Path(v).stem)
    report = report.model_copy(update={"figures": figures, "markdown": MD_FILE, "html": HTML_FILE})
    atomic_write_text(out / MD_FILE, to_markdown(doc))
    atomic_write_text(out / HTML_FILE, to_html(doc, out))
    report.save(out)
    return report


def summarize(reports: list[EvalReport], out_dir: str | Path) -> SummaryReport:
    """Table V (and VI) across tasks: per method the in-distribution success rate of every task and
    their mean; written as eval_summary.json / .md / .html and summary.png into out_dir."""
    from . import charts, tables

    if not reports:
        raise EvaluationError("no reports to summarize", reason="invalid_input")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [r.task for r in reports]
    if len(set(tasks)) != len(tasks):
        raise EvaluationError(f"several reports of one task: {tasks}", reason="invalid_input")
    keys: list[str] = []
    for r in reports:
        keys += [k for k in r.methods if k not in keys]

    def rate(r: EvalReport, k: str, sp: str) -> float | None:
        s = r.split(k, sp)
        return None if s is None or not s.trials else s.success_rate

    def mean(vals) -> float | None:
        v = [x for x in vals if x is not None]
        return round(sum(v) / len(v), 6) if v else None

    rows = []
    for k in keys:
        per = {r.task: rate(r, k, "id") for r in reports}
        ood = {r.task: rate(r, k, "ood") for r in reports}
        rows.append(SummaryRow(method=k, per_task=per, average=mean(per.values()), ood_per_task=ood,
                               ood_average=mean(ood.values())))
    summary = SummaryReport(tasks=tasks, rows=rows)
    figures = {}
    png = charts.summary_chart(summary)
    if png is not None:
        atomic_write_bytes(out / "summary.png", png)
        figures["summary"] = "summary.png"
    doc = Document(f"Cross-task summary ({len(tasks)} task(s))")
    doc.table(tables.summary_table(summary))
    doc.table(tables.summary_ood_table(summary))
    if figures:
        doc.image("summary.png", "average success rate per method")
    summary = summary.model_copy(update={"figures": figures, "markdown": SUMMARY_MD, "html": SUMMARY_HTML})
    atomic_write_text(out / SUMMARY_MD, to_markdown(doc))
    atomic_write_text(out / SUMMARY_HTML, to_html(doc, out))
    summary.save(out)
    return summary


__all__ = ["checkpoint_scale", "evaluate", "summarize", "write_report"]

"""Closed-loop evaluation of trained policies and the reports of paper Sec. V (Tables III-VI, Fig. 6).

Entry points (what the eval_report asset and the cross-task summary call):

    from yoto_pipeline.evaluate import evaluate, summarize
    report = evaluate(task, {"bidp": ckpt_dir, "dp3": ...}, "quick", out_dir, injected=motion)
    summary = summarize([report_a, report_b, ...], out_dir)

Modules, one job each:

    protocol.py   which trials: instance combinations (in-distribution / held-out OOD), seeded
                  placements inside the valid areas and away from the training grid
    trial.py      one trial: scene, observation as the rollouts made it, policy plan, execution
                  under the motion mask, CALVIN scoring, failure cause
    metrics.py    per-substep success counts, average length, success rate
    report.py     the typed EvalReport / SummaryReport (pydantic) with save/load
    tables.py     markdown tables shaped like Tables III, IV, V, VI
    charts.py     PNG charts (step-wise decay, success vs augmentation scale)
    render.py     the markdown file and the self-contained HTML page
    run.py        evaluate() and summarize()
"""
from __future__ import annotations


class EvaluationError(RuntimeError):
    """Evaluation cannot go on. The message says where: the task, the method (checkpoint key), the
    trial, and why (reason)."""

    def __init__(self, message: str, *, task: str | None = None, method: str | None = None,
                 trial: int | None = None, reason: str = "error"):
        self.task, self.method, self.trial, self.reason = task, method, trial, reason
        where = [x for x in (task, f"method {method}" if method else None,
                             f"trial {trial}" if trial is not None else None) if x]
        super().__init__((f"[{', '.join(where)}] " if where else "") + f"{reason}: {message}")


def __getattr__(name: str):
    # the entry points import the simulator and torch; keep `import yoto_pipeline.evaluate` light
    if name in ("evaluate", "summarize"):
        from . import run
        return getattr(run, name)
    if name in ("EvalReport", "SummaryReport", "TrialResult", "MethodEval", "SplitEval"):
        from . import report
        return getattr(report, name)
    raise AttributeError(name)


__all__ = ["EvaluationError", "evaluate", "summarize", "EvalReport", "SummaryReport", "TrialResult", "MethodEval",
           "SplitEval"]

"""eval_report per task (every trained checkpoint, closed loop in the sim) and the cross-task summary."""
import os
from pathlib import Path

import dagster as dg

from yoto_pipeline import __version__
from yoto_pipeline.artifacts import runs_root, stage_code_version
from yoto_pipeline.spec import LoadedTask

from .common import AUTOMATION, current_spec
from .metadata import code_references, line_of, md_png, md_table
from .resources import RunsResource

CHECKPOINT, INJECTED, REPORT, SUMMARY_GROUP = "checkpoint", "injected_motion", "eval_report", "summary"


class EvalConfig(dg.Config):
    profile: str = "quick"            # a profile of the task file's training.profiles (trials per combination)
    max_trials: int | None = None     # keep only the first n trials per checkpoint (smoke runs)


def eval_report_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, REPORT]), deps=[dg.AssetKey([name, CHECKPOINT]), dg.AssetKey([name, INJECTED])],
        group_name=name, code_version=stage_code_version(task, REPORT), automation_condition=AUTOMATION,
        pool="simulation",
        description="Closed-loop evaluation of every trained checkpoint from seeded placements inside the valid "
                    "area, disjoint from the training grid: per-substep success, average length, success rate, "
                    "OOD on held-out instances; Tables IV-VI (and III, Fig. 6 when those checkpoints exist) as "
                    "markdown and a self-contained HTML page, charts and rollout videos.",
        metadata=code_references((file, line_of(file, "evaluation"), f"evaluation protocol in {file.name}")),
        kinds={"html", "markdown"},
    )
    def _report(context: dg.AssetExecutionContext, config: EvalConfig, runs: RunsResource) -> dg.MaterializeResult:
        from yoto_pipeline.evaluate.run import evaluate          # torch: loaded when a run needs it
        from yoto_pipeline.policy.checkpoint import trained_checkpoints

        spec = current_spec(task, REPORT)
        layout = runs.layout(name)
        checkpoints = trained_checkpoints(layout.task_dir / CHECKPOINT)
        if not checkpoints:
            raise dg.Failure(description=f"no trained checkpoint under {layout.task_dir / CHECKPOINT}; "
                                         f"materialize {name}/checkpoint first")
        out = layout.asset_dir(REPORT)
        report = evaluate(spec, checkpoints, config.profile, out, injected=layout.task_dir / INJECTED,
                          max_trials=config.max_trials)
        rows = []
        for key, m in report.methods.items():
            for split, e in m.splits.items():
                rows.append({"method": key, "split": split, "trials": e.n, "success_rate": round(e.success_rate, 3),
                             "average_length": round(e.average_length, 2),
                             "failures": ", ".join(f"{k} {v}" for k, v in sorted(e.failure_reasons.items()))})
        meta = {"results": dg.MetadataValue.md(md_table(rows)), "profile": report.profile,
                "html": dg.MetadataValue.path(str(out / "eval_report.html")),
                "markdown": dg.MetadataValue.path(str(out / "eval_report.md")),
                "videos": dg.MetadataValue.json(report.videos)}
        for fig, png in list(report.figures.items())[:2]:
            meta[f"chart_{fig}"] = dg.MetadataValue.md(md_png((out / png).read_bytes(), f"{name}: {fig}"))
        for r in rows:
            meta[f"success_{r['method']}_{r['split']}"] = dg.MetadataValue.float(float(r["success_rate"]))
        return dg.MaterializeResult(metadata=meta)

    return _report


def summary_asset(tasks: list[LoadedTask]) -> dg.AssetsDefinition:
    @dg.asset(
        key=dg.AssetKey([SUMMARY_GROUP, "table_v"]), deps=[dg.AssetKey([t.name, REPORT]) for t in tasks],
        group_name=SUMMARY_GROUP, automation_condition=AUTOMATION, code_version=f"{__version__}.summary1",
        description="Table V across tasks: in-distribution success per method and task, their average, and "
                    "Table VI for the tasks with held-out instances; from whichever eval reports exist.",
        kinds={"markdown"},
    )
    def _summary(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        from yoto_pipeline.evaluate.report import EvalReport
        from yoto_pipeline.evaluate.run import summarize

        reports = []
        for t in tasks:
            folder = runs.layout(t.name).task_dir / REPORT
            if (folder / "eval_report.json").is_file():
                reports.append(EvalReport.load(folder))
        if not reports:
            raise dg.Failure(description="no eval report yet; materialize some <task>/eval_report first")
        out = Path(runs_root(runs.root or None)) / SUMMARY_GROUP
        os.makedirs(out, exist_ok=True)
        s = summarize(reports, out)
        rows = [{"method": r.method, **{t: ("" if v is None else round(v, 3)) for t, v in r.per_task.items()},
                 "average": "" if r.average is None else round(r.average, 3)} for r in s.rows]
        return dg.MaterializeResult(metadata={"table_v": dg.MetadataValue.md(md_table(rows)),
                                              "tasks": dg.MetadataValue.json(s.tasks),
                                              "folder": dg.MetadataValue.path(str(out))})

    return _summary


def eval_assets(task: LoadedTask) -> list[dg.AssetsDefinition]:
    return [eval_report_asset(task)]

"""The report's tables, shaped like the paper's, as plain data (render.py formats them as markdown
and HTML):

- stepwise (Table IV, in-distribution; Table VI, OOD): one row per method, one column per
  substep ("passed/N", the substep's arm L / R / LR in the header), then Avg. Len. and success;
- average (Table V): per method, the success rate (one task here; summary_table across tasks);
- ablation (Table III): the BiDP-family checkpoints whose four switches match a row of
  policy.bidp.configuration_bidp.TABLE3, with check marks, "x/N (p%)" and Avg. Len.;
- scaling (Fig. 6's numbers): success and Avg. Len. per augmentation multiplier of one method.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from .report import EvalReport, MethodEval, SplitEval, SummaryReport

DISPLAY = {"bidp": "BiDP (Ours)", "dp3": "DP3", "equibot": "EquiBot", "act": "ACT", "dp": "DP"}
ARM_COLOR = {"L": "teal", "R": "olive", "LR": "purple"}   # the paper's colours per arm
TICK, CROSS = "✓", "✗"


@dataclass(frozen=True)
class Table:
    title: str
    caption: str
    header: list[str]
    rows: list[list[str]]


# a scale-study key or method name: "bidp_x5" (spec.models.SCALED_METHOD) or "bidp@x5"
_SCALED = re.compile(r"^(?P<base>.+?)(?:@|_)(?P<scale>x\d+)$")


def base_method(name: str) -> str:
    """'bidp_x5' / 'bidp@x5' -> 'bidp'; other names unchanged."""
    m = _SCALED.match(name)
    return m.group("base") if m else name


def display_name(key: str, m: MethodEval | None = None) -> str:
    found = _SCALED.match(key)
    base, scale = (found.group("base"), found.group("scale")) if found else (key, "")
    if base.startswith("bidp_table3_id"):
        return f"Table III id-{base.rsplit('id', 1)[1]}" + (f" @{scale}" if scale else "")
    return DISPLAY.get(base, base) + (f" @{scale}" if scale else "")


def _frac(n: int, N: int) -> str:
    return f"{n}/{N}" if N else "-"


def _pct(rate: float) -> str:
    return f"{100.0 * rate:.1f}%"


def stepwise_table(report: EvalReport, split: str) -> Table | None:
    rows = []
    for key, m in report.methods.items():
        s = m.splits.get(split)
        if s is None or not s.trials:
            continue
        rows.append([display_name(key, m), *(_frac(c, s.n) for c in s.substep_success), f"{s.average_length:.2f}",
                     f"{s.successes}/{s.n} ({_pct(s.success_rate)})"])
    if not rows:
        return None
    if split == "id":
        head = [f"{n} ({a})" for n, a in zip(report.substeps, report.substep_arms)]
        title = f"Step-wise success, in-distribution ({report.task}) -- Table IV"
    else:
        head = [f"S{i + 1} ({a})" for i, a in enumerate(report.substep_arms)]
        title = f"Step-wise success, out-of-distribution: held-out instances ({report.task}) -- Table VI"
    cap = ("Each cell: trials that passed the substep and every earlier one (CALVIN). Arms: L (teal), R (olive), "
           "LR (purple). Avg. Len.: mean substeps completed in a row; the last substep's count is the success rate.")
    if split == "ood":
        cap += " Substeps: " + ", ".join(f"S{i + 1} = {n}" for i, n in enumerate(report.substeps)) + "."
    return Table(title, cap, ["Method", *head, "Avg. Len.", "Success"], rows)


def average_table(report: EvalReport) -> Table:
    rows = []
    for key, m in report.methods.items():
        cells = [display_name(key, m)]
        for split in ("id", "ood"):
            s = m.splits.get(split)
            cells += ["-", "-"] if s is None or not s.trials else [_pct(s.success_rate), f"{s.average_length:.2f}"]
        rows.append(cells)
    return Table(f"Success rate per method ({report.task}) -- Table V (one task)",
                 "Success rate and average length, in-distribution and on held-out instances (OOD).",
                 ["Method", "Success (ID)", "Avg. Len. (ID)", "Success (OOD)", "Avg. Len. (OOD)"], rows)


def table3_row(m: MethodEval) -> int | None:
    """The Table III row whose switches the checkpoint's config has (BiDP family only)."""
    from ..policy.bidp.configuration_bidp import TABLE3

    if m.family != "bidp":
        return None
    for row, sw in TABLE3.items():
        if (m.observation, m.actions, m.arrangement, m.augmented) == (sw["observation"], sw["actions"],
                                                                      sw["arrangement"], sw["augmented"]):
            return row
    return None


def ablation_table(report: EvalReport) -> Table | None:
    found: dict[int, tuple[str, MethodEval]] = {}
    for key, m in report.methods.items():
        row = table3_row(m)
        if row is not None and not _SCALED.match(key) and row not in found:
            found[row] = (key, m)
    if not any(r != 7 for r in found):
        return None   # BiDP alone is no ablation study
    rows = []
    for row in sorted(found):
        key, m = found[row]
        s = m.splits.get("id")
        if s is None:
            continue
        rows.append([str(row), TICK if m.observation == "object" else CROSS,
                     TICK if m.actions == "keyframes" else CROSS, TICK if m.arrangement == "reorganized" else CROSS,
                     TICK if m.augmented else CROSS, f"{s.successes}/{s.n} ({_pct(s.success_rate)})",
                     f"{s.average_length:.2f}"])
    return Table(f"Ablations of the YOTO strategies ({report.task}) -- Table III",
                 "Rows as the paper's ids; in-distribution trials.",
                 ["Id", "purely object observation", "sparse keyframes", "reorganized action space",
                  "geometric transforms", "Success Rate", "Avg. Len."], rows)


def scaling_points(report: EvalReport) -> dict[str, list[tuple[int, SplitEval]]]:
    """Per method (config name), (augmentation scale, in-distribution results) of its checkpoints, when
    it has at least two distinct known scales."""
    groups: dict[str, dict[int, SplitEval]] = {}
    for key, m in report.methods.items():
        s = m.splits.get("id")
        if m.scale is None or s is None:
            continue
        # Table III id 5 is BiDP without geometric transforms: the scale study's first point
        base = "bidp" if table3_row(m) == 5 and not _SCALED.match(key) else base_method(m.method)
        groups.setdefault(base, {}).setdefault(int(m.scale), s)
    return {meth: sorted(pts.items()) for meth, pts in groups.items() if len(pts) >= 2}


def scaling_tables(report: EvalReport) -> list[Table]:
    out = []
    for meth, pts in scaling_points(report).items():
        rows = [[f"x{scale}" if scale else "not expanded", f"{s.successes}/{s.n} ({_pct(s.success_rate)})",
                 f"{s.average_length:.2f}"] for scale, s in pts]
        out.append(Table(f"{display_name(meth)}: success vs augmentation scale ({report.task}) -- Fig. 6",
                         "Training data expanded by geometric transforms at each multiplier.",
                         ["Scale", "Success Rate", "Avg. Len."], rows))
    return out


def summary_table(summary: SummaryReport) -> Table:
    rows = [[display_name(r.method), *("-" if r.per_task.get(t) is None else _pct(r.per_task[t]) for t in summary.tasks),
             "-" if r.average is None else _pct(r.average)] for r in summary.rows]
    return Table("Average success rate of each method over the tasks (in-distribution) -- Table V",
                 "A task a method was not evaluated on is '-' and left out of its average.",
                 ["Method", *summary.tasks, "Average Success Rate"], rows)


def summary_ood_table(summary: SummaryReport) -> Table | None:
    tasks = [t for t in summary.tasks if any(r.ood_per_task.get(t) is not None for r in summary.rows)]
    if not tasks:
        return None
    rows = [[display_name(r.method), *("-" if r.ood_per_task.get(t) is None else _pct(r.ood_per_task[t]) for t in tasks),
             "-" if r.ood_average is None else _pct(r.ood_average)] for r in summary.rows]
    return Table("Success rate on held-out instances (OOD) -- Table VI",
                 "Tasks with held-out instances only.", ["Method", *tasks, "Average Success Rate"], rows)


__all__ = ["Table", "ablation_table", "average_table", "display_name", "scaling_points", "scaling_tables",
           "stepwise_table", "summary_ood_table", "summary_table", "table3_row"]

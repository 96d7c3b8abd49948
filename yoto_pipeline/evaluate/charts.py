"""PNG charts of the report (matplotlib, Agg backend): step-wise success decay per method, success
vs augmentation scale (Fig. 6), average success per method across tasks. PNG bytes carry no
software stamp or date, so the same numbers give the same bytes."""
from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .report import EvalReport, SplitEval, SummaryReport  # noqa: E402
from .tables import display_name  # noqa: E402

DPI = 100


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def stepwise_chart(report: EvalReport, split: str) -> bytes | None:
    """Fraction of trials that passed each substep and every earlier one, one line per method."""
    series = [(key, s) for key, m in report.methods.items() if (s := m.splits.get(split)) is not None and s.trials]
    if not series:
        return None
    S = len(report.substeps)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * S + 2), 3.6))
    for key, s in series:
        ax.plot(range(1, S + 1), [c / s.n for c in s.substep_success], marker="o",
                label=f"{display_name(key)} (Avg. Len. {s.average_length:.2f})")
    ax.set_xticks(range(1, S + 1))
    ax.set_xticklabels([f"{n}\n({a})" for n, a in zip(report.substeps, report.substep_arms)], fontsize=7)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("success (CALVIN, cumulative)")
    ax.set_title(f"{report.task}: step-wise success ({'in-distribution' if split == 'id' else 'held-out instances'})",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _png(fig)


def scaling_chart(task: str, method: str, points: list[tuple[int, SplitEval]]) -> bytes:
    """Success rate (bars) and average length (line) per augmentation multiplier (Fig. 6)."""
    labels = [f"x{s}" if s else "none" for s, _ in points]
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    ax.bar(range(len(points)), [100.0 * p.success_rate for _, p in points], color="#4c72b0")
    ax.set_xticks(range(len(points)))
    ax.set_xticklabels(labels)
    ax.set_xlabel("augmentation multiplier")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax2 = ax.twinx()
    ax2.plot(range(len(points)), [p.average_length for _, p in points], color="#dd8452", marker="o")
    ax2.set_ylabel("Avg. Len.", color="#dd8452")
    ax2.set_ylim(0, max(1.0, max(p.average_length for _, p in points)) * 1.1)
    ax.set_title(f"{task}: {display_name(method)} vs augmentation scale", fontsize=9)
    fig.tight_layout()
    return _png(fig)


def summary_chart(summary: SummaryReport) -> bytes | None:
    rows = [r for r in summary.rows if r.average is not None]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(max(4.0, 1.0 * len(rows) + 2), 3.2))
    ax.bar(range(len(rows)), [100.0 * r.average for r in rows], color="#55a868")
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([display_name(r.method) for r in rows], fontsize=8)
    ax.set_ylabel("average success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"average success over {len(summary.tasks)} task(s)", fontsize=9)
    fig.tight_layout()
    return _png(fig)


__all__ = ["scaling_chart", "stepwise_chart", "summary_chart"]

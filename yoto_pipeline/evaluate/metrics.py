"""CALVIN-style metrics of a long-horizon task (paper Sec. V metrics, Tables III-VI).

A trial's length is the number of substeps it passed in a row from the first (a substep counts
only when it and every earlier one passed). Over N trials:

    substep_success[i] = #{trials with length > i}       (Table IV's "52/54" cells)
    average_length     = mean(length)                     (sum_i substep_success[i] / N)
    success_rate       = #{length == S} / N               (the last substep's count / N)
"""
from __future__ import annotations

from collections import Counter
from typing import Sequence

from ..world.predicates import score_substeps
from .report import SplitEval, SubstepResult, TrialResult


def calvin_length(passed: Sequence[bool]) -> int:
    """Substeps passed in a row from the first (world.predicates.score_substeps)."""
    return score_substeps(passed).passed_count


def substep_success(lengths: Sequence[int], n_substeps: int) -> list[int]:
    return [sum(1 for L in lengths if L > i) for i in range(n_substeps)]


def average_length(lengths: Sequence[int]) -> float:
    return float(sum(lengths)) / len(lengths) if lengths else 0.0


def success_rate(lengths: Sequence[int], n_substeps: int) -> float:
    return sum(1 for L in lengths if L >= n_substeps) / len(lengths) if lengths else 0.0


def split_eval(split: str, trials: list[TrialResult], n_substeps: int) -> SplitEval:
    lengths = [t.length for t in trials]
    reasons = Counter(t.failure.reason for t in trials if t.failure is not None)
    return SplitEval(split=split, trials=trials, substep_success=substep_success(lengths, n_substeps),
                     average_length=round(average_length(lengths), 6),
                     success_rate=round(success_rate(lengths, n_substeps), 6),
                     failure_reasons=dict(sorted(reasons.items())))


def substeps_from_flags(names: Sequence[str], arms: Sequence[str], passed: Sequence[bool]) -> list[SubstepResult]:
    """Substep results from pass flags, CALVIN-consistent (nothing after the first failure passes)."""
    L = calvin_length(passed)
    return [SubstepResult(name=n, arm=a, passed=i < L, evaluated=i <= L) for i, (n, a) in enumerate(zip(names, arms))]


__all__ = ["average_length", "calvin_length", "split_eval", "substep_success", "substeps_from_flags", "success_rate"]

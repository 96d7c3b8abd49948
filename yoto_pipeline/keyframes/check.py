"""The keyframes asset check: the derived keyframe count and motion mask against the task file.

The YAML states the count the one teaching has (keyframes.count, the paper's Table) and, through
the arms of its teaching keyframes, the motion mask. Extraction never reads either; this check is
where they meet.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..spec.loader import LoadedTask
from .model import Keyframes


@dataclass(frozen=True)
class KeyframeCheck:
    """Typed result: passed only when the count and the whole mask agree."""
    task: str
    expected_count: int
    derived_count: int
    expected_mask: list[tuple[int, int]]
    derived_mask: list[tuple[int, int]]
    problems: list[str] = field(default_factory=list)

    @property
    def count_ok(self) -> bool:
        return self.expected_count == self.derived_count

    @property
    def mask_ok(self) -> bool:
        return self.expected_mask == self.derived_mask

    @property
    def passed(self) -> bool:
        return self.count_ok and self.mask_ok

    @property
    def expected_mask_string(self) -> str:
        return _mask_string(self.expected_mask)

    @property
    def derived_mask_string(self) -> str:
        return _mask_string(self.derived_mask)

    def describe(self) -> str:
        if self.passed:
            return (f"{self.task}: {self.derived_count} keyframes and motion mask "
                    f"{self.derived_mask_string!r} as the task file states")
        return f"{self.task}: " + "; ".join(self.problems)

    def metadata(self) -> dict:
        return {"passed": self.passed, "expected_count": self.expected_count, "derived_count": self.derived_count,
                "expected_mask": self.expected_mask_string, "derived_mask": self.derived_mask_string,
                "problems": list(self.problems)}


def frame_recall(found: list[int], truth: list[int], tol: int = 2) -> float:
    """Fraction of true keyframe frames matched one-to-one by a found keyframe within +-tol frames
    (for benchmarks and tests against a synthetic demonstration's ground truth)."""
    free = sorted(found)
    hit = 0
    for t in truth:
        best = min(free, key=lambda f: abs(f - t), default=None)
        if best is not None and abs(best - t) <= tol:
            hit += 1
            free.remove(best)
    return hit / max(1, len(truth))


def _mask_string(mask: list[tuple[int, int]]) -> str:
    return " ".join(("L" if l else "") + ("R" if r else "") or "-" for l, r in mask)


def check_keyframes(keyframes: Keyframes, task: LoadedTask) -> KeyframeCheck:
    """Compare the extracted keyframes with the task file's keyframes.count and motion mask."""
    spec = task.spec
    expected_mask = [tuple(m) for m in spec.motion_mask]
    derived_mask = [tuple(m) for m in keyframes.motion_mask]
    problems = []
    if keyframes.task != spec.name:
        problems.append(f"the keyframes are of task {keyframes.task!r}, not {spec.name!r}")
    if keyframes.count != spec.keyframes.count:
        problems.append(f"derived {keyframes.count} keyframes, the task file ({task.path}, keyframes.count) "
                        f"says {spec.keyframes.count}")
    if derived_mask != expected_mask:
        first = next((k for k, (a, b) in enumerate(zip(derived_mask, expected_mask)) if a != b),
                     min(len(derived_mask), len(expected_mask)))
        problems.append(f"motion mask {_mask_string(derived_mask)!r} differs from the teaching's "
                        f"{_mask_string(expected_mask)!r}, first at keyframe {first + 1} (1-based)")
    return KeyframeCheck(spec.name, spec.keyframes.count, keyframes.count, expected_mask, derived_mask, problems)

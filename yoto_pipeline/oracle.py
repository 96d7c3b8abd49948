"""Oracle check: execute a task's teaching keyposes with the robots and score its substeps.

The scene is built at the nominal (teaching) placement with the given instances, the teaching
keyframes become world TCP targets in that initial scene, and the bimanual executor runs them.
Each substep is scored at the end of its end_keyframe, CALVIN style: a substep counts only if it
and every earlier one passed, and the run stops at the first failure. A task whose teaching is
right passes every substep for every instance combination.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import mujoco

from .motion.executor import BimanualExecutor, ExecutionResult
from .motion.keyposes import teaching_keyframes
from .spec.loader import LoadedTask
from .spec.models import TaskSpec
from .world.predicates import score_substeps
from .world.scene import Scene, build_scene

TrackerFactory = Callable[[Scene, mujoco.MjData], Any]


class OracleError(RuntimeError):
    """The oracle cannot run (no substep evaluator available, a bad instance name, ...)."""


@dataclass(frozen=True)
class SubstepOutcome:
    name: str
    end_keyframe: int        # 1-based, as in the spec
    passed: bool
    detail: str
    evaluated: bool = True   # False: the run stopped before this substep's end keyframe


@dataclass
class OracleResult:
    task: str
    instances: dict[str, str]
    substeps: list[SubstepOutcome]
    execution: ExecutionResult
    build_wall_s: float = 0.0

    @property
    def total(self) -> int:
        return len(self.substeps)

    @property
    def length(self) -> int:
        """Substeps passed in a row from the first (CALVIN's sequence length)."""
        return score_substeps([s.passed for s in self.substeps]).passed_count

    @property
    def success(self) -> bool:
        return self.length == self.total

    @property
    def sim_time_s(self) -> float:
        return self.execution.sim_time_s

    @property
    def wall_time_s(self) -> float:
        return self.execution.wall_time_s + self.build_wall_s

    def summary(self) -> str:
        inst = ", ".join(f"{k}={v}" for k, v in self.instances.items())
        first_fail = next((s for s in self.substeps if not s.passed), None)
        tail = "" if first_fail is None else f"; first failure {first_fail.name}: {first_fail.detail}"
        return f"{self.task} [{inst}]: {self.length}/{self.total} substeps{tail}"

    def report(self) -> list[str]:
        """The summary, then one line per substep and per execution failure, then the timing."""
        return [self.summary(), self.execution.summary(),
                *(f"  {s.name}: {'ok' if s.passed else 'FAIL'} {s.detail}" for s in self.substeps),
                *(f"  {f}" for f in self.execution.failures),
                f"  wall {self.wall_time_s:.2f} s, sim {self.sim_time_s:.2f} s"]


@dataclass
class OracleSummary:
    task: str
    results: list[OracleResult] = field(default_factory=list)

    @property
    def average_length(self) -> float:
        return sum(r.length for r in self.results) / len(self.results) if self.results else 0.0

    @property
    def success_rate(self) -> float:
        return sum(r.success for r in self.results) / len(self.results) if self.results else 0.0

    @property
    def all_passed(self) -> bool:
        return bool(self.results) and all(r.success for r in self.results)


def default_tracker_factory() -> TrackerFactory:
    try:
        from .world.predicates import SubstepTracker  # written by the world layer
    except ImportError as exc:
        raise OracleError("no substep evaluator: yoto_pipeline.world.predicates.SubstepTracker is not "
                          f"available ({exc}); pass tracker_factory=") from exc
    return SubstepTracker


def instance_combinations(spec: TaskSpec) -> list[dict[str, str]]:
    """Every combination of one instance per object (product over the objects' instances)."""
    names = [o.name for o in spec.objects]
    choices = [[i.category for i in o.instances] for o in spec.objects]
    return [dict(zip(names, combo)) for combo in itertools.product(*choices)]


def teaching_instances(spec: TaskSpec) -> dict[str, str]:
    return {o.name: o.teaching_instance or o.instances[0].category for o in spec.objects}


def run_oracle(task: LoadedTask, instances: dict[str, str] | None = None, *,
               tracker_factory: TrackerFactory | None = None, executor_options: dict | None = None,
               on_frame: Callable[[int, mujoco.MjData], None] | None = None, frame_every: int = 0,
               scene: Scene | None = None) -> OracleResult:
    """Execute the teaching keyposes at the nominal placement with the given instances (default:
    the teaching instances) and score every substep at its end keyframe (CALVIN style)."""
    spec = task.spec
    chosen = {**teaching_instances(spec), **(instances or {})}
    unknown = sorted(set(chosen) - {o.name for o in spec.objects})
    if unknown:
        raise OracleError(f"{task.path}: instances given for unknown objects {unknown}")
    factory = tracker_factory or default_tracker_factory()
    t0 = time.perf_counter()
    if scene is None:
        scene = build_scene(task, chosen)
    keyframes = teaching_keyframes(scene)
    data = scene.make_data()
    tracker = factory(scene, data)
    executor = BimanualExecutor(scene, **(executor_options or {}))
    build_wall = time.perf_counter() - t0

    by_keyframe: dict[int, list[int]] = {}
    for i, sub in enumerate(spec.substeps):
        by_keyframe.setdefault(sub.end_keyframe - 1, []).append(i)
    outcomes: dict[int, SubstepOutcome] = {}

    def on_keyframe(k: int, d: mujoco.MjData) -> bool:
        for i in by_keyframe.get(k, []):
            sub = spec.substeps[i]
            result = tracker.evaluate(sub, d)
            outcomes[i] = SubstepOutcome(sub.name, sub.end_keyframe, bool(result.passed), str(result.detail))
            if not result.passed:
                return True  # CALVIN: stop at the first failed substep
        return False

    execution = executor.run(keyframes, data, on_keyframe=on_keyframe, on_frame=on_frame, frame_every=frame_every)
    reason = "; ".join(str(f) for f in execution.failures[:2]) or (
        "stopped after an earlier substep failed" if execution.stopped_by_callback else "not reached")
    substeps = [outcomes.get(i) or SubstepOutcome(s.name, s.end_keyframe, False, f"not evaluated: {reason}", False)
                for i, s in enumerate(spec.substeps)]
    return OracleResult(spec.name, chosen, substeps, execution, build_wall)


def run_oracle_all_instances(task: LoadedTask, **kwargs) -> OracleSummary:
    """run_oracle for every instance combination of the task's objects."""
    summary = OracleSummary(task.spec.name)
    for combo in instance_combinations(task.spec):
        summary.results.append(run_oracle(task, combo, **kwargs))
    return summary

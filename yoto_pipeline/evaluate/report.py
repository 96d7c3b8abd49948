"""The typed results of closed-loop evaluation: trials, per-split metrics, per-method results, the
task's EvalReport and the cross-task SummaryReport (pydantic, JSON save/load).

Wall-clock timings are kept in `timings` fields that save() leaves out: the saved JSON of the same
spec, checkpoints and seed is the same bytes.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from ..artifacts import ArtifactError, atomic_write_text, read_stage_json
from . import EvaluationError

SCHEMA = "yoto.eval_report/1"
SUMMARY_SCHEMA = "yoto.eval_summary/1"
REPORT_FILE = "eval_report.json"
SUMMARY_FILE = "eval_summary.json"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SubstepResult(_Model):
    name: str
    arm: str = Field(description="L, R or LR (the paper's teal / olive / purple)")
    passed: bool
    evaluated: bool = True
    detail: str = ""


class TrialFailure(_Model):
    """Why a trial stopped: the first failed substep and the cause (an execution failure with its
    keyframe and arm -- IK, collision, trajectory --, a failed success predicate, the observation
    or the policy)."""
    substep: str | None
    keyframe: int | None
    arm: str | None
    reason: str
    detail: str


class TrialResult(_Model):
    index: int
    split: Literal["id", "ood"]
    instances: dict[str, str]
    poses: dict[str, tuple[float, float, float]]
    plan_seed: int
    success: bool
    length: int = Field(description="substeps passed in a row (CALVIN)")
    substeps: list[SubstepResult]
    failure: TrialFailure | None = None
    sim_s: float = 0.0
    observation_points: int = 0
    video: str | None = None


class SplitEval(_Model):
    """One method on one split: trial outcomes and their CALVIN metrics."""
    split: Literal["id", "ood"]
    trials: list[TrialResult]
    substep_success: list[int] = Field(description="per substep: trials that passed it and every earlier one")
    average_length: float
    success_rate: float
    failure_reasons: dict[str, int] = Field(default_factory=dict, description="reason -> trials")

    @property
    def n(self) -> int:
        return len(self.trials)

    @property
    def successes(self) -> int:
        return sum(t.success for t in self.trials)


class MethodEval(_Model):
    key: str = Field(description="the checkpoint key (method name, or method@xN for a scale study)")
    method: str = Field(description="the policy config's method")
    family: str
    observation: str
    actions: str
    arrangement: str
    augmented: bool
    scale: int | None = Field(None, description="augmentation multiplier of the training store, when known")
    checkpoint: str
    dataset_version: str
    splits: dict[str, SplitEval]


class EvalReport(_Model):
    schema_: Literal["yoto.eval_report/1"] = Field(SCHEMA, alias="schema")
    task: str
    profile: str
    seed: int
    substeps: list[str]
    substep_arms: list[str]
    methods: dict[str, MethodEval]
    figures: dict[str, str] = Field(default_factory=dict, description="name -> PNG file in the report folder")
    videos: list[str] = Field(default_factory=list)
    markdown: str | None = None
    html: str | None = None
    timings: dict = Field(default_factory=dict, description="wall seconds (not saved: they vary)")

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def split(self, key: str, split: str) -> SplitEval | None:
        m = self.methods.get(key)
        return None if m is None else m.splits.get(split)

    def save(self, out_dir: str | Path) -> Path:
        return atomic_write_text(Path(out_dir) / REPORT_FILE,
                                 self.model_dump_json(by_alias=True, indent=1, exclude={"timings"}))

    @classmethod
    def load(cls, path: str | Path) -> "EvalReport":
        return cls.model_validate(_read(path, REPORT_FILE, SCHEMA))


class SummaryRow(_Model):
    method: str
    per_task: dict[str, float | None] = Field(description="task -> in-distribution success rate (None: not run)")
    average: float | None
    ood_per_task: dict[str, float | None] = Field(default_factory=dict)
    ood_average: float | None = None


class SummaryReport(_Model):
    schema_: Literal["yoto.eval_summary/1"] = Field(SUMMARY_SCHEMA, alias="schema")
    tasks: list[str]
    rows: list[SummaryRow]
    figures: dict[str, str] = Field(default_factory=dict)
    markdown: str | None = None
    html: str | None = None

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def save(self, out_dir: str | Path) -> Path:
        return atomic_write_text(Path(out_dir) / SUMMARY_FILE, self.model_dump_json(by_alias=True, indent=1))

    @classmethod
    def load(cls, path: str | Path) -> "SummaryReport":
        return cls.model_validate(_read(path, SUMMARY_FILE, SUMMARY_SCHEMA))


def _read(path: str | Path, name: str, schema: str) -> dict:
    try:
        return read_stage_json(path, name, schema, "evaluation report")
    except ArtifactError as exc:
        raise EvaluationError(str(exc), reason="io") from exc


__all__ = ["EvalReport", "MethodEval", "SplitEval", "SubstepResult", "SummaryReport", "SummaryRow", "TrialFailure",
           "TrialResult", "REPORT_FILE", "SUMMARY_FILE"]

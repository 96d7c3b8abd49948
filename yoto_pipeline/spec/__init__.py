"""The task DSL: pydantic models, loading with precise errors, JSON Schema export."""
from .errors import SpecError, SpecIssue
from .kinds import KINDS, KindInfo
from .loader import (LoadedTask, canonical_hash, discover_task_files, load_task, load_workcell,
                     task_json_schema, workcell_json_schema)
from .models import HandKeypose, Predicate, Substep, TaskSpec, TeachingKeyframe
from .workcell import WorkcellSpec

__all__ = ["SpecError", "SpecIssue", "KINDS", "KindInfo", "LoadedTask", "canonical_hash",
           "discover_task_files", "load_task", "load_workcell", "task_json_schema",
           "workcell_json_schema", "HandKeypose", "Predicate", "Substep", "TaskSpec",
           "TeachingKeyframe", "WorkcellSpec"]

"""Load task and workcell files into validated models, reporting every problem with file and line."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from .errors import SpecError, SpecIssue
from .models import TaskSpec
from .semantics import semantic_problems
from .workcell import WorkcellSpec
from .yaml_lines import PathKey, format_path, line_for, load_yaml_with_lines

M = TypeVar("M", bound=BaseModel)
WORKCELL_FILE = "workcell.yaml"


def _data_path(data: Any, loc: tuple) -> PathKey:
    """Map a pydantic error location onto the YAML data, dropping union tags that are not keys."""
    out: list[str | int] = []
    node = data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and part in node:
            node = node[part]
            out.append(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
            out.append(part)
        elif i == len(loc) - 1:
            out.append(part)  # a missing field: point at its parent's line, name the field
        elif isinstance(node, dict) and isinstance(part, str) and any(
                isinstance(nxt, str) and nxt in node for nxt in loc[i + 1:i + 2]):
            continue  # a discriminated-union tag
        elif isinstance(part, str) and part.startswith(("function-", "tuple[", "list[", "dict[")):
            continue
        else:
            continue
    return tuple(out)


def _parse(model: type[M], data: Any, lines: dict[PathKey, int], file: Path) -> M:
    if not isinstance(data, dict):
        raise SpecError.single(file, f"expected a mapping at the top level, got {type(data).__name__}", line=1)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        issues = []
        for err in exc.errors():
            path = _data_path(data, tuple(err["loc"]))
            message = err["msg"]
            if err["type"] == "extra_forbidden":
                message = "unknown field (not part of the DSL; check the spelling)"
            elif err["type"] == "missing":
                message = "required field is missing"
            issues.append(SpecIssue(str(file), line_for(lines, path), format_path(path), message))
        raise SpecError(issues) from None


def canonical_hash(payload: Any) -> str:
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()


@dataclass(frozen=True)
class LoadedTask:
    spec: TaskSpec
    path: Path
    workcell: WorkcellSpec
    workcell_path: Path

    @property
    def name(self) -> str:
        return self.spec.name

    def section_hash(self, *sections: str) -> str:
        """Hash of exactly the named spec sections ('workcell' names the workcell file)."""
        payload = {}
        for section in sections:
            if section == "workcell":
                payload[section] = self.workcell.model_dump(mode="json")
            else:
                payload[section] = self.spec.model_dump(mode="json").get(section)
        return canonical_hash(payload)[:16]

    @property
    def spec_hash(self) -> str:
        return canonical_hash({"task": self.spec.model_dump(mode="json"),
                               "workcell": self.workcell.model_dump(mode="json")})[:16]


def load_workcell(path: str | Path) -> WorkcellSpec:
    file = Path(path)
    data, lines = load_yaml_with_lines(file)
    return _parse(WorkcellSpec, data, lines, file)


def load_task(path: str | Path) -> LoadedTask:
    file = Path(path)
    data, lines = load_yaml_with_lines(file)
    spec = _parse(TaskSpec, data, lines, file)
    problems = semantic_problems(spec, file.parent)
    if problems:
        raise SpecError([SpecIssue(str(file), line_for(lines, p), format_path(p), m) for p, m in problems])
    workcell_path = (file.parent / spec.workcell).resolve()
    if not workcell_path.is_file():
        raise SpecError.single(file, f"workcell file not found: {workcell_path}", "workcell",
                               line_for(lines, ("workcell",)))
    return LoadedTask(spec=spec, path=file.resolve(), workcell=load_workcell(workcell_path),
                      workcell_path=workcell_path)


def discover_task_files(directory: str | Path) -> list[Path]:
    """Every task YAML in a folder (the shared workcell file is not a task)."""
    folder = Path(directory)
    return sorted(p for p in folder.glob("*.yaml") if p.name != WORKCELL_FILE)


def task_json_schema() -> dict:
    schema = TaskSpec.model_json_schema()
    schema["$id"] = "https://yoto-pipeline/task.schema.json"
    schema["title"] = "YOTO bimanual task"
    return schema


def workcell_json_schema() -> dict:
    schema = WorkcellSpec.model_json_schema()
    schema["title"] = "YOTO workcell"
    return schema

"""Load task and workcell files into validated models, reporting every problem with file and line."""
from __future__ import annotations

import difflib
import hashlib
import json
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from .errors import SpecError, SpecIssue
from .models import Injection, TaskSpec
from .semantics import semantic_problems, workcell_problems
from .workcell import WorkcellSpec
from .yaml_lines import PathKey, format_path, line_for, load_yaml_with_lines

M = TypeVar("M", bound=BaseModel)
WORKCELL_FILE = "workcell.yaml"
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


_WRAPPER_TAGS = ("function-", "tuple[", "list[", "dict[", "json-or-python", "nullable[", "union[")


def _data_path(data: Any, loc: tuple) -> PathKey:
    """Map a pydantic error location onto the YAML data, dropping the parts that are not keys:
    discriminated-union tags (a predicate's type value), dict-key markers and wrapper tags."""
    out: list[str | int] = []
    node = data
    for i, part in enumerate(loc):
        if part == "[key]":
            continue  # the error is about the dict key itself, which is already in the path
        if isinstance(node, dict) and isinstance(part, str) and node.get("type") == part:
            continue  # a discriminated-union tag: the member chosen by the node's `type`
        if isinstance(node, dict) and part in node:
            node = node[part]
            out.append(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
            out.append(part)
        elif isinstance(part, str) and part.startswith(_WRAPPER_TAGS):
            continue
        elif i == len(loc) - 1:
            out.append(part)  # a missing field: point at its parent's line, name the field
            node = None
    return tuple(out)


def _unwrap(tp: Any) -> Any:
    """Strip Annotated[...] and Optional[...] from a type annotation."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
            continue
        if origin in (Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _union_member(tp: Any, tag: Any) -> Any:
    for member in get_args(tp):
        member = _unwrap(member)
        if isinstance(member, type) and issubclass(member, BaseModel) and "type" in member.model_fields:
            if tag in get_args(member.model_fields["type"].annotation):
                return member
    return None


def _model_at(model: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model class that validates the value at a pydantic location, or None."""
    tp: Any = model
    for part in loc:
        tp = _unwrap(tp)
        origin = get_origin(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if part not in tp.model_fields:
                return None
            tp = tp.model_fields[part].annotation
        elif origin is list and isinstance(part, int):
            tp = get_args(tp)[0]
        elif origin is tuple and isinstance(part, int):
            args = get_args(tp)
            tp = args[0] if len(args) == 2 and args[1] is Ellipsis else (args[part] if part < len(args) else None)
        elif origin is dict:
            tp = get_args(tp)[1]
        elif origin in (Union, types.UnionType):
            tp = _union_member(tp, part)
        else:
            return None
        if tp is None:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _message(model: type[BaseModel], err: dict) -> tuple[str, tuple]:
    """A message that says what was expected, and any extra location part it concerns."""
    kind, msg, ctx = err["type"], err["msg"], err.get("ctx") or {}
    if kind == "extra_forbidden":
        loc = tuple(err["loc"])
        parent = _model_at(model, loc[:-1])
        name = str(loc[-1])
        if parent is None:
            return f"unknown field {name!r} (not part of the DSL; check the spelling)", ()
        fields = list(parent.model_fields)
        close = difflib.get_close_matches(name, fields, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        return f"unknown field {name!r} (not part of the DSL); {hint}expected one of {fields}", ()
    if kind == "missing":
        return "required field is missing", ()
    if kind == "union_tag_invalid":
        expected = [t.strip().strip("'") for t in str(ctx.get("expected_tags", "")).split(",")]
        return f"unknown type {ctx.get('tag')!r}; expected one of {expected}", ("type",)
    if kind == "union_tag_not_found":
        return "required field is missing (it selects the kind of entry)", (str(ctx.get("discriminator", "type")).strip("'"),)
    if kind == "value_error" and msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if kind == "string_pattern_mismatch" and err["loc"] and err["loc"][-1] == "[key]":
        msg = f"key {err['input']!r}: {msg}"
    return msg, ()


def _parse(model: type[M], data: Any, lines: dict[PathKey, int], file: Path) -> M:
    if not isinstance(data, dict):
        raise SpecError.single(file, f"expected a mapping at the top level, got {type(data).__name__}", line=1)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        issues = []
        for err in exc.errors():
            message, extra = _message(model, err)
            path = _data_path(data, tuple(err["loc"])) + extra
            issues.append(SpecIssue(str(file), line_for(lines, path), format_path(path), message))
        raise SpecError(issues) from None


def canonical_hash(payload: Any) -> str:
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()


# sections added to the DSL after tasks were written, with their defaults (LoadedTask._spec_dump)
_OPTIONAL_SECTIONS = {"injection": Injection().model_dump(mode="json")}
# instance fields added after tasks were written, with their defaults (dropped from the dump likewise)
_OPTIONAL_INSTANCE_FIELDS = {"surface": "plain"}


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
        """Hash of exactly the named spec sections ('workcell' names the workcell file; 'placement.teach'
        and 'placement.valid_area' the teaching poses and the valid areas alone, without the grid)."""
        payload = {}
        dump = self._spec_dump()
        for section in sections:
            if section == "workcell":
                payload[section] = self.workcell.model_dump(mode="json")
            elif section in ("placement.teach", "placement.valid_area"):
                part = section.split(".", 1)[1]
                payload[section] = {name: getattr(p, part).model_dump(mode="json")
                                    for name, p in self.spec.placement.objects.items()}
            elif section in dump:
                payload[section] = dump[section]
            elif section not in _OPTIONAL_SECTIONS:
                payload[section] = None
        return canonical_hash(payload)[:16]

    def _spec_dump(self) -> dict:
        """The spec as JSON, without the optional sections a file leaves at their defaults: adding
        such a section to the DSL changes no existing task's hashes."""
        dump = self.spec.model_dump(mode="json")
        for section, default in _OPTIONAL_SECTIONS.items():
            if dump.get(section) == default:
                dump.pop(section)
        for obj in dump.get("objects", []):
            for inst in obj["instances"]:
                for key, default in _OPTIONAL_INSTANCE_FIELDS.items():
                    if inst.get(key) == default:
                        inst.pop(key)
        return dump

    @property
    def spec_hash(self) -> str:
        return canonical_hash({"task": self._spec_dump(),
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
    workcell_path = (file.parent / spec.workcell).resolve()
    if not workcell_path.is_file():
        problems.append((("workcell",), f"workcell file not found: {workcell_path}"))
    if problems:
        raise SpecError([SpecIssue(str(file), line_for(lines, p), format_path(p), m) for p, m in problems])
    workcell = load_workcell(workcell_path)
    problems = workcell_problems(spec, workcell)
    if problems:
        raise SpecError([SpecIssue(str(file), line_for(lines, p), format_path(p), m) for p, m in problems])
    return LoadedTask(spec=spec, path=file.resolve(), workcell=workcell, workcell_path=workcell_path)


def discover_task_files(directory: str | Path) -> list[Path]:
    """Every task YAML in a folder (the shared workcell file is not a task)."""
    folder = Path(directory)
    return sorted(p for p in folder.glob("*.yaml") if p.name != WORKCELL_FILE)


def task_json_schema() -> dict:
    schema = {"$schema": JSON_SCHEMA_DIALECT, **TaskSpec.model_json_schema()}
    schema["$id"] = "https://yoto-pipeline/task.schema.json"
    schema["title"] = "YOTO bimanual task"
    return schema


def workcell_json_schema() -> dict:
    schema = {"$schema": JSON_SCHEMA_DIALECT, **WorkcellSpec.model_json_schema()}
    schema["$id"] = "https://yoto-pipeline/workcell.schema.json"
    schema["title"] = "YOTO workcell"
    return schema

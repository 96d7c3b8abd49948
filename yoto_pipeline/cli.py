"""The `yoto` command line: validate task files, export the DSL's JSON Schema, list object kinds.

Subcommands live in one registry, COMMANDS; adding one is a decorated function in this module:

    def _configure_oracle(parser):                         # declares the arguments
        parser.add_argument("task")

    @command("oracle", "execute a task's teaching in simulation", _configure_oracle)
    def run_oracle(args) -> int:                           # returns the exit status
        ...

Heavy modules (mujoco, torch) are imported inside the run functions, so `yoto validate` stays fast.
Exit status: 0 success, 1 a spec or run problem, 2 a usage error (argparse).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence, TextIO

Runner = Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Runner


COMMANDS: dict[str, Command] = {}


def command(name: str, help: str, configure: Callable[[argparse.ArgumentParser], None] | None = None
            ) -> Callable[[Runner], Runner]:
    """Register `run` as the subcommand `name`; `configure` adds its arguments to its parser."""
    def register(run: Runner) -> Runner:
        if name in COMMANDS:
            raise ValueError(f"subcommand {name!r} is registered twice")
        COMMANDS[name] = Command(name, help, configure or (lambda parser: None), run)
        return run
    return register


def _out(stream: TextIO | None = None) -> TextIO:
    return stream if stream is not None else sys.stdout


# --------------------------------------------------------------------------- validate

def _configure_validate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="task YAML files (workcell.yaml is checked as a workcell file); a folder "
                             "means every task file in it")
    parser.add_argument("-q", "--quiet", action="store_true", help="print issues only, no per-file summary")


def _expand(paths: Sequence[str]) -> list[Path]:
    from .spec.loader import discover_task_files
    out: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            out.extend(discover_task_files(path))
        else:
            out.append(path)
    return out


@command("validate", "check task files: every issue as file:line: field.path: message; writes nothing",
         _configure_validate)
def run_validate(args: argparse.Namespace) -> int:
    from .spec.errors import SpecError
    from .spec.loader import WORKCELL_FILE, load_task, load_workcell
    out = _out()
    files = _expand(args.files)
    if not files:
        print("no task files found in " + ", ".join(args.files), file=out)
        return 1
    failed = 0
    for file in files:
        try:
            if file.name == WORKCELL_FILE:
                cell = load_workcell(file)
                summary = f"workcell {cell.name}, robot {cell.robot.name}"
            else:
                spec = load_task(file).spec
                summary = (f"task {spec.name}: {'sync' if spec.synchronous else 'async'}, "
                           f"{len(spec.objects)} object(s), {len(spec.substeps)} substeps, "
                           f"{len(spec.teaching.keyframes)} keyframes [{spec.motion_mask_string}], "
                           f"{spec.rollout_partition_count} rollouts, {spec.evaluation_trial_count} trials")
        except SpecError as exc:
            failed += 1
            for issue in exc.issues:
                print(issue, file=out)
            continue
        if not args.quiet:
            print(f"{file}: ok ({summary})", file=out)
    if len(files) > 1 and not args.quiet:
        print(f"{len(files) - failed} of {len(files)} files valid", file=out)
    return 1 if failed else 0


# --------------------------------------------------------------------------- schema

def _configure_schema(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", metavar="PATH", help="write to PATH (atomically) instead of stdout")
    parser.add_argument("--workcell", action="store_true", help="the workcell file's schema instead of the task's")


def write_atomic(path: Path, text: str) -> None:
    """Write into a temporary sibling, then rename: a failed write leaves the old file intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@command("schema", "print the JSON Schema (draft 2020-12) of the task DSL", _configure_schema)
def run_schema(args: argparse.Namespace) -> int:
    from .spec.loader import task_json_schema, workcell_json_schema
    schema = workcell_json_schema() if args.workcell else task_json_schema()
    text = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    if args.output:
        write_atomic(Path(args.output), text)
    else:
        _out().write(text)
    return 0


# --------------------------------------------------------------------------- kinds

def _configure_kinds(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def kinds_table() -> list[dict]:
    from .spec.kinds import KINDS
    return [{"kind": name, "shape": info.shape, "sizes_cm": list(info.size_labels), "frames": list(info.frames),
             "joints": list(info.joints), "params": dict(info.params), "description": info.description}
            for name, info in sorted(KINDS.items())]


def _format_table(rows: list[list[str]]) -> str:
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


@command("kinds", "list the object kinds: size layout, named frames, joints, parameters", _configure_kinds)
def run_kinds(args: argparse.Namespace) -> int:
    table = kinds_table()
    out = _out()
    if args.json:
        out.write(json.dumps(table, indent=2) + "\n")
        return 0
    rows = [["kind", "sizes (cm)", "frames", "joints", "params (defaults)"]]
    for k in table:
        rows.append([k["kind"], " x ".join(k["sizes_cm"]), ", ".join(k["frames"]), ", ".join(k["joints"]) or "-",
                     ", ".join(f"{p}={v:g}" for p, v in k["params"].items()) or "-"])
    out.write(_format_table(rows) + "\n\n")
    for k in table:
        out.write(f"{k['kind']}: {k['description']}\n")
    return 0


# --------------------------------------------------------------------------- entry point

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="yoto", description="YOTO bimanual pipeline: one teaching video "
                                     "to a trained dual-arm policy.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in COMMANDS.values():
        sp = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.configure(sp)
        sp.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args._run(args))


if __name__ == "__main__":
    sys.exit(main())

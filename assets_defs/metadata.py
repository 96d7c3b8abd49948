"""Generic metadata helpers for asset definitions (markdown tables, inline PNGs, code references)."""
import base64
import warnings
from pathlib import Path
from typing import Any

import dagster as dg

from typing import Iterable

from yoto_pipeline.spec import SpecError, SpecIssue
from yoto_pipeline.spec.yaml_lines import load_yaml_with_lines


def line_of(file: Path, *path: str) -> int | None:
    try:
        return load_yaml_with_lines(file)[1].get(tuple(path))
    except SpecError:
        return None



def _md_escape(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def centring_rows(centring: dict) -> list[dict[str, Any]]:
    """The injection's keypose centring windows (diagnostics["centring"]) as table rows."""
    return [{"substep": w["substep"], "arm": w["arm"], "keyframes": ", ".join(str(k + 1) for k in w["keyframes"]),
             "frame": w["frame"], "axis": w["axis"], "passes from mm": w["low_mm"], "to mm": w["high_mm"],
             "shift mm": w["shift_mm"]} for w in centring.get("windows", [])]


def repair_rows(centring: dict) -> list[dict[str, Any]]:
    """The injection's repair of a motion that failed as read (diagnostics["centring"]["repair"]) as a
    table row: what failed, and the nudge that made the replay pass (none where no nudge did)."""
    repair = centring.get("repair")
    if not repair:
        return []
    shift = repair.get("shift")
    return [{"failed as read": repair["failure"], "substep": repair["substep"], "replays": repair["replays"],
             "nudge": "none passed" if shift is None else
             f"{shift['arm']} keyframes {', '.join(str(k + 1) for k in shift['keyframes'])} "
             f"{shift['shift_mm']:+g} mm along {shift['frame']} {shift['axis']}"}]


def md_table(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return "_(none)_"
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_md_escape(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def md_png(png: bytes, alt: str) -> str:
    return f"![{alt}](data:image/png;base64,{base64.b64encode(png).decode('ascii')})"


def code_references(*refs: tuple[Path, int | None, str]) -> dict[str, dg.CodeReferencesMetadataValue]:
    """Code references metadata (shown as links on the asset page) to lines of the spec files."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dg.BetaWarning)  # code references are beta in Dagster 1.13
        return {"dagster/code_references": dg.CodeReferencesMetadataValue(code_references=[
            dg.LocalFileCodeReference(file_path=str(path), line_number=line, label=label)
            for path, line, label in refs])}


def issues_table(issues: Iterable[SpecIssue]) -> str:
    return md_table([{"file": Path(i.file).name, "line": i.line or "", "field": i.path or "(file)",
                      "problem": i.message} for i in issues])

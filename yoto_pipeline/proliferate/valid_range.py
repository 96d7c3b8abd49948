"""The objects' valid displacement ranges, measured by the auto-rollouts (paper Sec. IV-C2).

"The rational moving range of manipulated objects can be measured during the auto-rollout phase
incidentally": every grid position at which a rollout succeeded is a verified placement of that
object. An object's valid area is the bounding box of its verified positions, cut to the task
file's valid_area; a geometric transform may move the object anywhere inside it (and no farther
than the augmentation's translation ranges). Rotations about the table normal come from the
augmentation's yaw range (the grids rarely vary yaw); what they do to the arms' reach is checked
per rollout by augment.reach_limited_box.
"""
from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from ..artifacts import atomic_write_text
from ..spec.loader import LoadedTask
from . import ProliferationError

SCHEMA = "yoto.valid_ranges/1"
FILE = "valid_ranges.json"
Range = tuple[float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ObjectRange(_Model):
    object: str
    verified_xy: list[tuple[float, float]] = Field(description="grid positions with a successful rollout")
    failed_xy: list[tuple[float, float]] = Field(description="grid positions whose rollouts all failed")
    x: Range = Field(description="valid x of the object's origin (m): verified box cut to valid_area")
    y: Range
    yaw_deg: Range = Field(description="yaw offsets the augmentation may apply (spec augmentation.yaw_deg)")
    valid_area_x: Range
    valid_area_y: Range

    def displacement(self, xy: tuple[float, float], tx: Range, ty: Range) -> tuple[Range, Range]:
        """Translation ranges (dx, dy) that keep an object now at xy inside its valid box, within
        the augmentation's translation ranges tx, ty (empty ranges collapse to 0)."""
        def cut(lo: float, hi: float, t: Range) -> Range:
            a, b = max(lo, t[0]), min(hi, t[1])
            return (a, b) if a <= b else (0.0, 0.0)
        return (cut(self.x[0] - xy[0], self.x[1] - xy[0], tx), cut(self.y[0] - xy[1], self.y[1] - xy[1], ty))


class ValidRanges(_Model):
    schema_: str = Field(SCHEMA, alias="schema")
    task: str
    rollouts: int = Field(description="rollouts measured")
    successful: int
    objects: dict[str, ObjectRange]

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def save(self, out_dir: str | Path) -> Path:
        return atomic_write_text(Path(out_dir) / FILE, self.model_dump_json(by_alias=True, indent=1))

    @classmethod
    def load(cls, path: str | Path) -> "ValidRanges":
        p = Path(path)
        return cls.model_validate(json.loads((p / FILE if p.is_dir() else p).read_text()))


def measure_valid_ranges(task: LoadedTask, rollouts) -> ValidRanges:
    """Valid ranges from rollout results (RolloutResult, any number, successful or not)."""
    spec = task.spec
    rollouts = list(rollouts)
    good = [r for r in rollouts if r.success]
    if not good:
        raise ProliferationError(f"{task.path}: none of the {len(rollouts)} rollouts succeeded; no valid range "
                                 f"can be measured", task=spec.name, reason="no_successful_rollout")
    out = {}
    for o in spec.objects:
        place = spec.placement.objects[o.name]
        ok = sorted({(round(r.poses[o.name][0], 6), round(r.poses[o.name][1], 6)) for r in good})
        tried = {(round(r.poses[o.name][0], 6), round(r.poses[o.name][1], 6)) for r in rollouts}
        failed = sorted(tried - set(ok))
        xs, ys = [p[0] for p in ok], [p[1] for p in ok]
        va = place.valid_area
        x = (max(min(xs), va.x[0]), min(max(xs), va.x[1]))
        y = (max(min(ys), va.y[0]), min(max(ys), va.y[1]))
        out[o.name] = ObjectRange(object=o.name, verified_xy=ok, failed_xy=failed, x=x, y=y,
                                  yaw_deg=tuple(spec.augmentation.yaw_deg), valid_area_x=tuple(va.x),
                                  valid_area_y=tuple(va.y))
    return ValidRanges(task=spec.name, rollouts=len(rollouts), successful=len(good), objects=out)


__all__ = ["ObjectRange", "ValidRanges", "measure_valid_ranges", "FILE"]

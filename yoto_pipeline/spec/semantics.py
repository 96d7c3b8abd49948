"""Cross-field rules of a task spec; each broken rule becomes one issue with its own field path."""
from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import numpy as np

from .kinds import KINDS
from .models import (AllPredicate, HandKeypose, NotPredicate, Predicate, TaskSpec)
from .yaml_lines import PathKey

if TYPE_CHECKING:
    from .workcell import WorkcellSpec

Problem = tuple[PathKey, str]

_CRON_FIELD = re.compile(r"^(\*|\d+(-\d+)?)(/\d+)?(,(\*|\d+(-\d+)?)(/\d+)?)*$")
_CRON_RANGES = [(0, 59), (0, 23), (1, 31), (1, 12), (0, 7)]


def cron_problem(expr: str) -> str | None:
    fields = expr.split()
    if len(fields) != 5:
        return f"expected 5 cron fields (minute hour day month weekday), got {len(fields)}"
    for value, (lo, hi), label in zip(fields, _CRON_RANGES, ("minute", "hour", "day", "month", "weekday")):
        if not _CRON_FIELD.match(value):
            return f"cron {label} field {value!r} is not of the form *, N, N-M, */S or a comma list"
        for number in re.findall(r"\d+", value.split("/")[0]):
            if not lo <= int(number) <= hi:
                return f"cron {label} value {number} outside {lo}-{hi}"
    return None


def frame_problem(spec: TaskSpec, ref: str) -> str | None:
    """None when ref names 'world', an object, or an object's frame ('drawer/handle')."""
    if ref == "world":
        return None
    name, _, frame = ref.partition("/")
    names = [o.name for o in spec.objects]
    if name not in names:
        return f"unknown reference {ref!r}; expected 'world' or one of the objects {names}"
    kind = spec.object(name).kind
    if "/" in ref and frame not in KINDS[kind].frames:
        return f"object {name!r} of kind {kind!r} has no frame {frame!r}; expected one of {list(KINDS[kind].frames)}"
    return None


# predicates about a whole object (its joints, its particles); the others also take "<object>/<frame>"
_WHOLE_OBJECT_PREDICATES = ("joint", "particles_in")


def _predicate_problems(spec: TaskSpec, pred: Predicate, path: PathKey) -> Iterator[Problem]:
    names = [o.name for o in spec.objects]
    if isinstance(pred, AllPredicate):
        for i, sub in enumerate(pred.of):
            yield from _predicate_problems(spec, sub, path + ("of", i))
        return
    if isinstance(pred, NotPredicate):
        yield from _predicate_problems(spec, pred.of, path + ("of",))
        return
    if pred.type in _WHOLE_OBJECT_PREDICATES or "/" not in pred.object:
        if pred.object not in names:
            framed = "" if pred.type in _WHOLE_OBJECT_PREDICATES else " or one of its frames ('<object>/<frame>')"
            yield path + ("object",), f"unknown object {pred.object!r}; expected one of {names}{framed}"
            return
    elif p := frame_problem(spec, pred.object):
        yield path + ("object",), p
        return
    kind = spec.object(pred.object.partition("/")[0]).kind
    if pred.type == "joint" and pred.joint not in KINDS[kind].joints:
        yield path + ("joint",), (f"object {pred.object!r} of kind {kind!r} has no joint {pred.joint!r}; "
                                  f"expected one of {list(KINDS[kind].joints)}")
    if pred.type == "in_region" and (p := frame_problem(spec, pred.ref)):
        yield path + ("ref",), p
    if pred.type == "near" and (p := frame_problem(spec, pred.to)):
        yield path + ("to",), p
    if pred.type == "particles_in":
        if "particles" not in KINDS[kind].params:
            yield path + ("object",), f"object {pred.object!r} of kind {kind!r} holds no particles"
        if pred.container not in names:
            yield path + ("container",), f"unknown container {pred.container!r}; expected one of {names}"


def _keypose_problems(spec: TaskSpec, pose: HandKeypose, path: PathKey) -> Iterator[Problem]:
    if p := frame_problem(spec, pose.ref):
        yield path + ("ref",), p
    approach, jaw = np.asarray(pose.approach, float), np.asarray(pose.jaw, float)
    if np.linalg.norm(approach) < 1e-9:
        yield path + ("approach",), "approach must be a non-zero vector"
    elif np.linalg.norm(jaw) < 1e-9:
        yield path + ("jaw",), "jaw must be a non-zero vector"
    elif np.linalg.norm(np.cross(approach / np.linalg.norm(approach), jaw / np.linalg.norm(jaw))) < 1e-6:
        yield path + ("jaw",), "jaw must not be parallel to approach (it sets the fingers' opening axis)"


def semantic_problems(spec: TaskSpec, spec_dir: Path | None = None) -> list[Problem]:
    out: list[Problem] = []
    names = [o.name for o in spec.objects]

    seen: set[str] = set()
    for i, obj in enumerate(spec.objects):
        base = ("objects", i)
        if obj.name in seen:
            out.append((base + ("name",), f"duplicate object name {obj.name!r}"))
        seen.add(obj.name)
        info = KINDS[obj.kind]
        categories = [inst.category for inst in obj.instances]
        for j, inst in enumerate(obj.instances):
            ipath = base + ("instances", j)
            if categories.index(inst.category) != j:
                out.append((ipath + ("category",), f"duplicate category {inst.category!r} in object {obj.name!r}"))
            if len(inst.size_cm) != len(info.size_labels):
                out.append((ipath + ("size_cm",),
                            f"kind {obj.kind!r} takes {len(info.size_labels)} sizes "
                            f"({' x '.join(info.size_labels)}, cm), got {len(inst.size_cm)}"))
            for key in inst.params:
                if key not in info.params:
                    out.append((ipath + ("params", key),
                                f"kind {obj.kind!r} has no parameter {key!r}; expected one of {sorted(info.params)}"))
        for j, cat in enumerate(obj.held_out):
            if cat not in categories:
                out.append((base + ("held_out", j), f"held-out instance {cat!r} does not exist; expected one of {categories}"))
        if obj.held_out and set(obj.held_out) >= set(categories):
            out.append((base + ("held_out",), "every instance is held out; at least one must remain for training"))
        if obj.teaching_instance is not None and obj.teaching_instance not in categories:
            out.append((base + ("teaching_instance",),
                        f"teaching instance {obj.teaching_instance!r} does not exist; expected one of {categories}"))
        teacher = obj.teaching_instance or categories[0]
        if teacher in obj.held_out:
            where = base + (("teaching_instance",) if obj.teaching_instance is not None
                            else ("held_out", obj.held_out.index(teacher)))
            out.append((where, f"instance {teacher!r} is both the teaching instance and held out; the one "
                               f"teaching must use a training instance"))

    for name, place in spec.placement.objects.items():
        ppath = ("placement", "objects", name)
        if name not in names:
            out.append((ppath, f"placement for unknown object {name!r}; expected one of {names}"))
            continue
        if not place.valid_area.contains(place.teach.xy):
            out.append((ppath + ("teach", "xy"),
                        f"teaching position {list(place.teach.xy)} lies outside the valid area "
                        f"x={list(place.valid_area.x)}, y={list(place.valid_area.y)}"))
        shift = spec.augmentation.translation_m
        for j, pose in enumerate(place.grid):
            if not place.valid_area.contains(pose.xy):
                out.append((ppath + ("grid", j, "xy"),
                            f"grid position {list(pose.xy)} lies outside the valid area "
                            f"x={list(place.valid_area.x)}, y={list(place.valid_area.y)}"))
            elif not all(place.valid_area.contains((pose.xy[0] + dx, pose.xy[1] + dy))
                         for dx in shift.x for dy in shift.y):
                reach_x = [round(pose.xy[0] + d, 6) for d in shift.x]
                reach_y = [round(pose.xy[1] + d, 6) for d in shift.y]
                out.append((ppath + ("grid", j, "xy"),
                            f"grid position {list(pose.xy)} shifted by the augmentation translation reaches "
                            f"x={reach_x}, y={reach_y}, outside the valid area "
                            f"x={list(place.valid_area.x)}, y={list(place.valid_area.y)}"))
    for name in names:
        if name not in spec.placement.objects:
            out.append((("placement", "objects"), f"object {name!r} has no placement"))

    keyframes = spec.teaching.keyframes
    if spec.keyframes.count != len(keyframes):
        out.append((("keyframes", "count"),
                    f"expected count {spec.keyframes.count} but the teaching has {len(keyframes)} keyframes"))
    last_t = -1.0
    for k, kf in enumerate(keyframes):
        kpath = ("teaching", "keyframes", k)
        if kf.t <= last_t:
            out.append((kpath + ("t",), f"keyframe times must increase; {kf.t} follows {last_t}"))
        last_t = kf.t
        if spec.synchronous and kf.arms != "LR":
            out.append((kpath, f"synchronous task: every keyframe moves both hands, keyframe {k + 1} moves {kf.arms}"))
        if not spec.synchronous and kf.arms == "LR":
            out.append((kpath, f"asynchronous task: keyframe {k + 1} moves both hands; one arm holds while the other moves"))
        for arm in ("L", "R"):
            pose = getattr(kf, arm)
            if pose is not None:
                out.extend(_keypose_problems(spec, pose, kpath + (arm,)))

    previous_end = 0
    for i, sub in enumerate(spec.substeps):
        spath = ("substeps", i)
        if sub.object not in names:
            out.append((spath + ("object",), f"unknown object {sub.object!r}; expected one of {names}"))
        if sub.end_keyframe <= previous_end:
            out.append((spath + ("end_keyframe",),
                        f"substeps must end at increasing keyframes; {sub.end_keyframe} is not after the "
                        f"previous substep's end keyframe {previous_end}"))
        elif sub.end_keyframe > len(keyframes):
            out.append((spath + ("end_keyframe",),
                        f"keyframe {sub.end_keyframe} does not exist; the teaching has {len(keyframes)}"))
        else:
            moved = keyframes[sub.end_keyframe - 1].arms
            if not set(sub.arm) <= set(moved):
                out.append((spath + ("arm",),
                            f"substep arm {sub.arm} does not move at its end keyframe {sub.end_keyframe} (moves {moved})"))
        previous_end = max(previous_end, sub.end_keyframe)
        out.extend(_predicate_problems(spec, sub.success, spath + ("success",)))
    if spec.substeps and spec.substeps[-1].end_keyframe != len(keyframes) and previous_end <= len(keyframes):
        out.append((("substeps", len(spec.substeps) - 1, "end_keyframe"),
                    f"the last substep must end at the last keyframe ({len(keyframes)})"))

    centring = spec.injection.centre_keyposes
    if centring is not None and centring.substeps is not None:
        sub_names = [s.name for s in spec.substeps]
        for j, name in enumerate(centring.substeps):
            if name not in sub_names:
                out.append((("injection", "centre_keyposes", "substeps", j),
                            f"unknown substep {name!r}; expected one of {sub_names}"))

    if p := cron_problem(spec.schedule.cron):
        out.append((("schedule", "cron"), p))

    if spec.demonstration is not None and spec_dir is not None:
        for field in ("left_video", "right_video", "calibration"):
            rel = getattr(spec.demonstration, field)
            if not (spec_dir / rel).is_file():
                out.append((("demonstration", field), f"file not found: {spec_dir / rel}"))
    return out


def workcell_problems(spec: TaskSpec, workcell: "WorkcellSpec") -> list[Problem]:
    """Rules that relate a task to its workcell: every valid area lies on the table top."""
    out: list[Problem] = []
    half_x, half_y = workcell.table.size_m[0] / 2, workcell.table.size_m[1] / 2
    for name, place in spec.placement.objects.items():
        area = place.valid_area
        if area.x[0] < -half_x or area.x[1] > half_x or area.y[0] < -half_y or area.y[1] > half_y:
            out.append((("placement", "objects", name, "valid_area"),
                        f"valid area x={list(area.x)}, y={list(area.y)} leaves the table top "
                        f"x=[{-half_x}, {half_x}], y=[{-half_y}, {half_y}] of workcell {workcell.name!r}"))
    return out

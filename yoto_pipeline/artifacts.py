"""Run outputs: the folder layout under $YOTO_RUNS, atomic writes, and the writers of the first stages.

Layout: ``$YOTO_RUNS/<task>/<asset>/<file>`` (default root ``./runs``). Every write goes into a
temporary sibling first and is renamed over the target with ``os.replace``, so a failed or killed
run leaves the previous version of each file intact.

Each stage function takes its inputs (a LoadedTask or an upstream artifact folder) and a RunLayout,
writes its files, and returns a plain result object; the orchestrator only turns that result into
metadata. STAGE_VERSIONS is bumped by hand whenever a stage's output changes for the same spec.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import shutil
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .spec.loader import LoadedTask
from .spec.models import AllPredicate, NotPredicate, Predicate, TaskSpec
from .spec.workcell import WorkcellSpec

RUNS_ENV = "YOTO_RUNS"
DEFAULT_RUNS = "runs"
SPEC_SCHEMA = "yoto.task_spec/1"

# Version of each stage's library code; part of the stage's code_version together with the hash
# of exactly the spec sections it reads (STAGE_SECTIONS; None = the whole spec and workcell).
STAGE_VERSIONS: dict[str, str] = {"task_spec": "1", "workcell": "1", "raw_video": "1", "hand_tracks": "5",
                                   "keyframes": "7", "injected_motion": "4", "rollouts": "3", "augmented_dataset": "2",
                                   "checkpoint": "2", "eval_report": "3"}
# the demonstration happens at the teaching placement: the rollout grid is not part of it
_DEMO_SECTIONS = ("workcell", "objects", "placement.teach", "teaching", "demonstration")
STAGE_SECTIONS: dict[str, tuple[str, ...] | None] = {
    "task_spec": None,
    "workcell": ("workcell", "objects", "placement.teach"),
    "raw_video": _DEMO_SECTIONS,
    "hand_tracks": _DEMO_SECTIONS,
    "keyframes": _DEMO_SECTIONS + ("synchronous", "substeps", "keyframes"),
    # reads the keyframes' data plus the scene and the substeps it scores
    "injected_motion": ("workcell", "objects", "synchronous", "substeps", "keyframes", "injection"),
    # not the placement grid: a partition key names its grid point, so appending a point adds
    # partitions and leaves the existing ones in sync (grid points are append-only)
    "rollouts": ("workcell", "objects", "synchronous", "substeps"),
    "augmented_dataset": ("workcell", "objects", "placement.valid_area", "augmentation", "training"),
    "checkpoint": ("training",),
    "eval_report": ("workcell", "objects", "placement", "substeps", "evaluation", "training"),
}


class ArtifactError(RuntimeError):
    """A run output that cannot be written or read back; the message names the path."""


# --------------------------------------------------------------------------- layout

def runs_root(root: str | os.PathLike | None = None) -> Path:
    """The runs folder: the argument, else $YOTO_RUNS, else ./runs (absolute)."""
    chosen = root if root not in (None, "") else (os.environ.get(RUNS_ENV) or DEFAULT_RUNS)
    return Path(chosen).expanduser().resolve()


@dataclass(frozen=True)
class RunLayout:
    """Where one task's assets write: root/<task>/<asset>/."""
    root: Path
    task: str

    @classmethod
    def for_task(cls, task: str, root: str | os.PathLike | None = None) -> "RunLayout":
        return cls(runs_root(root), task)

    @property
    def task_dir(self) -> Path:
        return self.root / self.task

    def asset_dir(self, asset: str, create: bool = True) -> Path:
        path = self.task_dir / asset
        if create:
            try:
                path.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ArtifactError(f"{path}: cannot create the asset folder: {exc.strerror}") from exc
        return path

    def path(self, asset: str, name: str, create: bool = True) -> Path:
        return self.asset_dir(asset, create) / name


# --------------------------------------------------------------------------- atomic writes

def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write data to path through a temporary sibling and os.replace; returns the path."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise ArtifactError(f"{target}: cannot create a temporary file beside it: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise ArtifactError(f"{target}: write failed: {exc.strerror}") from exc
        raise
    return target


def temp_sibling(target: str | os.PathLike) -> Path:
    """A fresh temporary folder beside target (".<name>.partial-<pid>-<uid>"), to build it in."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.parent / f".{target.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    return tmp


def publish_dir(tmp: str | os.PathLike, target: str | os.PathLike) -> None:
    """Replace the folder target by tmp (renames); the previous target survives until the new one
    is in place, and is put back if the rename fails."""
    tmp, target = Path(tmp), Path(target)
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        target.rename(old)
    try:
        tmp.rename(target)
    except BaseException:
        if old is not None:
            old.rename(target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, two-space indent, no NaN, trailing newline."""
    try:
        return json.dumps(obj, sort_keys=True, indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise ArtifactError(f"value cannot be written as strict JSON: {exc}") from exc


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, to_json(obj))


def atomic_write_png(path: str | os.PathLike, image: np.ndarray | bytes) -> Path:
    """A PNG from encoded bytes or from an RGB uint8 / gray uint8 / gray uint16 array."""
    if isinstance(image, (bytes, bytearray)):
        if not bytes(image[:8]) == b"\x89PNG\r\n\x1a\n":
            raise ArtifactError(f"{path}: the bytes given are not a PNG")
        return atomic_write_bytes(path, bytes(image))
    from .world.render import png_bytes
    return atomic_write_bytes(path, png_bytes(image))


def read_json(path: str | os.PathLike) -> Any:
    file = Path(path)
    try:
        return json.loads(file.read_text())
    except FileNotFoundError as exc:
        raise ArtifactError(f"{file}: not found; materialize the upstream asset first") from exc
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{file}: cannot be read as JSON: {exc}") from exc


def read_stage_json(path: str | os.PathLike, default_name: str, schema: str, what: str) -> dict:
    """The JSON of one stage result (a file, or a folder holding default_name), checked to be of schema."""
    p = Path(path)
    file = p / default_name if p.is_dir() else p
    try:
        data = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{file}: cannot read the {what} ({exc})") from exc
    if not isinstance(data, dict) or data.get("schema") != schema:
        raise ArtifactError(f"{file}: not a {schema} file")
    return data


# --------------------------------------------------------------------------- code versions

def stage_code_version(task: LoadedTask, stage: str) -> str:
    """Library version + stage version + hash of the spec sections the stage reads."""
    if stage not in STAGE_VERSIONS:
        raise ArtifactError(f"unknown stage {stage!r}; expected one of {sorted(STAGE_VERSIONS)}")
    sections = STAGE_SECTIONS[stage]
    digest = task.spec_hash if sections is None else task.section_hash(*sections)
    return f"{__version__}.{stage}{STAGE_VERSIONS[stage]}-{digest}"


# --------------------------------------------------------------------------- rollout partitions

def rollout_partition_keys(spec: TaskSpec) -> list[str]:
    """One key per auto-rollout: every combination of the objects' grid positions times every
    combination of their instances (Table II counts every instance; the OOD study drops the held-out
    ones at training time, not here). The key names the grid index
    of each object and the instance categories, e.g. 'g0-1__wood_block-soda_can'. The rollout
    folders runs/<task>/rollouts/<key>/ use the same keys."""
    grids = [range(len(spec.placement.objects[o.name].grid)) for o in spec.objects]
    cats = [[i.category for i in o.instances] for o in spec.objects]
    keys = []
    for g in itertools.product(*grids):
        for c in itertools.product(*cats):
            keys.append("g" + "-".join(str(i) for i in g) + "__" + "-".join(c))
    return keys


# --------------------------------------------------------------------------- stage: task_spec

def describe_predicate(pred: Predicate) -> str:
    """Short human-readable form of a success predicate, e.g. 'all(lifted(can>=0.05m), grasped(can,R))'."""
    if isinstance(pred, AllPredicate):
        return "all(" + ", ".join(describe_predicate(p) for p in pred.of) + ")"
    if isinstance(pred, NotPredicate):
        return f"not({describe_predicate(pred.of)})"
    t = pred.type
    if t == "joint":
        bounds = " ".join(x for x in (f">={pred.min:g}" if pred.min is not None else "",
                                       f"<={pred.max:g}" if pred.max is not None else "") if x)
        return f"joint({pred.object}/{pred.joint} {bounds}{' rel' if pred.relative else ''})"
    if t == "in_region":
        return f"in_region({pred.object} in {pred.ref} {list(pred.min)}..{list(pred.max)})"
    if t == "lifted":
        return f"lifted({pred.object}>={pred.min_height_m:g}m)"
    if t == "near":
        return f"near({pred.object}, {pred.to} <={pred.max_distance_m:g}m {pred.axes})"
    if t == "particles_in":
        return f"particles_in({pred.object} -> {pred.container} >={pred.min_fraction:g})"
    if t in ("grasped", "contact"):
        return f"{t}({pred.object},{pred.arm})"
    if t == "still":
        return f"still({pred.object} <={pred.max_translation_m:g}m <={pred.max_rotation_deg:g}deg)"
    if t == "orientation":
        return f"orientation({pred.object} {list(pred.axis)}->{list(pred.target)} <={pred.tolerance_deg:g}deg)"
    return t


@dataclass(frozen=True)
class TaskSpecArtifact:
    path: Path
    spec_hash: str
    counts: dict[str, int]
    motion_mask: list[tuple[int, int]]
    substeps: list[dict[str, Any]]
    partitions: list[str]


def write_task_spec(task: LoadedTask, layout: RunLayout) -> TaskSpecArtifact:
    """Write the validated, normalized spec (defaults filled in) with its workcell as spec.json."""
    spec = task.spec
    if layout.task != spec.name:
        raise ArtifactError(f"{task.path}: layout is for task {layout.task!r} but the spec is {spec.name!r}")
    payload = {
        "schema": SPEC_SCHEMA,
        "name": spec.name,
        "spec_hash": task.spec_hash,
        "source_file": str(task.path),
        "workcell_file": str(task.workcell_path),
        "task": spec.model_dump(mode="json"),
        "workcell": task.workcell.model_dump(mode="json"),
    }
    path = atomic_write_json(layout.path("task_spec", "spec.json"), payload)
    partitions = rollout_partition_keys(spec)
    substeps = [{"index": i + 1, "name": s.name, "arm": s.arm, "object": s.object,
                 "end_keyframe": s.end_keyframe, "success": describe_predicate(s.success)}
                for i, s in enumerate(spec.substeps)]
    counts = {
        "objects": len(spec.objects),
        "instances": sum(len(o.instances) for o in spec.objects),
        "held_out_instances": sum(len(o.held_out) for o in spec.objects),
        "substeps": len(spec.substeps),
        "keyframes": len(spec.teaching.keyframes),
        "rollout_partitions": len(partitions),
    }
    return TaskSpecArtifact(path, task.spec_hash, counts, spec.motion_mask, substeps, partitions)


def read_task_spec(layout: RunLayout) -> LoadedTask:
    """The LoadedTask that the task_spec stage wrote (what downstream stages start from)."""
    file = layout.path("task_spec", "spec.json", create=False)
    data = read_json(file)
    if not isinstance(data, dict) or data.get("schema") != SPEC_SCHEMA:
        raise ArtifactError(f"{file}: not a {SPEC_SCHEMA} file; rematerialize task_spec")
    try:
        spec = TaskSpec.model_validate(data["task"])
        cell = WorkcellSpec.model_validate(data["workcell"])
        task = LoadedTask(spec=spec, path=Path(data["source_file"]), workcell=cell,
                          workcell_path=Path(data["workcell_file"]))
    except (KeyError, ValueError) as exc:
        raise ArtifactError(f"{file}: the stored spec no longer validates ({exc}); rematerialize task_spec") from exc
    if task.spec_hash != data.get("spec_hash"):
        raise ArtifactError(f"{file}: stored spec_hash {data.get('spec_hash')} does not match its content "
                            f"({task.spec_hash}); rematerialize task_spec")
    return task


# --------------------------------------------------------------------------- stage: workcell

def step_rate(model, data, *, sim_seconds: float | None = None, wall_seconds: float | None = None) -> dict:
    """Step the physics either for sim_seconds of simulated time or for wall_seconds of wall time;
    returns steps, wall time, steps/s and the real-time factor. Mutates data."""
    import mujoco
    if (sim_seconds is None) == (wall_seconds is None):
        raise ValueError("give exactly one of sim_seconds and wall_seconds")
    dt = float(model.opt.timestep)
    steps = 0
    start = time.perf_counter()
    if sim_seconds is not None:
        n = max(1, int(round(sim_seconds / dt)))
        for _ in range(n):
            mujoco.mj_step(model, data)
        steps = n
    else:
        while time.perf_counter() - start < wall_seconds:
            for _ in range(50):
                mujoco.mj_step(model, data)
            steps += 50
    wall = time.perf_counter() - start
    rate = steps / wall if wall > 0 else float("inf")
    return {"steps": steps, "wall_s": wall, "steps_per_s": rate, "realtime_factor": rate * dt}


@dataclass(frozen=True)
class WorkcellArtifact:
    mjcf: Path
    preview_left: Path
    preview_right: Path
    summary_path: Path
    preview_png: bytes = field(repr=False)
    thumbnail_png: bytes = field(repr=False)
    stats: dict[str, Any] = field(default_factory=dict)
    speed: dict[str, float] = field(default_factory=dict)


def write_workcell(task: LoadedTask, layout: RunLayout, speed_wall_s: float = 1.0,
                   thumbnail_width: int = 320) -> WorkcellArtifact:
    """Build the scene at the teaching placement, write its MJCF, left/right preview PNGs and a
    summary JSON, and time idle physics (arms holding home) for speed_wall_s seconds of wall time.
    The result also carries a left-camera thumbnail PNG (thumbnail_width wide) for display."""
    from .world.render import SceneRenderer, png_bytes
    from .world.scene import build_scene

    scene = build_scene(task)
    model = scene.model
    data = scene.make_data()
    with SceneRenderer.for_scene(scene) as renderer:
        left = renderer.rgb(data, "left")
        right = renderer.rgb(data, "right")
    left_png = png_bytes(left)
    mjcf = atomic_write_text(layout.path("workcell", "scene.xml"), scene.xml)
    p_left = atomic_write_bytes(layout.path("workcell", "preview_left.png"), left_png)
    p_right = atomic_write_bytes(layout.path("workcell", "preview_right.png"), png_bytes(right))
    speed = step_rate(model, data, wall_seconds=speed_wall_s) if speed_wall_s > 0 else {}
    stats: dict[str, Any] = {
        "nbody": int(model.nbody), "ngeom": int(model.ngeom), "njnt": int(model.njnt),
        "nq": int(model.nq), "nv": int(model.nv), "nu": int(model.nu),
        "timestep_s": float(model.opt.timestep),
        "image_size": [int(left.shape[1]), int(left.shape[0])],
        "mjcf_sha256": hashlib.sha256(scene.xml.encode()).hexdigest(),
        "instances": {name: inst.category for name, inst in scene.instances.items()},
        "placement": {name: {"xy": list(p.xy), "yaw_deg": p.yaw_deg} for name, p in scene.poses.items()},
    }
    # workcell.json holds only what the spec determines (same spec, same bytes); timings go to speed
    summary = atomic_write_json(layout.path("workcell", "workcell.json"), stats)
    return WorkcellArtifact(mjcf, p_left, p_right, summary, left_png, png_bytes(left, thumbnail_width),
                            stats, speed)

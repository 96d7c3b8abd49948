"""Perception benchmark (issue 3): synthetic demonstrations of every task, scored against their
ground truth (groundtruth.json, read here and only here).

Per task: render the synthetic demo (or reuse one already in the work folder), observe the objects
in the first frame, track the hands, extract the keyframes; then report
- hand-centre 3D error, stereo-lifted and monocular-only (median / p95, mm), over the frames where
  the hand is visible in the left view and tracked;
- orientation error (median / p95, degrees) of the TCP-equivalent rotation;
- open/closed accuracy over the tracked frames;
- keyframe recall within +-2 frames, keyframe count and motion mask against the task file;
- object observation: distance of each object's observed box centre from its true centre (mm);
- tracking speed in frame pairs per second (wall clock, this machine);
- with --inject, the extracted keyframes injected into the arms and replayed in the sim at the
  teaching placement (substeps passed / total: what the pipeline's injected_motion check asks).

    .venv/bin/python benchmarks/perception.py [task files or folders] [--work DIR] [--json OUT]
                                              [--figures DIR] [--keyframes N] [--inject]

Default: every task in task_specs/; the work folder (default /tmp/yoto-bench-perception) keeps the
rendered demos so a rerun only re-tracks. A markdown table goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from yoto_pipeline.demo.ingest import load_raw_video  # noqa: E402
from yoto_pipeline.demo.synthetic import render_synthetic_demo  # noqa: E402
from yoto_pipeline.keyframes import KeyframeError, check_keyframes, extract_keyframes  # noqa: E402
from yoto_pipeline.keyframes.check import frame_recall  # noqa: E402
from yoto_pipeline.keyframes.figures import keyframes_figure  # noqa: E402
from yoto_pipeline.perception.objects import observe_objects  # noqa: E402
from yoto_pipeline.perception.segmentation import object_targets  # noqa: E402
from yoto_pipeline.perception.tracks import track_hands  # noqa: E402
from yoto_pipeline.spec import discover_task_files, load_task  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    rel = np.einsum("tji,tjk->tik", Ra, Rb)
    return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def _pct(values, q) -> float:
    v = np.asarray(values, float)
    return float(np.percentile(v, q)) if len(v) else float("nan")


def score(task, raw, objects, tracks, keyframes, gt: dict) -> dict:
    frames = gt["frames"]
    stereo, mono, ang, grip_ok = [], [], [], []
    for h in ("L", "R"):
        tr = tracks.hands[h]
        c = np.array([f["hands"][h]["center"] for f in frames], float)
        R = np.array([f["hands"][h]["rotation"] for f in frames], float)
        vis = np.array([bool(f["hands"][h].get("visible_left", True)) for f in frames])
        g = np.array([f["hands"][h]["grip"] == "closed" for f in frames], int)
        ok = vis & np.isfinite(tr.center_3d).all(axis=1)
        stereo += list(np.linalg.norm(tr.center_3d[ok] - c[ok], axis=1) * 1000)
        okm = vis & np.isfinite(tr.center_mono_3d).all(axis=1)
        mono += list(np.linalg.norm(tr.center_mono_3d[okm] - c[okm], axis=1) * 1000)
        okr = ok & np.isfinite(tr.rotation).all(axis=(1, 2))
        ang += list(_angle_deg(R[okr], tr.rotation[okr]))
        grip_ok += list(tr.grip[ok] == g[ok])
    truth = [k["frame"] for k in gt["keyframes"]]
    check = check_keyframes(keyframes, task) if keyframes is not None else None
    obj_err = {}
    first = frames[0].get("objects", {})
    for t in object_targets(task):
        if t.name in first and t.name in objects.objects:
            T = np.asarray(first[t.name], float)
            centre = T[:3, 3] + T[:3, 2] * t.height_m / 2
            obj_err[t.name] = round(float(np.linalg.norm(objects[t.name].center - centre) * 1000), 1)
    return {
        "task": task.name, "frames": int(raw.n_frames),
        "stereo_mm": [round(_pct(stereo, 50), 1), round(_pct(stereo, 95), 1)],
        "mono_mm": [round(_pct(mono, 50), 1), round(_pct(mono, 95), 1)],
        "rotation_deg": [round(_pct(ang, 50), 1), round(_pct(ang, 95), 1)],
        "grip_accuracy": round(float(np.mean(grip_ok)) if grip_ok else float("nan"), 3),
        "keyframe_recall_2": round(frame_recall(keyframes.frames, truth, 2), 3) if keyframes is not None else 0.0,
        "count": [keyframes.count if keyframes is not None else 0, task.spec.keyframes.count],
        "mask_equal": bool(check and check.mask_ok), "check_passed": bool(check and check.passed),
        "object_center_mm": obj_err,
        "dropouts": [list(d) for d in tracks.dropouts],
    }


def replay(task, keyframes) -> str:
    """'passed/total' substeps of the sim replay of the keyframes, with the first issue if any."""
    from yoto_pipeline.proliferate import ProliferationError
    from yoto_pipeline.proliferate.inject import inject
    try:
        motion = inject(task, keyframes, video=False, raise_on_failure=False)
    except ProliferationError as exc:  # a keyframe set the injection refuses outright
        return f"not injected: {exc}"
    out = f"{motion.substeps_passed}/{len(task.spec.substeps)}"
    return out + (f" ({motion.issues[0].describe()[:160]})" if motion.issues else "")


def run(paths: list[Path], work: Path, figures: Path | None, keyframes_limit: int | None,
        with_replay: bool = False) -> list[dict]:
    rows = []
    for path in paths:
        task = load_task(path)
        demo = work / task.name
        t0 = time.perf_counter()
        stamp = demo / "spec_hash.txt"
        if not (stamp.is_file() and stamp.read_text() == task.spec_hash):
            raw = render_synthetic_demo(task, demo, keyframes=keyframes_limit)
            stamp.write_text(task.spec_hash)
        raw = load_raw_video(demo)
        render_s = time.perf_counter() - t0
        objects = observe_objects(raw, task)
        t1 = time.perf_counter()
        tracks = track_hands(raw, "glove", objects)
        track_s = time.perf_counter() - t1
        try:
            kf, error = extract_keyframes(tracks, task, objects), None
        except KeyframeError as exc:  # e.g. a hand the tracker lost for the whole video
            kf, error = None, str(exc)
        gt = json.loads((demo / "groundtruth.json").read_text())
        row = score(task, raw, objects, tracks, kf, gt)
        row["error"] = error
        row["pairs_per_s"] = round(raw.n_frames / track_s, 1)
        row["render_s"] = round(render_s, 1)
        if with_replay and kf is not None:
            row["replay"] = replay(task, kf)
        rows.append(row)
        if figures is not None and kf is not None:
            figures.mkdir(parents=True, exist_ok=True)
            keyframes_figure(tracks, kf, figures / f"{task.name}_keyframes.png", calibration=raw.calibration)
        print(f"{task.name}: done ({raw.n_frames} frames, tracking {track_s:.1f} s)", file=sys.stderr, flush=True)
    return rows


def markdown(rows: list[dict]) -> str:
    head = ("| task | frames | stereo centre mm (med/p95) | mono centre mm (med/p95) | rotation deg (med/p95) "
            "| open/closed acc | keyframe recall +-2 | count (got/YAML) | mask equal | objects: centre error mm "
            "| frame pairs/s |")
    lines = [head, "|" + "|".join("---" for _ in range(11)) + "|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['frames']} | {r['stereo_mm'][0]} / {r['stereo_mm'][1]} | "
                     f"{r['mono_mm'][0]} / {r['mono_mm'][1]} | {r['rotation_deg'][0]} / {r['rotation_deg'][1]} | "
                     f"{r['grip_accuracy']} | {r['keyframe_recall_2']} | {r['count'][0]}/{r['count'][1]} | "
                     f"{'yes' if r['mask_equal'] else 'NO'} | "
                     f"{', '.join(f'{k} {v}' for k, v in r['object_center_mm'].items())} | {r['pairs_per_s']} |")
    for r in rows:
        if r.get("error"):
            lines.append(f"\n{r['task']}: keyframes not extracted: {r['error']}")
        if r.get("replay"):
            lines.append(f"\n{r['task']}: replay from the video's keyframes, substeps passed {r['replay']}")
        if r.get("dropouts"):
            lines.append(f"\n{r['task']}: tracking dropouts {r['dropouts']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", help="task files or folders (default task_specs/)")
    ap.add_argument("--work", default="/tmp/yoto-bench-perception", help="folder for the rendered demos")
    ap.add_argument("--json", help="also write the rows as JSON here")
    ap.add_argument("--figures", help="write each task's Fig. 5 PNG into this folder")
    ap.add_argument("--keyframes", type=int, help="render only the first N keyframes (quick runs)")
    ap.add_argument("--inject", action="store_true", help="also inject the extracted keyframes and replay them")
    args = ap.parse_args(argv)
    paths: list[Path] = []
    for p in args.paths or [str(ROOT / "task_specs")]:
        path = Path(p)
        paths += discover_task_files(path) if path.is_dir() else [path]
    rows = run(paths, Path(args.work), Path(args.figures) if args.figures else None, args.keyframes, args.inject)
    print(markdown(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

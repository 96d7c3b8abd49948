"""Assets of the video stages: raw_video -> hand_tracks -> keyframes (+ the keyframe check).

Thin bodies: each reads the spec its upstream wrote, calls one yoto_pipeline.stages.video
function and turns the summary into metadata.
"""
import dagster as dg

from yoto_pipeline.artifacts import ArtifactError, stage_code_version
from yoto_pipeline.demo import DemoError
from yoto_pipeline.keyframes import KeyframeError
from yoto_pipeline.perception import PerceptionError
from yoto_pipeline.spec import LoadedTask
from yoto_pipeline.stages import video

from .common import AUTOMATION, current_spec, output_version, stage_failure
from .metadata import code_references, line_of, md_png, md_table
from .resources import RunsResource

STAGE_ERRORS = (ArtifactError, DemoError, PerceptionError, KeyframeError)


def raw_video_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, "raw_video"]), group_name=name, automation_condition=AUTOMATION,
        code_version=stage_code_version(task, "raw_video"),
        description="The binocular demonstration: the recorded left/right videos the YAML names, validated, or "
                    "a synthetic gloved-hands rendering of its teaching (640x480 mp4 pair, calibration JSON, "
                    "ground-truth sidecar for benchmarks only).",
        metadata=code_references((file, line_of(file, "teaching"), f"teaching in {file.name}")),
        kinds={"mp4"}, pool="simulation",
    )
    def _raw_video(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, "raw_video")
        last = [0]

        def progress(i: int, n: int) -> None:
            if i - last[0] >= max(1, n // 10) or i == n:
                last[0] = i
                context.log.info(f"rendered {i}/{n} frames")
        try:
            s = video.raw_video(spec, runs.layout(name), progress=progress)
        except STAGE_ERRORS as exc:
            raise stage_failure(exc) from None
        return dg.MaterializeResult(data_version=output_version(s.folder), metadata={
            "folder": dg.MetadataValue.path(str(s.folder)), "source": s.source,
            "frames": dg.MetadataValue.int(s.n_frames), "fps": dg.MetadataValue.float(s.fps),
            "image_size": f"{s.width}x{s.height}", "wall_s": dg.MetadataValue.float(round(s.wall_s, 1))})

    return _raw_video


def hand_tracks_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name = task.name

    @dg.asset(
        key=dg.AssetKey([name, "hand_tracks"]), deps=[dg.AssetKey([name, "raw_video"])], group_name=name,
        automation_condition=AUTOMATION,
        code_version=stage_code_version(task, "hand_tracks"),
        description="Per frame and hand: 2D glove keypoints, the stereo-lifted centre, the Alg. 1 orientation, "
                    "open/closed from contact; plus the objects observed in the first frame (stereo cloud, "
                    "table plane by RANSAC, DBSCAN clusters assigned to the spec's objects).",
        kinds={"zarr"},
    )
    def _hand_tracks(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, "hand_tracks")
        try:
            s = video.hand_tracks(spec, runs.layout(name))
        except STAGE_ERRORS as exc:
            raise stage_failure(exc) from None
        for hand, a, b in s.dropouts:
            context.log.warning(f"hand {hand} not tracked in frames {a}-{b}")
        return dg.MaterializeResult(data_version=output_version(s.store, s.objects_file), metadata={
            "store": dg.MetadataValue.path(str(s.store)), "objects_file": dg.MetadataValue.path(str(s.objects_file)),
            "frames": dg.MetadataValue.int(s.n_frames),
            "per_hand": dg.MetadataValue.md(md_table([{"hand": h, **v} for h, v in s.per_hand.items()])),
            "dropouts": dg.MetadataValue.json([list(d) for d in s.dropouts]),
            "objects": dg.MetadataValue.json(s.objects),
            "frame_pairs_per_s": dg.MetadataValue.float(round(s.frame_pairs_per_s, 1))})

    return _hand_tracks


def keyframes_asset(task: LoadedTask) -> dg.AssetsDefinition:
    name, file = task.name, task.path

    @dg.asset(
        key=dg.AssetKey([name, "keyframes"]), deps=[dg.AssetKey([name, "hand_tracks"])], group_name=name,
        automation_condition=AUTOMATION,
        code_version=stage_code_version(task, "keyframes"),
        description="Keyframes extracted from the hand tracks (grip changes, hand-speed minima, densification for "
                    "synchronous tasks): keyposes per arm with time stamps and tied objects, and the motion mask.",
        metadata=code_references((file, line_of(file, "keyframes"), f"expected keyframes in {file.name}"),
                                 (file, line_of(file, "substeps"), f"substeps (motion mask) in {file.name}")),
        kinds={"json"},
    )
    def _keyframes(context: dg.AssetExecutionContext, runs: RunsResource) -> dg.MaterializeResult:
        spec = current_spec(task, "keyframes")
        try:
            s = video.keyframes(spec, runs.layout(name))
        except STAGE_ERRORS as exc:
            raise stage_failure(exc) from None
        summary = s.keyframes.summary()
        return dg.MaterializeResult(data_version=output_version(s.file), metadata={
            "file": dg.MetadataValue.path(str(s.file)), "count": dg.MetadataValue.int(s.keyframes.count),
            "motion_mask": summary["motion_mask"],
            "keyframes": dg.MetadataValue.md(md_table([
                {"k": i + 1, "frame": f, "t_s": t, "arms": a, "sources": src, "tied": tied}
                for i, (f, t, a, src, tied) in enumerate(zip(summary["frames"], summary["times_s"],
                                                             summary["motion_mask"].split(), summary["sources"],
                                                             summary["tied_objects"]))])),
            "figure": dg.MetadataValue.md(md_png(s.figure_png, f"{name}: Fig. 5")),
            "figure_file": dg.MetadataValue.path(str(s.figure))})

    return _keyframes


def keyframes_check(task: LoadedTask) -> dg.AssetChecksDefinition:
    name = task.name

    @dg.asset_check(asset=dg.AssetKey([name, "keyframes"]), name="count_and_mask_match_yaml", blocking=True,
                    description="The derived keyframe count and motion mask equal the YAML's.")
    def _check(runs: RunsResource) -> dg.AssetCheckResult:
        try:
            kf = video.load_keyframes(runs.layout(name))
        except KeyframeError as exc:
            return dg.AssetCheckResult(passed=False, metadata={"error": str(exc)})
        from yoto_pipeline.keyframes import check_keyframes
        c = check_keyframes(kf, task)
        return dg.AssetCheckResult(
            passed=c.passed, severity=dg.AssetCheckSeverity.ERROR,
            metadata={"expected_count": c.expected_count, "derived_count": c.derived_count,
                      "expected_mask": " ".join("".join(a for a, m in zip("LR", k) if m) for k in c.expected_mask),
                      "derived_mask": kf.motion_mask_string, "problems": dg.MetadataValue.json(c.problems)})

    return _check


def video_assets(task: LoadedTask) -> list[dg.AssetsDefinition]:
    return [raw_video_asset(task), hand_tracks_asset(task), keyframes_asset(task)]


def video_checks(task: LoadedTask) -> list[dg.AssetChecksDefinition]:
    return [keyframes_check(task)]

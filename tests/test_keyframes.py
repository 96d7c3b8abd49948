"""Keyframe extraction on hand tracks that move as the demo renderer moves the teacher's hands
(tests/keyframe_tracks.py: the teaching played by demo.timeline, plus tracker-like errors), the
asset check, the JSON asset and the Fig. 5 picture.

The teaching (frames of arrival, arms) is used here only as the answer to score against.
"""
import io
import json
from pathlib import Path

import numpy as np
import pytest

from keyframe_tracks import TrackNoise, recall_within, synthetic_tracks
from yoto_pipeline.keyframes import (ExtractionConfig, KeyframeError, Keyframes, check_keyframes,
                                     extract_keyframes)
from yoto_pipeline.keyframes.figures import keyframes_figure
from yoto_pipeline.motion.keyposes import ref_object
from yoto_pipeline.perception.objects import ObjectObservation, ObservedObject
from yoto_pipeline.perception.segmentation import object_targets
from yoto_pipeline.perception.tracks import HandTrack, HandTracks
from yoto_pipeline.spec import discover_task_files, load_task
from yoto_pipeline.world.camera import calibration

ROOT = Path(__file__).resolve().parents[1]
TASKS = discover_task_files(ROOT / "task_specs") + [ROOT / "tests" / "fixtures" / "pick_box.yaml"]
TRACKER = TrackNoise(position_m=0.0005, depth_m=0.0005, rotation_deg=1.5)   # the glove tracker's jitter
HARSH = TrackNoise(position_m=0.001, depth_m=0.0015, rotation_deg=2.0)      # 2-3x that


def box_observation(task) -> ObjectObservation:
    """Object clouds as a perfect segmenter would give them: points on each object's expected box
    (the spec's sizes at the teaching placement)."""
    objects = {}
    for t in object_targets(task):
        u, v, w = np.meshgrid(np.linspace(-0.5, 0.5, 9), np.linspace(-0.5, 0.5, 9), np.linspace(0, 1, 7))
        local = np.column_stack([u.ravel() * t.footprint_m[0], v.ravel() * t.footprint_m[1], w.ravel() * t.height_m])
        surface = (np.abs(u.ravel()) == 0.5) | (np.abs(v.ravel()) == 0.5) | (w.ravel() == 1)
        c, s = np.cos(np.radians(t.yaw_deg)), np.sin(np.radians(t.yaw_deg))
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        pts = local[surface] @ R.T + np.array([*t.xy, 0.0])
        objects[t.name] = ObservedObject(t.name, pts, np.ones_like(pts))
    T = calibration(task.workcell.camera).T_world_camera
    return ObjectObservation(task.name, 0, "test-boxes", objects, np.zeros((1, 3)), np.zeros((1, 3)),
                             np.array([0, 0, 1.0, 0]), T)


@pytest.fixture(scope="module")
def loaded():
    return {p.stem: load_task(p) for p in TASKS}


@pytest.mark.parametrize("path", TASKS, ids=[p.stem for p in TASKS])
def test_count_mask_and_timing_match_the_teaching(path, loaded):
    task = loaded[path.stem]
    tracks, timeline = synthetic_tracks(task, seed=0, noise=TRACKER)
    kf = extract_keyframes(tracks, task, box_observation(task))
    check = check_keyframes(kf, task)
    assert check.passed, check.describe() + f"\nfound {kf.frames}\ntruth {timeline.keyframe_frames}"
    # arrivals from the minimum-jerk fit: at most one keyframe of a task more than two frames off
    assert recall_within(kf.frames, timeline.keyframe_frames, 2) >= 0.9, (kf.frames, timeline.keyframe_frames)
    # the motion mask comes from which hand moves: async keyframes move exactly one arm
    if not task.spec.synchronous:
        assert all(len(k.arms) == 1 for k in kf.keyframes)
    # keyposes are where the hands stopped, up to the tracks' errors (their drift alone is ~5 mm;
    # pick_box's six keyposes have a median of 8.2 mm, three of them 10-11 mm in the drift)
    errs = []
    for k, tk in zip(kf.keyframes, timeline.keyframes):
        for arm, target in tk.targets.items():
            err = np.linalg.norm(np.asarray(k.poses[arm].position) - target.pose[:3, 3])
            assert err < 0.02, f"{task.name} keyframe {k.index + 1} arm {arm}: keypose {err * 1000:.0f} mm off"
            errs.append(err)
    assert np.median(errs) < 0.0085, np.median(errs)


def test_exact_tracks_give_exact_frames(loaded):
    """Without tracking errors the keyframes land on the arrivals: all but one or two within two
    frames, most within one (the smoothed speed falls a frame late after short motions)."""
    quiet = TrackNoise(0, 0, 0, 0, 0, 0, 0, (1, 1), 0, 0)
    hits = hits1 = total = 0
    for name, task in loaded.items():
        tracks, timeline = synthetic_tracks(task, seed=0, noise=quiet)
        kf = extract_keyframes(tracks, task)
        assert check_keyframes(kf, task).passed, (name, kf.frames, timeline.keyframe_frames)
        hits += recall_within(kf.frames, timeline.keyframe_frames, 2) * len(timeline.keyframe_frames)
        hits1 += recall_within(kf.frames, timeline.keyframe_frames, 1) * len(timeline.keyframe_frames)
        total += len(timeline.keyframe_frames)
    assert hits / total >= 0.97 and hits1 / total >= 0.8, (hits / total, hits1 / total)


def test_robust_to_harsher_tracking_errors(loaded):
    """At 2-3x the tracker's jitter (plus glitches, gaps, late and flickering grip states) most
    tasks still come out exactly right and keyframes stay on time."""
    ok = total = 0
    recalls = []
    for name, task in loaded.items():
        for seed in (1, 2):
            tracks, timeline = synthetic_tracks(task, seed=seed, noise=HARSH)
            kf = extract_keyframes(tracks, task)
            ok += check_keyframes(kf, task).passed
            total += 1
            recalls.append(recall_within(kf.frames, timeline.keyframe_frames, 2))
    assert ok / total >= 0.8, f"{ok}/{total} exact"
    assert np.mean(recalls) >= 0.9, np.mean(recalls)


def test_tied_objects_follow_the_teaching_references(loaded):
    """The nearest object, with grasped objects carried and placed ones resting on their support,
    is the object the teaching's keypose refers to (pull drawer: all ten)."""
    agree = total = 0
    for name in ("pull_drawer", "reorient_pen", "pick_box"):
        task = loaded[name]
        tracks, _ = synthetic_tracks(task, seed=0, noise=TRACKER)
        kf = extract_keyframes(tracks, task, box_observation(task))
        for k, tk in zip(kf.keyframes, task.spec.teaching.keyframes):
            for arm in k.arms:
                ref = ref_object(getattr(tk, arm).ref)
                if ref is None:
                    continue
                total += 1
                agree += k.poses[arm].tied_object == ref
                if name == "pull_drawer":
                    assert k.poses[arm].tied_object == ref, (k.index + 1, arm, k.poses[arm].tied_object, ref)
    assert agree / total >= 0.9, f"{agree}/{total}"


def _still_tracks(n: int, fps: float = 20.0) -> HandTracks:
    hands = {}
    for h, y in (("L", 0.2), ("R", -0.2)):
        tr = HandTrack.empty(n)
        tr.center_3d[:] = (0.0, y, 0.15)
        tr.rotation[:] = np.eye(3)
        tr.detected[:] = True
        hands[h] = tr
    return HandTracks(fps=fps, n_frames=n, hands=hands, dropouts=[])


def _move(track: HandTrack, f0: int, f1: int, delta) -> None:
    """Minimum-jerk move of the centre by delta over frames [f0, f1], holding after."""
    tau = np.clip((np.arange(len(track.center_3d)) - f0) / (f1 - f0), 0, 1)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    track.center_3d[:] = track.center_3d[0] + s[:, None] * np.asarray(delta)


def test_grip_change_without_motion_is_a_keyframe_and_during_a_pause_is_absorbed(loaded):
    task = loaded["pick_box"]  # asynchronous
    tracks = _still_tracks(120)
    _move(tracks["L"], 10, 30, (0.1, 0.0, 0.0))   # L arrives at frame 30 ...
    tracks["L"].grip[34:] = 1                    # ... and closes 4 frames later (absorbed)
    tracks["R"].grip[80:] = 1                    # R closes without moving: its own keyframe
    kf = extract_keyframes(tracks, task)
    assert kf.frames == [30, 80] and kf.motion_mask_string == "L R"
    assert kf.keyframes[0].sources == ["pause", "grip"] and kf.keyframes[0].poses["L"].grip == "closed"
    assert kf.keyframes[1].sources == ["grip"] and kf.keyframes[1].poses["R"].grip == "closed"
    assert kf.keyframes[1].poses["L"].grip == "closed" and not kf.keyframes[1].poses["L"].moved


def test_synchronous_far_apart_keyframes_are_densified(loaded):
    task = loaded["flip_basket"]  # synchronous
    tracks = _still_tracks(160)
    for h in ("L", "R"):
        tr = tracks[h]
        start = tr.center_3d[0].copy()
        _move(tr, 5, 25, (0.05, 0.0, 0.0))                        # keyframe 1 at frame 25
        tau = np.clip((np.arange(160) - 45) / 60, 0, 1)
        s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
        tr.center_3d[45:] = start + np.array([0.05, 0.0, 0.0]) + s[45:, None] * np.array([0.0, 0.0, 0.55])
    kf = extract_keyframes(tracks, task)
    assert [k.sources for k in kf.keyframes] == [["pause"], ["densified"], ["pause"]]
    assert kf.motion_mask_string == "LR LR LR"
    mid = kf.keyframes[1].poses["L"].position
    assert 0.2 < mid[2] - 0.15 < 0.35, mid  # about half way up the 55 cm path
    off = extract_keyframes(tracks, task, config=ExtractionConfig(densify=False))
    assert off.count == 2


def test_synchronous_jump_of_one_hand_while_the_other_stays_still_is_no_keyframe(loaded):
    task = loaded["uncover_lid"]  # synchronous
    tracks = _still_tracks(140)
    for h in ("L", "R"):
        _move(tracks[h], 10, 30, (0.0, 0.0, -0.08))            # both hands: keyframe at 30
    tau = np.clip((np.arange(140) - 60) / 8, 0, 1)
    jump = (tau ** 3 * (10 - 15 * tau + 6 * tau ** 2))[:, None] * np.array([0.015, 0.012, 0.0])
    tracks["L"].center_3d[:] = tracks["L"].center_3d + jump    # L alone: 2 cm in 8 frames at 60-68
    kf = extract_keyframes(tracks, task)
    assert kf.frames == [30], kf.frames
    tracks["R"].center_3d[:] = tracks["R"].center_3d + jump    # both hands do it: a keyframe
    both = extract_keyframes(tracks, task)
    assert both.frames[0] == 30 and len(both.frames) == 2 and abs(both.frames[1] - 68) <= 2, both.frames


def test_keyposes_in_camera_frame_match_world(loaded):
    task = loaded["pull_drawer"]
    obs = box_observation(task)
    tracks, _ = synthetic_tracks(task, seed=0, noise=TRACKER)
    kf = extract_keyframes(tracks, task, obs)
    T = obs.T_world_camera
    for k in kf.keyframes:
        for arm, p in k.poses.items():
            world = T[:3, :3] @ np.asarray(p.position_camera) + T[:3, 3]
            np.testing.assert_allclose(world, p.position, atol=1e-6)
            np.testing.assert_allclose(T[:3, :3] @ np.asarray(p.rotation_camera), p.rotation, atol=1e-6)
            R = np.asarray(p.rotation)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    # without an observation there is no camera pose: no camera-frame keyposes, no tied objects
    bare = extract_keyframes(tracks, task)
    assert all(p.position_camera is None and p.tied_object is None for k in bare.keyframes for p in k.poses.values())
    assert bare.frames == kf.frames


def test_json_roundtrip_and_errors(loaded, tmp_path):
    task = loaded["pull_drawer"]
    tracks, _ = synthetic_tracks(task, seed=0, noise=TRACKER)
    kf = extract_keyframes(tracks, task, box_observation(task))
    path = kf.save(tmp_path / "keyframes.json")
    back = Keyframes.load(path)
    assert back == kf and back.motion_mask == task.spec.motion_mask
    assert [i for i, _ in back.arm_keyposes("L")] == [k for k, m in enumerate(task.spec.motion_mask) if m[0]]
    data = json.loads(path.read_text())
    data["keyframes"][3]["frame"] = data["keyframes"][2]["frame"]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(KeyframeError, match=r"bad.json.*keyframe 3 at frame \d+ is not after keyframe 2"):
        Keyframes.load(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text(json.dumps({"schema": "something/else"}))
    with pytest.raises(KeyframeError, match="other.json.*schema"):
        Keyframes.load(tmp_path / "other.json")
    with pytest.raises(KeyframeError, match="missing.json"):
        Keyframes.load(tmp_path / "missing.json")


def test_check_reports_count_and_first_mask_difference(loaded):
    task = loaded["pull_drawer"]
    tracks, _ = synthetic_tracks(task, seed=0, noise=TRACKER)
    kf = extract_keyframes(tracks, task)
    assert check_keyframes(kf, task).passed
    data = kf.model_dump(by_alias=True)
    data["keyframes"] = data["keyframes"][:2] + data["keyframes"][3:]
    for i, k in enumerate(data["keyframes"]):
        k["index"] = i
    short = Keyframes.model_validate(data)
    res = check_keyframes(short, task)
    assert not res.passed and not res.count_ok and not res.mask_ok
    assert "derived 9 keyframes" in res.describe() and "says 10" in res.describe()
    assert "first at keyframe 3" in res.describe()
    assert res.metadata()["derived_mask"] == "R R R L L L L L R"


def test_missing_hand_is_an_error_that_names_it(loaded):
    task = loaded["pull_drawer"]
    tracks = _still_tracks(50)
    tracks["R"].center_3d[:] = np.nan
    with pytest.raises(KeyframeError, match=r"hand R.*tracked in 0 of 50 frames"):
        extract_keyframes(tracks, task)
    del tracks.hands["R"]
    with pytest.raises(KeyframeError, match="no hand R"):
        extract_keyframes(tracks, task)
    with pytest.raises(KeyframeError, match="no keyframe found"):
        extract_keyframes(_still_tracks(50), task)


def test_figure_png(loaded, tmp_path):
    import matplotlib.image as mpimg

    task = loaded["pull_drawer"]
    tracks, _ = synthetic_tracks(task, seed=0, noise=TRACKER)
    for tr in tracks.hands.values():  # image positions of the fingertips, as the tracker gives them
        tr.keypoints_2d[:, 1:] = np.array([320.0, 240.0]) + 400 * tr.center_3d[:, None, :2]
    kf = extract_keyframes(tracks, task)
    data = keyframes_figure(tracks, kf, tmp_path / "fig.png", calibration=calibration(task.workcell.camera))
    img = mpimg.imread(io.BytesIO(data), format="png")
    assert img.shape[0] > 400 and img.shape[1] > 1200
    assert (tmp_path / "fig.png").read_bytes() == data
    assert img[..., :3].std() > 0.05  # not blank


def test_arrival_of_a_slow_move_with_jitter_at_the_end_comes_from_the_minimum_jerk_fit():
    """A 2 s minimum-jerk move whose speed tail sits below the arrival threshold for frames, and
    the tracker's jitter as the fingers close at arrival: the threshold crossing is off by several
    frames, the fit to the whole move within one."""
    from yoto_pipeline.keyframes.extract import (ExtractionConfig, hand_motion, motion_segments,
                                                 refine_arrivals)
    fps, n, start, end = 20.0, 120, 30, 70
    rng = np.random.default_rng(0)
    t = np.arange(n)
    tau = np.clip((t - start) / (end - start), 0, 1)
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    pos = np.outer(s, [0.12, 0.05, -0.04]) + [0.1, 0.2, 0.1] + rng.normal(0, 0.0006, (n, 3))
    pos[end:end + 8] += rng.normal(0, 0.006, (8, 3))      # the fingers closing shift the centre
    track = HandTrack.empty(n)
    track.center_3d[:] = pos
    track.rotation[:] = np.eye(3)
    track.detected[:] = True
    cfg = ExtractionConfig()
    m = hand_motion(track, fps, "R", cfg)
    seg = motion_segments(m.activity, fps, cfg, movers=[m])
    assert len(seg) == 1 and abs(seg[0].end - end) >= 3, seg
    fitted = refine_arrivals(seg, [m], n, fps, cfg)
    assert len(fitted) == 1 and abs(fitted[0].end - end) <= 1 and abs(fitted[0].start - start) <= 1, fitted


def test_release_arrival_is_fitted_before_the_fingers_open():
    """A move that ends in a release: as the fingers open the fitted reach grows and the fitted
    centre slides on 20 mm along the move although the hand is still (the tracker's: 5-20 mm). The
    arrival fit stops where the opening sets in (the reach growing by 1 cm or more, fast), so the
    arrival stays on its frame; fitted over the opening as well, it comes out late."""
    from yoto_pipeline.keyframes.extract import (ExtractionConfig, hand_motion, motion_segments,
                                                 refine_arrivals)
    fps, n, start, end = 20.0, 120, 30, 60
    rng = np.random.default_rng(1)
    t = np.arange(n)

    def ramp(t0, t1):
        tau = np.clip((t - t0) / (t1 - t0), 0, 1)
        return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)

    opening = ramp(end + 1, end + 9)
    move = np.array([0.15, -0.05, -0.06])
    # the real case: the centre shifts on along the move as the fingers open (pour_water's releases)
    pos = (np.outer(ramp(start, end), move) + np.outer(opening, 0.02 * move / np.linalg.norm(move))
           + [0.1, 0.2, 0.2] + rng.normal(0, 0.0005, (n, 3)))
    track = HandTrack.empty(n)
    track.center_3d[:] = pos
    track.rotation[:] = np.eye(3)
    track.detected[:] = True
    track.articulation[:] = np.column_stack([0.03 + 0.05 * opening, np.full(n, 0.05), np.full(n, 0.8)])
    track.articulation[:, 0] += rng.normal(0, 0.001, n)
    cfg = ExtractionConfig()
    m = hand_motion(track, fps, "R", cfg)
    assert m.opening is not None and m.opening[end + 2:end + 8].all() and not m.opening[:end].any()
    seg = motion_segments(m.activity, fps, cfg, movers=[m])
    assert len(seg) == 1, seg
    fitted = refine_arrivals(seg, [m], n, fps, cfg)
    assert abs(fitted[0].end - end) <= 1, fitted
    track.articulation[:] = np.nan             # the same track without its articulation: no cut
    blind = hand_motion(track, fps, "R", cfg)
    assert blind.opening is None
    assert refine_arrivals(seg, [blind], n, fps, cfg)[0].end - end >= 3


def _recorded_movers(fixture: str, fps: float, cfg):
    """Both hands' HandMotion from tracks recorded from the tracker (tests/fixtures), and their joint
    activity, as extract_keyframes derives them for a move of both hands."""
    from yoto_pipeline.keyframes.extract import hand_motion, joint_activity
    rec = np.load(ROOT / "tests" / "fixtures" / fixture)
    movers = []
    for hand in ("L", "R"):
        track = HandTrack.empty(len(rec[f"{hand}_center_3d"]))
        for key in ("center_3d", "rotation", "keypoints_3d", "grip", "articulation", "detected"):
            setattr(track, key, rec[f"{hand}_{key}"].astype(getattr(track, key).dtype))
        movers.append(hand_motion(track, fps, hand, cfg))
    return movers, joint_activity(movers)


def _recorded_move(fixture: str, fps: float, cfg, lo: int, truth: int):
    """_recorded_movers, their frame count and the one move of both hands whose span holds the truth's
    arrival (frames of the fixture; lo is its first frame in the demonstration)."""
    from yoto_pipeline.keyframes.extract import motion_segments
    movers, joint = _recorded_movers(fixture, fps, cfg)
    seg = [m for m in motion_segments(joint, fps, cfg, movers=movers, together=True) if m.start < truth - lo < m.end + 5]
    assert len(seg) == 1, seg
    return movers, len(movers[0].valid), seg


def test_a_hand_hidden_before_the_arrival_does_not_time_it():
    """flip_basket's tracks around its keyframe 2 (frames 40-110 of the synthetic demonstration,
    recorded from the tracker; the truth's arrival is frame 80): both hands carry the basket, the
    right one goes behind it mid-move, its last frames in view 20-40 mm off, then only its wrist is
    seen. The arrival is fitted on the hand observed there; with the hidden hand's frames in the fit
    as well it came 3 frames late."""
    from dataclasses import replace as _replace

    from yoto_pipeline.keyframes.extract import ExtractionConfig, refine_arrivals
    fps, lo, truth = 20.0, 40, 80
    cfg = ExtractionConfig()
    movers, n, seg = _recorded_move("flip_basket_hidden_hand_tracks.npz", fps, cfg, lo, truth)
    assert not movers[1].observed[seg[0].end - 6:seg[0].end + 6].any()
    fitted = refine_arrivals(seg, movers, n, fps, cfg)
    assert abs(fitted[0].end + lo - truth) <= 1, fitted
    # the hidden hand's rotation swings too: it times the arrival only without the minimum turn
    every = refine_arrivals(seg, movers, n, fps, _replace(cfg, arrival_observed_fraction=0.0, arrival_min_turn_deg=0.0))
    assert every[0].end + lo - truth >= 3, every


def test_a_tracker_swing_of_the_rotation_does_not_time_a_translation():
    """flip_basket's tracks around its keyframe 9 (frames 236-300 of the synthetic demonstration,
    recorded from the tracker; the truth's arrival is frame 268): both hands set the turned-over
    basket down 19 mm without turning it. As the hands come to rest the left hand's fitted rotation
    swings by 3.3 deg (markers hiding and reappearing), ten times its jitter. A turn that small is
    no move of the hand, so only the positions time the arrival; fitted to the swing as well, the
    arrival comes 2 frames late here (3 in the whole video, whose jitter estimates differ)."""
    from dataclasses import replace as _replace

    from yoto_pipeline.keyframes.extract import ExtractionConfig, refine_arrivals
    fps, lo, truth = 20.0, 236, 268
    cfg = ExtractionConfig()
    movers, n, seg = _recorded_move("flip_basket_setdown_tracks.npz", fps, cfg, lo, truth)
    fitted = refine_arrivals(seg, movers, n, fps, cfg)
    assert abs(fitted[0].end + lo - truth) <= 1, fitted
    every = refine_arrivals(seg, movers, n, fps, _replace(cfg, arrival_min_turn_deg=0.0))
    assert every[0].end + lo - truth >= 2, every


def test_a_move_the_hands_time_differently_keeps_its_crossing():
    """uncover_lid's tracks around its keyframe 9 (frames 230-310 of the synthetic demonstration,
    recorded from the tracker; the truth's arrival is frame 280): both hands set the lid down 7 mm.
    The left hand's own minimum-jerk fit ends 8 frames early, the right's 3 late, and a joint fit of
    both 5 late; with the hands disagreeing, the activity's crossing (on the frame) stands. The
    other two moves of the stretch, where the hands agree, keep their fitted ends."""
    from dataclasses import replace as _replace

    from yoto_pipeline.keyframes.extract import ExtractionConfig, motion_segments, refine_arrivals
    fps, lo, truth = 20.0, 230, 280
    cfg = ExtractionConfig()
    movers, joint = _recorded_movers("uncover_lid_set_down_tracks.npz", fps, cfg)
    n = len(movers[0].valid)
    seg = motion_segments(joint, fps, cfg, movers=movers, together=True)
    k = next(i for i, m in enumerate(seg) if m.start < truth - lo < m.end + 5)
    own = [refine_arrivals(seg, [m], n, fps, cfg)[k].end + lo - truth for m in movers]
    assert max(own) - min(own) > 5, own
    fitted = refine_arrivals(seg, movers, n, fps, cfg)
    assert fitted[k] == seg[k] and abs(seg[k].end + lo - truth) <= 1, fitted
    joint_fit = refine_arrivals(seg, movers, n, fps, _replace(cfg, arrival_agreement_s=10.0))
    assert joint_fit[k].end + lo - truth >= 3, joint_fit
    agreed = [i for i in range(len(seg)) if i != k]
    assert agreed and all(fitted[i] == joint_fit[i] for i in agreed)

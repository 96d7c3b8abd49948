"""The mediapipe backend (optional extra). The conversion of a HandLandmarkerResult into detections
and the error without the extra run everywhere; the real HandLandmarker needs the extra and a
model file and is skipped (with the reason) without them."""
from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest

from yoto_pipeline.perception import PerceptionError, make_backend
from yoto_pipeline.perception.mediapipe_backend import (LANDMARKS, MODEL_ENV, detections_from_result,
                                                        mediapipe_available)

NO_EXTRA = "mediapipe is an optional extra (pip install 'yoto-pipeline[mediapipe]'); not installed here"


def _hand(label, score, x0, y0):
    lms = [SimpleNamespace(x=x0 + 0.01 * i, y=y0 + 0.005 * i, z=0.0) for i in range(21)]
    return lms, [SimpleNamespace(category_name=label, score=score, index=0)]


def _result(*hands):
    return SimpleNamespace(hand_landmarks=[h[0] for h in hands], handedness=[h[1] for h in hands])


def test_detections_from_result_maps_landmarks_and_handedness():
    res = _result(_hand("Left", 0.9, 0.2, 0.3), _hand("Right", 0.8, 0.6, 0.3))
    dets = detections_from_result(res, 640, 480)
    assert set(dets) == {"L", "R"}
    kp = dets["L"].keypoints
    for j, i in enumerate(LANDMARKS):  # wrist and the five fingertips, glove.MARKERS order
        assert kp[j] == pytest.approx([(0.2 + 0.01 * i) * 640, (0.3 + 0.005 * i) * 480])
    assert dets["R"].chirality_score == pytest.approx(0.8)
    assert np.all(dets["L"].confidence == pytest.approx(0.9))
    swapped = detections_from_result(res, 640, 480, swap_handedness=True)
    assert swapped["R"].keypoints == pytest.approx(kp)


def test_same_label_twice_and_out_of_image_keypoints():
    res = _result(_hand("Right", 0.7, 0.1, 0.1), _hand("Right", 0.95, 0.5, 0.5))
    dets = detections_from_result(res, 640, 480)
    assert dets["R"].chirality_score == pytest.approx(0.95)
    assert dets["L"].chirality_score == pytest.approx(0.3)  # the less confident takes the other hand
    edge = _result(_hand("Left", 0.9, 0.95, 0.2))           # fingertips run off the right edge
    d = detections_from_result(edge, 640, 480)["L"]
    assert d.seen[0] and not d.seen[-1] and d.confidence[-1] == 0.0


def test_malformed_results_name_the_frame():
    bad = SimpleNamespace(hand_landmarks=[[SimpleNamespace(x=0.1, y=0.1)] * 21], handedness=[])
    with pytest.raises(PerceptionError, match=r"\[frame 12\] mediapipe returned 1 landmark sets but 0"):
        detections_from_result(bad, 640, 480, frame=12)
    weird = _result(_hand("Both", 0.9, 0.2, 0.2))
    with pytest.raises(PerceptionError, match="neither Left nor Right"):
        detections_from_result(weird, 640, 480, frame=3)


@pytest.mark.skipif(mediapipe_available(), reason="mediapipe is installed: the missing-extra error cannot occur")
def test_backend_without_the_extra_says_how_to_install():
    with pytest.raises(PerceptionError, match=r"pip install 'yoto-pipeline\[mediapipe\]'"):
        make_backend("mediapipe", model_path="hand_landmarker.task")


def test_backend_with_the_extra_needs_a_model_file(tmp_path):
    pytest.importorskip("mediapipe", reason=NO_EXTRA)
    with pytest.raises(PerceptionError, match="hand model file not found"):
        make_backend("mediapipe", model_path=tmp_path / "missing.task")


def test_backend_detects_a_hand_with_a_real_model():
    pytest.importorskip("mediapipe", reason=NO_EXTRA)
    model = os.environ.get(MODEL_ENV)
    if not model or not os.path.isfile(model):
        pytest.skip(f"set {MODEL_ENV} to a hand_landmarker.task file to run the real HandLandmarker")
    backend = make_backend("mediapipe", model_path=model)
    backend.reset()
    blank = np.full((480, 640, 3), 128, np.uint8)
    assert backend.detect(blank, 0, 0.0) == {}  # no hand in a grey image
    assert backend.match_right(blank, None, None, 0) is None

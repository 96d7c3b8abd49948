"""The glove-model fit that recovers hidden markers (perception/hand_fit.py)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yoto_pipeline.demo import glove
from yoto_pipeline.perception.hand_fit import HandFitConfig, _model, _models, fit_hand, layout


def _pose(seed: int):
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.uniform(-0.3, 0.3, 3) + [0, 0, 0.2]
    shape = glove.HandShape(rng.uniform(0.025, 0.07), rng.uniform(0.035, 0.06), rng.uniform(40, 60))
    return R, t, shape


@pytest.mark.parametrize("hand", ["L", "R"])
def test_layout_matches_the_renderers_marker_layout(hand):
    for seed in range(5):
        _, _, shape = _pose(seed)
        s = np.array([shape.reach, shape.spread, np.radians(shape.alpha_deg)])
        np.testing.assert_allclose(layout(s, hand), glove.marker_layout(shape, hand), atol=1e-12)
        assert np.allclose(glove.marker_layout(shape, hand)[1:].mean(axis=0), 0.0, atol=1e-12)
    p = np.array([0.3, -0.2, 1.0, 0.1, 0.2, 0.3, 0.05, 0.05, 0.8])
    np.testing.assert_allclose(_models(p[None], hand)[0], _model(p, hand), atol=1e-12)


@pytest.mark.parametrize("hidden", [(), ("ring_tip",), ("ring_tip", "pinky_tip"), ("wrist", "middle_tip")])
@pytest.mark.parametrize("hand", ["L", "R"])
def test_fit_recovers_the_centre_and_rotation_with_hidden_markers(hand, hidden):
    rng = np.random.default_rng(7)
    errs, angs = [], []
    for seed in range(12):
        R, t, shape = _pose(seed)
        pts = glove.marker_layout(shape, hand) @ R.T + t + rng.normal(0, 0.0015, (6, 3))
        for m in hidden:
            pts[glove.MARKERS.index(m)] = np.nan
        fit = fit_hand(pts, hand)
        assert fit is not None, f"seed {seed}: no fit"
        errs.append(np.linalg.norm(fit.position - t))
        angs.append(np.degrees(Rotation.from_matrix(fit.rotation.T @ R).magnitude()))
    assert np.median(errs) < 0.004, errs
    assert np.median(angs) < 4.0, angs


def test_fit_needs_three_markers_and_drops_an_outlier():
    R, t, shape = _pose(3)
    pts = glove.marker_layout(shape, "R") @ R.T + t
    few = pts.copy()
    few[[0, 1, 2, 3]] = np.nan
    assert fit_hand(few, "R") is None
    bad = pts.copy()
    bad[5] += [0.04, 0.0, 0.0]      # a wrong right-view match 4 cm off
    fit = fit_hand(bad, "R")
    assert fit is not None and not fit.used[5]
    assert np.linalg.norm(fit.position - t) < 0.002
    assert np.linalg.norm(fit.markers[5] - pts[5]) < 0.003   # the pinky recovered where it really is


def test_fit_rejects_points_no_hand_explains():
    rng = np.random.default_rng(0)
    junk = rng.uniform(-0.2, 0.2, (6, 3))
    assert fit_hand(junk, "L", config=HandFitConfig()) is None

"""The glove-model fit that recovers hidden markers (perception/hand_fit.py)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from yoto_pipeline.demo import glove
from yoto_pipeline.perception.hand_fit import HandFitConfig, _jacobian, _model, _rotvec, fit_hand, layout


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


@pytest.mark.parametrize("hand", ["L", "R"])
def test_the_analytic_jacobian_is_the_models_derivative(hand):
    """The fit's Jacobian (rotation by SO(3)'s right Jacobian, articulation by the layout's
    derivatives) against central differences, at large, small and zero rotations."""
    rng = np.random.default_rng(1)
    for w in ([0.3, -0.2, 1.0], [2.9, 0.4, -0.8], [1e-8, 0.0, 0.0], [0.0, 0.0, 0.0]):
        p = np.concatenate([w, rng.normal(0, 0.3, 3), [0.05, 0.045, 0.8]])
        numeric = np.zeros((18, 9))
        for i in range(9):
            e = np.zeros(9)
            e[i] = 1e-6
            numeric[:, i] = ((_model(p + e, hand) - _model(p - e, hand)) / 2e-6).reshape(-1)
        np.testing.assert_allclose(_jacobian(p, hand), numeric, atol=1e-8)
    for R in Rotation.random(50, random_state=2):
        np.testing.assert_allclose(_rotvec(R.as_matrix()), R.as_rotvec(), atol=1e-9)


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


def _turned(R, t, shape, hand, axis_deg, move):
    """The markers after turning the hand by axis_deg (rotation vector, degrees) about its wrist and
    moving it by move."""
    pts = glove.marker_layout(shape, hand) @ R.T + t
    turn = Rotation.from_rotvec(np.radians(axis_deg)).as_matrix()
    R2 = turn @ R
    t2 = (t - pts[0]) @ turn.T + pts[0] + np.asarray(move)
    return R2, t2, glove.marker_layout(shape, hand) @ R2.T + t2


def test_two_markers_carry_the_previous_fit():
    R, t, shape = _pose(4)
    prior = fit_hand(glove.marker_layout(shape, "R") @ R.T + t, "R")
    assert prior is not None
    wrist, index = glove.MARKERS.index("wrist"), glove.MARKERS.index("index_tip")
    # a turn about an axis square to the wrist-index line: two markers show all of it
    line = prior.markers[index] - prior.markers[wrist]
    axis = np.cross(line, [0.0, 0.0, 1.0])
    axis = 15.0 * axis / np.linalg.norm(axis)
    R2, t2, pts = _turned(R, t, shape, "R", axis, (0.03, -0.01, 0.02))
    two = np.full((6, 3), np.nan)
    two[[wrist, index]] = pts[[wrist, index]]
    assert fit_hand(two, "R") is None                       # no prior: two markers are not enough
    fit = fit_hand(two, "R", prior)
    assert fit is not None and fit.used.sum() == 2
    assert np.linalg.norm(fit.position - t2) < 0.001        # as well as the prior itself was fitted
    assert np.degrees(Rotation.from_matrix(fit.rotation.T @ R2).magnitude()) < 0.5
    wrong = two.copy()
    wrong[index] += 0.03 * line / np.linalg.norm(line)       # 3 cm longer than the hand can be
    assert fit_hand(wrong, "R", prior) is None


def test_two_markers_and_a_ray_fix_the_roll():
    from yoto_pipeline.perception.hand_fit import Rays
    R, t, shape = _pose(5)
    t = np.array([0.05, -0.02, 0.6])                        # in front of a camera at the origin
    prior = fit_hand(glove.marker_layout(shape, "L") @ R.T + t, "L")
    wrist, index, thumb = (glove.MARKERS.index(m) for m in ("wrist", "index_tip", "thumb_tip"))
    line = prior.markers[index] - prior.markers[wrist]
    R2, t2, pts = _turned(R, t, shape, "L", 12.0 * line / np.linalg.norm(line), (0.0, 0.0, 0.0))  # a roll
    two = np.full((6, 3), np.nan)
    two[[wrist, index]] = pts[[wrist, index]]
    carried = fit_hand(two, "L", prior)                     # the roll is invisible to two markers
    assert np.degrees(Rotation.from_matrix(carried.rotation.T @ R2).magnitude()) > 8.0
    uv = np.full((6, 2), np.nan)
    uv[thumb] = pts[thumb, :2] / pts[thumb, 2]
    fit = fit_hand(two, "L", prior, rays=Rays(uv, np.eye(3), np.zeros(3)))
    assert fit is not None
    assert np.degrees(Rotation.from_matrix(fit.rotation.T @ R2).magnitude()) < 2.0
    assert np.linalg.norm(fit.position - t2) < 0.003


def test_one_marker_and_rays_of_two_cameras_fix_the_pose():
    """A hand behind another from the left camera: its wrist lifted, two fingertips seen only by
    the right camera (rays in the right camera's frame); with the previous fit as prior the pose
    turned by a roll is recovered, while the wrist alone carries the prior (orientation held)."""
    from yoto_pipeline.perception.hand_fit import Rays
    R, t, shape = _pose(5)
    t = np.array([0.05, -0.02, 0.6])
    prior = fit_hand(glove.marker_layout(shape, "L") @ R.T + t, "L")
    wrist, index, middle, ring = (glove.MARKERS.index(m) for m in ("wrist", "index_tip", "middle_tip", "ring_tip"))
    line = prior.markers[index] - prior.markers[wrist]
    R2, t2, pts = _turned(R, t, shape, "L", 10.0 * line / np.linalg.norm(line), (0.01, 0.0, 0.0))
    one = np.full((6, 3), np.nan)
    one[wrist] = pts[wrist]
    assert fit_hand(one, "L", prior) is None                   # by default a fit rests on two lifted markers
    cfg = HandFitConfig(min_lifted_with_rays=1)
    carried = fit_hand(one, "L", prior, cfg)                   # one marker: the prior translated onto it
    assert carried is not None
    np.testing.assert_allclose(carried.rotation, prior.rotation, atol=1e-12)
    np.testing.assert_allclose(carried.markers[wrist], pts[wrist], atol=1e-12)
    R_rc = Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix()   # a right camera 6 cm to the right
    t_rc = np.array([-0.06, 0.0, 0.0])
    cam = pts @ R_rc.T + t_rc
    uv = np.full((6, 2), np.nan)
    uv[[middle, ring]] = cam[[middle, ring], :2] / cam[[middle, ring], 2:]
    fit = fit_hand(one, "L", prior, cfg, rays=[Rays(np.full((6, 2), np.nan), np.eye(3), np.zeros(3)),
                                               Rays(uv, R_rc, t_rc)])
    assert fit is not None
    assert np.degrees(Rotation.from_matrix(fit.rotation.T @ R2).magnitude()) < 3.0
    assert np.linalg.norm(fit.position - t2) < 0.005


def test_depth_weighting_keeps_a_marker_biased_along_its_ray_from_turning_the_hand():
    """Stereo places a partly hidden marker centimetres off along its viewing ray: with the camera
    centre given, the fit leans on the other markers and its lateral position instead of rolling the
    hand to explain it."""
    rng = np.random.default_rng(3)
    worse, angles = 0, []
    for seed in range(8):
        R, t, shape = _pose(seed)
        t = np.array([0.0, 0.0, 0.8]) + rng.uniform(-0.1, 0.1, 3)
        true = glove.marker_layout(shape, "R") @ R.T + t
        prior = fit_hand(true + rng.normal(0, 0.001, (6, 3)), "R")
        pts = np.full((6, 3), np.nan)
        keep = [0, 3, 4]                                           # wrist, middle, ring tip
        pts[keep] = true[keep]
        m = 3
        pts[m] = true[m] * (1 + 0.016 / np.linalg.norm(true[m]))  # 16 mm farther along its ray
        plain = fit_hand(pts, "R", prior, HandFitConfig(depth_weight=1.0), camera_centre=np.zeros(3))
        weighted = fit_hand(pts, "R", prior, HandFitConfig(depth_weight=0.25), camera_centre=np.zeros(3))
        ang = [np.degrees(Rotation.from_matrix(f.rotation.T @ R).magnitude()) if f is not None else 0.0
               for f in (plain, weighted)]
        worse += ang[1] > ang[0] + 0.5
        angles.append(ang)
    plain_deg, weighted_deg = np.array(angles).sum(axis=0)
    assert worse == 0 and weighted_deg < 0.75 * plain_deg, angles


def test_cut_markers_weigh_less_than_whole_ones():
    """A marker blob cut by an occluder (low detector quality) is lifted off by its shifted
    centroid: with the markers' quality given, it pulls the fit less than the whole markers do;
    markers at full quality are fitted exactly as without one."""
    rng = np.random.default_rng(11)
    plain_err, weighted_err = [], []
    for seed in range(10):
        R, t, shape = _pose(seed)
        true = glove.marker_layout(shape, "R") @ R.T + t
        prior = fit_hand(true + rng.normal(0, 0.0005, (6, 3)), "R")   # the frame before, all seen
        pts = true + rng.normal(0, 0.0005, (6, 3))
        pts[[1, 5]] = np.nan                                       # thumb and pinky hidden
        off = rng.normal(size=3)
        pts[3] = true[3] + 0.009 * off / np.linalg.norm(off)       # the middle tip cut: 9 mm off
        quality = np.array([0.95, 0.0, 0.9, 0.1, 0.9, 0.0])
        plain, weighted = fit_hand(pts, "R", prior), fit_hand(pts, "R", prior, quality=quality)
        assert plain is not None and weighted is not None, f"seed {seed}: no fit"
        plain_err.append(np.linalg.norm(plain.position - t))
        weighted_err.append(np.linalg.norm(weighted.position - t))
    assert np.median(weighted_err) < 0.6 * np.median(plain_err), (weighted_err, plain_err)
    R, t, shape = _pose(2)
    whole = glove.marker_layout(shape, "R") @ R.T + t + rng.normal(0, 0.001, (6, 3))
    a, b = fit_hand(whole, "R"), fit_hand(whole, "R", quality=np.full(6, 0.9))
    np.testing.assert_allclose(a.position, b.position, atol=1e-12)


def test_a_closed_hand_whose_cut_markers_outweigh_the_whole_one_is_fitted_on_their_rays():
    """pour_water's hand round the mug's handle: the wrist whole, three tips cut by the handle and
    lifted centimetres off along their viewing rays (a cut blob's centroid differs between the two
    views), the thumb and index tip hidden. Fitted frame by frame on those depths the hand turns
    and its centre sits a centimetre off; over the closed run the tracker drops the cut markers'
    depth and keeps their rays, and the centre comes within a few millimetres. Where the whole
    markers outweigh the cut ones, the frame's inputs are left as they are."""
    from yoto_pipeline.perception.tracks import TrackingConfig, _cut_markers_as_rays, _hold_grasp_shapes

    rng = np.random.default_rng(5)
    cam_R, cam_t = np.eye(3), np.zeros(3)                      # the left camera at the origin, looking +z
    cfg = TrackingConfig()
    plain_err, held_err = [], []
    for seed in range(6):
        R, _, _ = _pose(seed)
        t = np.array([0.0, 0.0, 0.7]) + rng.uniform(-0.05, 0.05, 3)
        shape = glove.HandShape(0.025, 0.046, 55.0)             # fingers curled round a handle
        true = glove.marker_layout(shape, "R") @ R.T + t
        n = 20
        fits, inputs = {}, {}
        prior = fit_hand(true, "R")
        quality = np.array([0.92, 0.0, 0.0, 0.25, 0.27, 0.22])
        bias = np.array([-0.03, 0.02, 0.025])                    # each cut tip's depth error (m)
        for f in range(n):
            pts = true + rng.normal(0, 0.0003, (6, 3))
            pts[[1, 2]] = np.nan
            for m, b in zip((3, 4, 5), bias):
                pts[m] = pts[m] * (1 + b / np.linalg.norm(pts[m]))
            fit = fit_hand(pts, "R", prior, cfg.hand_fit, None, np.zeros(3), quality)
            assert fit is not None, f"seed {seed} frame {f}: no fit"
            fits[f], inputs[f] = fit, (pts, None, quality)
            prior = fit
        plain_err.append(np.median([np.linalg.norm(fits[f].position - t) for f in range(n)]))
        _hold_grasp_shapes(fits, inputs, np.ones(n, bool), "R", cfg, 20.0, cam_R, cam_t)
        held_err.append(np.median([np.linalg.norm(fits[f].position - t) for f in range(n)]))
        # the rays go through the lifted points: the fit explains them laterally
        pts0, rays = _cut_markers_as_rays(*inputs[0], cfg.hand_fit, cam_R, cam_t)
        assert np.isnan(pts0[[3, 4, 5]]).all() and np.isfinite(pts0[0]).all()
        uv = rays[-1].uv[3]
        np.testing.assert_allclose(uv, inputs[0][0][3, :2] / inputs[0][0][3, 2], atol=1e-12)
    assert np.median(plain_err) > 0.01, plain_err
    assert max(held_err) < 0.004, held_err
    # whole markers outweighing the cut ones: nothing changes
    pts = true.copy()
    pts[[1, 2]] = np.nan
    assert _cut_markers_as_rays(pts, None, np.array([0.9, 0.0, 0.0, 0.9, 0.9, 0.3]), cfg.hand_fit,
                                cam_R, cam_t) is None
    assert _cut_markers_as_rays(pts, None, np.full(6, 0.9), cfg.hand_fit, cam_R, cam_t) is None

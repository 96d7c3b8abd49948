"""Both hands holding one object are one rigid chain: extract.rigid_holds gives them one offset."""
import numpy as np
from scipy.spatial.transform import Rotation

from yoto_pipeline.keyframes.extract import ExtractionConfig, rigid_holds


def _rows(offsets, mids, held, grips=None, turns_deg=None):
    rows = []
    for k, (o, m) in enumerate(zip(offsets, mids)):
        R = Rotation.from_euler("x", (turns_deg or [0.0] * len(offsets))[k], degrees=True).as_matrix()
        g = (grips or ["closed"] * len(offsets))[k]
        rows.append({h: {"pos": np.asarray(m, float) + s * np.asarray(o, float) / 2, "R": R, "grip": g,
                         "held": held[k]} for h, s in (("L", -1), ("R", 1))})
    return rows


def _offsets(rows):
    return np.array([r["R"]["pos"] - r["L"]["pos"] for r in rows])


def _mids(rows):
    return np.array([(r["R"]["pos"] + r["L"]["pos"]) / 2 for r in rows])


def test_a_shared_hold_gets_one_offset_about_each_midpoint():
    rng = np.random.default_rng(0)
    true = np.array([0.0, -0.30, 0.0])
    offsets = true + rng.normal(0, 0.004, (5, 3))
    mids = rng.uniform(-0.2, 0.2, (5, 3))
    held = [None, "lid", "lid", "lid", "lid"]           # the grasp at keyframe 0, carried into 1-4
    rows = _rows(offsets, mids, held)
    records = rigid_holds(rows, ExtractionConfig())
    assert records == [{"keyframes": [0, 4], "offset_spread_mm": records[0]["offset_spread_mm"]}]
    out = _offsets(rows)
    np.testing.assert_allclose(out, np.broadcast_to(np.median(offsets, axis=0), out.shape), atol=1e-12)
    np.testing.assert_allclose(_mids(rows), mids, atol=1e-12)
    assert np.abs(out - true).max() < np.abs(offsets - true).max()


def test_hands_moving_apart_or_turning_or_holding_different_things_are_not_merged():
    cfg = ExtractionConfig()
    squeeze = [[0, -0.36, 0], [0, -0.30, 0], [0, -0.302, 0], [0, -0.36, 0]]   # squeeze, hold, let go
    rows = _rows(squeeze, np.zeros((4, 3)), ["lid"] * 4)
    records = rigid_holds(rows, cfg)
    assert [r["keyframes"] for r in records] == [[1, 2]]
    np.testing.assert_allclose(_offsets(rows)[[0, 3]], np.array(squeeze)[[0, 3]], atol=1e-12)

    flip = _rows([[0, -0.3, 0], [0, -0.305, 0], [0, -0.295, 0]], np.zeros((3, 3)), ["basket"] * 3,
                 turns_deg=[0.0, 2.0, 60.0])
    assert [r["keyframes"] for r in rigid_holds(flip, cfg)] == [[0, 1]]

    hinged = _rows([[0, -0.3, 0], [0, -0.31, 0]], np.zeros((2, 3)), ["flap_box"] * 2)   # a flap each
    assert rigid_holds(hinged, cfg, rigid_objects={"lidded_box"}) == []
    assert rigid_holds(hinged, cfg, rigid_objects={"flap_box"}) != []

    apart = _rows([[0, -0.3, 0], [0, -0.31, 0]], np.zeros((2, 3)), ["cap", "cap"])
    for r in apart:                                        # each hand holds a thing of its own
        r["R"]["held"] = "bottle"
    before = _offsets(apart)
    assert rigid_holds(apart, cfg) == []
    np.testing.assert_array_equal(_offsets(apart), before)


def test_one_hands_rotation_reading_alone_does_not_split_the_hold():
    """uncover_lid's left hand read 11 deg turned between the grasp and the first lift while the
    right one turned 1 deg: the lid did not turn, so the grasp stays in the hold (split, the lift
    from it would shear the lid by the two readings' 12 mm difference). Both hands turning splits it."""
    cfg = ExtractionConfig()
    offsets = [[0.001, -0.30, 0], [-0.011, -0.30, 0], [-0.004, -0.30, 0]]
    rows = _rows(offsets, np.zeros((3, 3)), ["lid"] * 3)
    rows[1]["L"]["R"] = Rotation.from_euler("z", 11.0, degrees=True).as_matrix()
    rows[1]["R"]["R"] = Rotation.from_euler("z", 1.0, degrees=True).as_matrix()
    assert [r["keyframes"] for r in rigid_holds(rows, cfg)] == [[0, 2]]
    both = _rows(offsets, np.zeros((3, 3)), ["lid"] * 3, turns_deg=[0.0, 11.0, 11.0])
    assert [r["keyframes"] for r in rigid_holds(both, cfg)] == [[1, 2]]

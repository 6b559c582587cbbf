import numpy as np
import pytest

from adathresh.filter import box_distance_m, filter_boxes, keep_mask
from adathresh.thresholds import PAPER, ConstantThreshold
from adathresh.types import Boxes3D, InputError


def test_keep_is_score_at_least_threshold():
    d = np.array([0.0, 0.0, 30.0, 30.0])
    thr = PAPER(d)
    scores = np.array([thr[0], np.nextafter(thr[0], 0), thr[2], thr[2] - 0.01])
    np.testing.assert_array_equal(keep_mask(PAPER, scores, d), [True, False, True, False])


def test_distance_modes():
    c = np.array([[3.0, 4.0, 12.0]])
    assert box_distance_m(c)[0] == 5.0
    assert box_distance_m(c, mode="range")[0] == 13.0
    assert box_distance_m(c, reference=(3.0, 0.0, 0.0))[0] == 4.0
    with pytest.raises(InputError, match="mode"):
        box_distance_m(c, mode="manhattan")


def test_filter_boxes_far_weak_detection_survives_adaptive_only():
    boxes = Boxes3D(
        [[5.0, 0, 0], [55.0, 0, 0]], [[4, 2, 1.5]] * 2, [0, 0], ["Car", "Car"], [0.55, 0.35]
    )
    assert len(filter_boxes(boxes, ConstantThreshold(0.5))) == 1
    kept = filter_boxes(boxes, PAPER)
    np.testing.assert_array_equal(kept.scores, [0.35])  # near clutter out, far car in


def test_shape_mismatch_and_ground_truth_are_errors():
    with pytest.raises(InputError, match="shape"):
        keep_mask(PAPER, np.zeros(3), np.zeros(2))
    gt = Boxes3D([[5.0, 0, 0]], [[4, 2, 1.5]], [0], ["Car"])
    with pytest.raises(InputError, match="no scores"):
        filter_boxes(gt, PAPER)

import numpy as np
import pytest

from adathresh.metrics import MatchTable, Rates, match_dataset, rate_report
from adathresh.types import Boxes3D, InputError


def _frame(gt_x, det):
    gt = Boxes3D(
        [[x, 0, 0] for x in gt_x],
        [[4, 2, 1.5]] * len(gt_x),
        np.zeros(len(gt_x)),
        ["Car"] * len(gt_x),
    )
    d = Boxes3D(
        [[x, 0, 0] for x, _ in det],
        [[4, 2, 1.5]] * len(det),
        np.zeros(len(det)),
        ["Car"] * len(det),
        [s for _, s in det],
    )
    return gt, d


def test_rates_by_hand():
    # gt at 5, 15, 55 m; detections: TP at 5, duplicate at 5, FP at 25, TP at 55.
    frames = [_frame([5, 15, 55], [(5, 0.9), (5.1, 0.8), (25, 0.6), (55, 0.4)])]
    table = match_dataset(frames)
    r = table.rates()
    assert (r.n_gt, r.n_det, r.tp_gt, r.tp_det) == (3, 4, 2, 2)
    assert r.recall == pytest.approx(2 / 3) and r.precision == pytest.approx(0.5)
    assert r.tradeoff == pytest.approx(1 / 6)
    assert r.f1 == pytest.approx(2 * (2 / 3) * 0.5 / (2 / 3 + 0.5))
    report = rate_report(table, bins_m=[0, 10, 20, 30, 60])
    rows = {b: (x.n_gt, x.n_det, x.tp_gt, x.tp_det) for b, x in report.by_distance}
    assert rows == {
        (0, 10): (1, 2, 1, 1),
        (10, 20): (1, 0, 0, 0),
        (20, 30): (0, 1, 0, 0),
        (30, 60): (1, 1, 1, 1),
    }


def test_non_exclusive_table_scores_subsets_like_rematching():
    frames = [_frame([5, 15, 55], [(5, 0.9), (5.1, 0.8), (25, 0.6), (55, 0.4)])]
    loose = match_dataset(frames, exclusive=False)
    keep = np.array([False, True, True, True])  # drop the best detection of gt 0
    sub = [(frames[0][0], frames[0][1].subset(keep))]
    assert loose.rates(keep) == match_dataset(sub).rates()


def test_undefined_rates_are_nan_and_null():
    r = Rates(n_gt=0, n_det=0, tp_gt=0, tp_det=0)
    assert np.isnan(r.recall) and np.isnan(r.precision)
    assert r.to_dict()["recall"] is None


def test_bad_input():
    with pytest.raises(InputError, match="iou"):
        match_dataset([_frame([5], [(5, 0.9)])], iou=1.5)
    with pytest.raises(InputError, match="no frames"):
        match_dataset([])
    with pytest.raises(InputError, match="det_gt"):
        MatchTable(
            np.zeros(2),
            np.zeros(2),
            np.array(["Car"] * 2),
            np.zeros(3),
            np.zeros(0),
            np.zeros(0, str),
        )

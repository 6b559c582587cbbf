import numpy as np
import pytest

from adathresh.matching import (
    bev_corners,
    convex_quad_intersection_area,
    greedy_match,
    image_box_overlap,
    iou_matrix,
    match_frame,
)
from adathresh.types import Boxes3D


def _clip_polygon(subject, clipper):
    """Independent oracle: Sutherland-Hodgman clipping, one vertex at a time."""
    out = list(map(tuple, subject))
    for i in range(len(clipper)):
        a, b = clipper[i], clipper[(i + 1) % len(clipper)]
        inp, out = out, []

        def side(p, a=a, b=b):
            return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

        for j in range(len(inp)):
            p, q = inp[j], inp[(j + 1) % len(inp)]
            sp, sq = side(p), side(q)
            if sp >= 0:
                out.append(p)
            if sp * sq < 0:
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        if not out:
            return 0.0
    x, y = np.array(out).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_intersection_area_matches_independent_clipping():
    rng = np.random.default_rng(7)
    n = 400
    a = bev_corners(rng.uniform(-2, 2, (n, 2)), rng.uniform(0.5, 5, (n, 2)), rng.uniform(-4, 4, n))
    b = bev_corners(rng.uniform(-2, 2, (n, 2)), rng.uniform(0.5, 5, (n, 2)), rng.uniform(-4, 4, n))
    got = convex_quad_intersection_area(a, b)
    want = [_clip_polygon(a[i], b[i]) for i in range(n)]
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_intersection_closed_forms():
    square = bev_corners(np.zeros((1, 2)), np.full((1, 2), 2.0), np.zeros(1))
    diamond = bev_corners(np.zeros((1, 2)), np.full((1, 2), 2.0), np.full(1, np.pi / 4))
    # A 2 m square and itself rotated by 45 degrees overlap in a regular octagon.
    assert convex_quad_intersection_area(square, diamond)[0] == pytest.approx(8 * (np.sqrt(2) - 1))
    assert convex_quad_intersection_area(square, square)[0] == pytest.approx(4.0)
    far = bev_corners(np.array([[10.0, 0]]), np.full((1, 2), 2.0), np.zeros(1))
    assert convex_quad_intersection_area(square, far)[0] == 0.0


def _boxes(centers, sizes, yaw, labels=None, scores=None):
    n = len(centers)
    return Boxes3D(centers, sizes, yaw, labels or ["Car"] * n, scores)


def test_iou_bev_and_3d_closed_forms():
    a = _boxes([[0, 0, 0]], [[4, 2, 2]], [0])
    shifted = _boxes([[2, 0, 0]], [[4, 2, 2]], [0])  # half the length overlaps
    assert iou_matrix(a, shifted, "bev")[0, 0] == pytest.approx(4 / 12)
    raised = _boxes([[0, 0, 1]], [[4, 2, 2]], [0])  # half the height overlaps
    assert iou_matrix(a, raised, "bev")[0, 0] == pytest.approx(1.0)
    assert iou_matrix(a, raised, "3d")[0, 0] == pytest.approx(8 / 24)
    flipped = _boxes([[0, 0, 0]], [[4, 2, 2]], [np.pi])
    assert iou_matrix(a, flipped, "3d")[0, 0] == pytest.approx(1.0)


def test_image_overlap_criteria():
    a, b = np.array([[0, 0, 10, 10]]), np.array([[5, 0, 25, 10]])
    assert image_box_overlap(a, b)[0, 0] == pytest.approx(50 / 250)
    assert image_box_overlap(a, b, "a")[0, 0] == pytest.approx(0.5)


def test_greedy_match_prefers_high_score_then_high_quality():
    quality = np.array([[0.9, 0.8], [0.95, 0.1]])
    eligible = quality >= 0.5
    # Detection 1 scores higher: it takes gt 0; detection 0 falls back to gt 1.
    np.testing.assert_array_equal(greedy_match(quality, [0.5, 0.9], eligible), [1, 0])
    np.testing.assert_array_equal(greedy_match(quality[:1, :1], [0.5], eligible[:1, :1]), [0])
    np.testing.assert_array_equal(
        greedy_match(np.zeros((2, 0)), [0.1, 0.2], np.zeros((2, 0))), [-1, -1]
    )


def test_match_frame_modes_and_classes():
    gt = _boxes([[10, 0, 0], [20, 0, 0]], [[4, 2, 1.5]] * 2, [0, 0], ["Car", "Pedestrian"])
    det = _boxes(
        [[10.2, 0, 0], [20.5, 0, 0], [10, 0, 0]],
        [[4, 2, 1.5]] * 3,
        [0, 0, 0],
        ["Car", "Car", "Car"],
        [0.9, 0.8, 0.7],
    )
    np.testing.assert_array_equal(match_frame(gt, det, "3d", 0.7), [0, -1, -1])
    np.testing.assert_array_equal(match_frame(gt, det, "center"), [0, -1, -1])
    np.testing.assert_array_equal(match_frame(gt, det, "center", same_class=False), [0, 1, -1])
    np.testing.assert_array_equal(match_frame(gt, det, "3d", 0.7, exclusive=False), [0, -1, 0])

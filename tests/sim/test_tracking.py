"""sim.tracking: velocity from the track history, N-of-M confirmation, ids through crossings."""

import math

import numpy as np
import pytest

from adathresh.types import Boxes3D, InputError
from sim.tracking import TrackerConfig, TrackerState, associate, track

DT = 0.1


def boxes(xy):
    """Car-sized detections at the given world-frame centres."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(xy)
    centers = np.column_stack([xy, np.full(n, 0.75)])
    return Boxes3D(
        centers, np.tile([4.5, 1.8, 1.5], (n, 1)), np.zeros(n), np.full(n, "Car"), np.full(n, 0.9)
    )


def run(frames, config, start_s=0.0):
    """Track a list of per-frame centre arrays; the TrackedDetections of each frame."""
    state, out = TrackerState(), []
    for k, xy in enumerate(frames):
        state, tracked = track(state, boxes(xy), start_s + k * DT, config)
        out.append(tracked)
    return out


def moving(start_xy, velocity, frames, noise_m=0.0, rng=None):
    """Centres of targets moving at constant velocity, optionally with centre noise."""
    start, v = np.asarray(start_xy, float), np.asarray(velocity, float)
    centres = [start + v * k * DT for k in range(frames)]
    if noise_m:
        centres = [c + rng.normal(0.0, noise_m, c.shape) for c in centres]
    return centres


def test_constant_velocity_is_exact_from_the_second_hit():
    velocity = [[25.0, 0.0], [20.0, 0.5], [-10.0, 0.0]]  # ahead, drifting, oncoming
    frames = moving([[0.0, 0.0], [30.0, 4.0], [150.0, -4.0]], velocity, 8)
    out = run(frames, TrackerConfig())
    assert np.isnan(out[0].velocity_mps).all()  # a single hit has no velocity
    for tracked in out[1:]:
        np.testing.assert_allclose(tracked.velocity_mps, velocity, atol=1e-9)
        assert tracked.track_ids.tolist() == [0, 1, 2]
    # ten hours into a long run, 85 km down the road: still exact (the fit works
    # relative to the newest hit; raw sums of t^2 would lose ~1e-4 m/s here)
    late = moving([85_000.0, -4.0], [23.7, 0.3], 8)
    tracked = run(late, TrackerConfig(), start_s=36_000.05)[-1]
    np.testing.assert_allclose(tracked.velocity_mps, [[23.7, 0.3]], rtol=0, atol=1e-8)


def test_velocity_noise_matches_the_least_squares_closed_form():
    # sigma_v = sigma * sqrt(12 / (K (K^2 - 1))) / dt for a K-point linear fit
    rng = np.random.default_rng(3)
    n, sigma, k = 400, 0.1, TrackerConfig().velocity_frames
    start = np.column_stack([np.arange(n) * 20.0, np.zeros(n)])  # far apart: no confusion
    frames = moving(start, [22.0, 0.0], 12, noise_m=sigma, rng=rng)
    tracked = run(frames, TrackerConfig())[-1]
    assert len(tracked.boxes) == n
    error = tracked.velocity_mps - [22.0, 0.0]
    expected = sigma * math.sqrt(12 / (k * (k * k - 1))) / DT
    assert error.std(axis=0) == pytest.approx([expected, expected], rel=0.15)
    assert np.abs(error.mean(axis=0)).max() < 4 * expected / math.sqrt(n)  # unbiased
    # after k frames every target's speed is within 4 sigma of the truth
    assert np.abs(error).max() < 4.5 * expected


def test_one_frame_flicker_is_suppressed_by_2_of_3_and_passed_by_1_of_1():
    car = moving([0.0, 0.0], [25.0, 0.0], 10)
    frames = [c if k != 5 else np.vstack([c, [[40.0, 0.0]]]) for k, c in enumerate(car)]
    two_of_three = run(frames, TrackerConfig(confirm_hits=2, confirm_window=3))
    assert [len(t.boxes) for t in two_of_three] == [0] + [1] * 9  # the car from its 2nd hit
    assert all(t.index.tolist() == [0] for t in two_of_three[1:])  # never the flicker
    one_of_one = run(frames, TrackerConfig())
    assert [len(t.boxes) for t in one_of_one] == [1] * 5 + [2] + [1] * 4


def test_2_of_3_bridges_a_one_frame_dropout_but_not_two():
    car = moving([0.0, 0.0], [25.0, 0.0], 8)
    frames = [c if k != 4 else np.zeros((0, 2)) for k, c in enumerate(car)]
    out = run(frames, TrackerConfig(confirm_hits=2, confirm_window=3))
    assert [len(t.boxes) for t in out] == [0, 1, 1, 1, 0, 1, 1, 1]
    assert {int(i) for t in out for i in t.track_ids} == {0}  # one track throughout
    np.testing.assert_allclose(out[5].velocity_mps, [[25.0, 0.0]], atol=1e-9)
    # after two missed frames one hit is not enough: it needs a second one
    frames = [c if k not in (3, 4) else np.zeros((0, 2)) for k, c in enumerate(car)]
    out = run(frames, TrackerConfig(confirm_hits=2, confirm_window=3))
    assert [len(t.boxes) for t in out] == [0, 1, 1, 0, 0, 0, 1, 1]


def test_default_passes_every_detection_through_unchanged():
    rng = np.random.default_rng(0)
    state = TrackerState()
    for k in range(5):
        detections = boxes(rng.uniform(-50, 50, (rng.integers(0, 6), 2)))
        state, tracked = track(state, detections, k * DT, TrackerConfig())
        assert tracked.index.tolist() == list(range(len(detections)))
        for name in ("centers", "sizes", "yaw", "labels", "scores"):
            np.testing.assert_array_equal(getattr(tracked.boxes, name), getattr(detections, name))


def test_two_crossing_targets_keep_their_ids():
    # 1.5 m sideways per frame each, crossing mid-frame: the nearest neighbour of
    # each last position is the other target, the prediction is not.
    a = moving([0.0, -3.75], [15.0, 15.0], 6)
    b = moving([0.0, 3.75], [15.0, -15.0], 6)
    frames = [np.vstack([pa, pb]) for pa, pb in zip(a, b, strict=True)]
    out = run(frames, TrackerConfig())
    for tracked in out:
        assert tracked.track_ids.tolist() == [0, 1]
    np.testing.assert_allclose(out[-1].velocity_mps, [[15.0, 15.0], [15.0, -15.0]], atol=1e-9)


def test_same_input_gives_the_same_tracks_and_leaves_the_state_alone():
    rng = np.random.default_rng(7)
    frames = [rng.uniform(0, 30, (4, 2)) + k for k in range(6)]
    config = TrackerConfig(confirm_hits=2, confirm_window=3, gate_m=8.0)
    first, second = run(frames, config), run(frames, config)
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x.track_ids, y.track_ids)
        np.testing.assert_array_equal(x.velocity_mps, y.velocity_mps)
    state, _ = track(TrackerState(), boxes(frames[0]), 0.0, config)
    before = (state.times_s.copy(), state.hits.copy(), state.missed.copy())
    again, _ = track(state, boxes(frames[0] + 1.0), DT, config)
    assert state.time_s == 0.0 and again.time_s == DT
    for old, kept in zip(before, (state.times_s, state.hits, state.missed), strict=True):
        np.testing.assert_array_equal(old, kept)  # a new state; the old one untouched
        assert not kept.flags.writeable
    np.testing.assert_allclose(again.velocity_mps, 1.0 / DT)  # moved 1 m in x and y
    assert again is not state


def test_gate_and_track_expiry():
    config = TrackerConfig(gate_m=2.0, max_missed_frames=1, coast_frames=0)
    frames = [[[0.0, 0.0]], [[3.0, 0.0]]]  # 3 m apart: beyond the gate, a new track
    assert [t.track_ids.tolist() for t in run(frames, config)] == [[0], [1]]
    # one missed frame is survived, two are not
    hit, miss = [[0.0, 0.0]], []
    frames = [hit, hit, miss, hit, miss, miss, hit]
    ids = [t.track_ids.tolist() for t in run(frames, config)]
    assert ids == [[0], [0], [], [0], [], [], [1]]


def test_assignment_prefers_more_pairs_then_less_distance():
    predicted = np.array([[0.0, 0.0], [2.0, 0.0]])
    detected = np.array([[1.1, 0.0], [3.5, 0.0]])
    # greedy would give detection 0 to track 1 (0.9 m) and leave track 0 empty
    assert associate(predicted, detected, gate_m=1.6).tolist() == [0, 1]
    assert associate(predicted, detected, gate_m=1.0).tolist() == [1, -1]
    assert associate(np.zeros((0, 2)), detected, 1.0).tolist() == [-1, -1]


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: TrackerConfig(confirm_hits=3, confirm_window=2), "confirm_hits"),
        (lambda: TrackerConfig(confirm_window=0), "confirm_window"),
        (lambda: TrackerConfig(gate_m=0.0), "gate_m"),
        (lambda: TrackerConfig(velocity_frames=1), "velocity_frames"),
        (lambda: TrackerConfig(max_missed_frames=1.5), "max_missed_frames"),
        (lambda: TrackerConfig(max_missed_frames=2, coast_frames=3), "coast_frames"),
        (lambda: track(TrackerState(time_s=1.0), boxes([]), 1.0, TrackerConfig()), "time_s"),
        (lambda: track(TrackerState(), boxes([]), math.nan, TrackerConfig()), "time_s"),
    ],
)
def test_bad_input_names_the_field(build, field):
    with pytest.raises(InputError, match=field):
        build()


def test_coasting_bridges_a_flicker_at_the_predicted_position():
    # a target at 20 m/s seen in frames 0-3, missed in 4-9
    seen = moving([[0.0, 0.0]], [[20.0, 0.0]], 4)
    frames = [*seen, *[[]] * 6]
    out = run(frames, TrackerConfig(coast_frames=3, max_missed_frames=3))
    assert [len(t.coasted) for t in out] == [0, 0, 0, 0, 1, 1, 1, 0, 0, 0]
    for k in (4, 5, 6):  # the last hit (frame 3, x = 6 m) moved on at the velocity
        np.testing.assert_allclose(out[k].coasted.xy_m, [[20.0 * k * DT, 0.0]], atol=1e-9)
        np.testing.assert_allclose(out[k].coasted.velocity_mps, [[20.0, 0.0]], atol=1e-9)
        np.testing.assert_allclose(out[k].coasted.box_m, [[4.5, 1.8, 0.0]])
    assert out[4].coasted.track_ids.tolist() == [0]
    # off, and never for an unconfirmed track (one hit of the two 2-of-3 needs)
    assert not any(len(t.coasted) for t in run(frames, TrackerConfig(coast_frames=0)))
    lone = [[[0.0, 0.0]], [], [], []]
    config = TrackerConfig(confirm_hits=2, confirm_window=3, coast_frames=2)
    assert not any(len(t.coasted) for t in run(lone, config))


def test_min_cost_assignment_solves_scipys_problem():
    pytest.importorskip("numba")
    from scipy.optimize import linear_sum_assignment

    from sim.tracking import min_cost_assignment

    rng = np.random.default_rng(4)
    for trial in range(600):
        rows, cols = rng.integers(1, 12, 2)
        cost = rng.random((rows, cols)) * 10
        allowed = np.ones_like(cost, bool)
        if trial % 2:  # gated as associate() gates: ties among the gated pairs
            allowed = cost <= 3.0
            cost = np.where(allowed, cost, 3.0 * (min(rows, cols) + 1))
        got, want = min_cost_assignment(cost), linear_sum_assignment(cost)
        assert len(got[0]) == min(rows, cols) and np.all(np.diff(got[0]) > 0)
        assert cost[got].sum() == pytest.approx(cost[want].sum(), rel=1e-12)
        pairs = [{(i, j) for i, j in zip(*a, strict=True) if allowed[i, j]} for a in (got, want)]
        assert pairs[0] == pairs[1]  # the same valid pairs (the optimum is unique there)

"""sim.tracking: the Kalman filter's closed forms, the anchor on the near face, gating along
the lane, the velocity prior, confirmation and coasting, and what the planner makes of it."""

import math

import numpy as np
import pytest

from adathresh.types import Boxes3D, InputError
from sim.control import (
    EGO_LIMITS,
    FRAME_PERIOD_S,
    ActuatorState,
    PlannerConfig,
    actuate,
    in_path,
    plan,
)
from sim.lidar import level_pose, rig_preset
from sim.tracking import (
    RAW_TRACKER,
    Tracker,
    TrackerConfig,
    TrackerState,
    associate,
    first_boxes,
    inside_footprint,
    lane_flow,
    min_cost_assignment,
    predict,
    update,
)

DT = FRAME_PERIOD_S
LANES = (0.0, 3.5, -3.5)  # lane centre lines, world y


def boxes(rows, scores=None):
    """Detections from rows (x, y[, length[, width[, yaw]]]), car-sized by default, scored
    ``scores`` (0.9 each by default)."""
    rows = [list(r) + [4.5, 1.8, 0.0][len(r) - 2 :] for r in rows]
    a = np.array(rows, dtype=float).reshape(-1, 5)
    n = len(a)
    return Boxes3D(
        np.column_stack([a[:, :2], np.full(n, 0.75)]),
        np.column_stack([a[:, 2:4], np.full(n, 1.5)]),
        a[:, 4],
        np.full(n, "Car"),
        np.full(n, 0.9) if scores is None else np.asarray(scores, dtype=float),
    )


def run(frames, config=None, ego_speed=25.0, ego_x0=0.0, lanes=LANES):
    """Track per-frame detection rows; the Tracks of each frame (the ego moves along x)."""
    tracker = Tracker(config or TrackerConfig(), lanes, 3.5)
    state, out = TrackerState(), []
    for k, rows in enumerate(frames):
        ego_x = ego_x0 + ego_speed * k * DT
        state, tracks = tracker.step(state, boxes(rows), k * DT, (ego_x, 0.0), ego_speed)
        out.append(tracks)
    return out


# --------------------------------------------------------------- the filter
def steady_gain(axis: int, config: TrackerConfig) -> np.ndarray:
    """The filter's gain on one axis after 500 frames of measurements, shape (3,)."""
    mean, cov = np.zeros((1, 2, 3)), np.tile(np.eye(3) * 100.0, (1, 2, 1, 1))
    cov[0, 1, 2, 2] = 0.0  # across the lane the model has no acceleration
    for _ in range(500):
        mean, cov = predict(mean, cov, DT, config)
        gain = cov[0, axis, :, 0] / (cov[0, axis, 0, 0] + config.measurement_variance[axis])
        mean, cov = update(mean, cov, np.zeros((1, 2)), config.measurement_variance)
    return gain


def test_steady_state_gains_across_the_lane_are_the_alpha_beta_closed_form():
    # The discrete white-noise acceleration model's steady-state Kalman gains are
    # Kalata's alpha-beta filter (Bar-Shalom, Li, Kirubarajan 2001, 6.5.3): with the
    # tracking index l = sigma_a T^2 / sigma_w, alpha = -(l^2 + 8 l - (l + 4) r) / 8 and
    # beta = (l^2 + 4 l - l r) / 4, r = sqrt(l^2 + 8 l).
    config = TrackerConfig()
    lam = config.accel_sigma_across_mps2 * DT**2 / config.measurement_sigma_across_m
    root = math.sqrt(lam * lam + 8 * lam)
    alpha = -(lam * lam + 8 * lam - (lam + 4) * root) / 8
    beta = (lam * lam + 4 * lam - lam * root) / 4
    assert steady_gain(1, config) == pytest.approx([alpha, beta / DT, 0.0], rel=1e-9)


@pytest.mark.parametrize("jerk", [1.0, 4.0, 20.0])
def test_steady_state_gains_along_the_lane_are_the_alpha_beta_gamma_relations(jerk):
    # The discrete Wiener-process acceleration model's steady state is the alpha-beta-gamma
    # filter (Bar-Shalom, Li, Kirubarajan 2001, 6.5.4, after Gray and Murray 1993): gains
    # (alpha, beta / T, gamma / (2 T^2)) with beta = 2 (2 - alpha) - 4 sqrt(1 - alpha),
    # gamma = beta^2 / alpha and the tracking index l = sigma_v T^2 / sigma_w,
    # l^2 = gamma^2 / (4 (1 - alpha)), sigma_v the acceleration's increment per period
    config = TrackerConfig(jerk_sigma_along_mps3=jerk)
    alpha, k_v, k_a = steady_gain(0, config)
    beta, gamma = k_v * DT, k_a * 2 * DT**2
    lam = jerk * DT * DT**2 / config.measurement_sigma_along_m
    assert beta == pytest.approx(2 * (2 - alpha) - 4 * math.sqrt(1 - alpha), rel=1e-9)
    assert gamma == pytest.approx(beta**2 / alpha, rel=1e-9)
    assert lam**2 == pytest.approx(gamma**2 / (4 * (1 - alpha)), rel=1e-9)


def test_the_filter_is_unbiased_and_its_variance_is_the_true_error_variance():
    # truths that move as the model says (about 22 m/s; along the lane an acceleration
    # that changes by a white increment each frame, across it a white acceleration per
    # frame), measured with the model's noise: the velocity and acceleration errors are
    # centred and their spread is the filter's own standard deviation (it is consistent)
    rng = np.random.default_rng(3)
    config = TrackerConfig()
    n, frames = 400, 40
    sigma_w = np.array([config.measurement_sigma_along_m, config.measurement_sigma_across_m])
    xy = np.column_stack([np.arange(n) * 60.0, np.zeros(n)])  # far apart: no confusion
    v, accel = np.tile([22.0, 0.0], (n, 1)), np.zeros((n, 2))
    rows = []
    for _ in range(frames):
        rows.append(xy + rng.normal(0, sigma_w, (n, 2)))
        measured_v, measured_accel = v.copy(), accel.copy()
        accel[:, 0] += rng.normal(0, config.jerk_sigma_along_mps3 * DT, n)
        accel[:, 1] = rng.normal(0, config.accel_sigma_across_mps2, n)
        xy, v = xy + v * DT + accel * DT * DT / 2, v + accel * DT
    tracks = run(rows, config, ego_x0=-100.0)[-1]  # the observer behind them all
    first = tracks.track_ids < n  # the tracks born in the first frame
    # a true detection falls outside the 99.9 % gate about once in a thousand
    assert first.sum() >= 0.99 * n and len(tracks) - n < 0.005 * n * frames
    ids = tracks.track_ids[first]
    for estimate, sigma, truth in (
        (tracks.velocity_mps, tracks.velocity_sigma_mps, measured_v),
        (tracks.acceleration_mps2[:, :1], tracks.acceleration_sigma_mps2[:, :1],
         measured_accel[:, :1]),
    ):  # fmt: skip
        error = estimate[first] - truth[ids]
        assert np.abs(error.mean(axis=0)).max() < 4 * error.std(axis=0).max() / math.sqrt(n)
        assert error.std(axis=0) == pytest.approx(sigma[first].mean(axis=0), rel=0.15)
    assert not tracks.acceleration_mps2[:, 1].any()  # none across the lane


def braking_lead(config: TrackerConfig, frames: int = 90) -> tuple[list, list]:
    """A lead at 25 m/s, 40 m ahead of a standing observer, braking at 6 m/s^2 from frame
    20 to a standstill at frame 62, its anchor measured with the model's noise: the
    Tracks of each frame and the true speeds."""
    rng = np.random.default_rng(5)
    x, v, rows, truth = 40.0, 25.0, [], []
    for k in range(frames):
        rows.append([(x + rng.normal(0, config.measurement_sigma_along_m), 0.0)])
        truth.append(v)
        after = max(v - 6.0 * DT, 0.0) if k >= 20 else v
        x, v = x + (v + after) / 2 * DT, after
    return run(rows, config, ego_speed=0.0, ego_x0=0.0), truth


def test_a_braking_lead_is_followed_within_a_metre_per_second():
    # from 0.5 s after the brake began until it stops, the track's speed is within 1 m/s
    # of the truth on average and its deceleration over 4 m/s^2 (a constant-velocity
    # filter with 2 m/s^2 of noise lags 3.5 m/s and knows no deceleration)
    out, truth = braking_lead(TrackerConfig())
    braking = range(25, 62)
    assert abs(np.mean([out[k].velocity_mps[0, 0] - truth[k] for k in braking])) < 1.0
    assert np.mean([out[k].acceleration_mps2[0, 0] for k in braking]) < -4.0


def test_a_lead_that_brakes_to_a_standstill_stops_and_does_not_reverse():
    # once it stands, the track stands: its speed never below 0 and within 1 m/s
    # of 0 within a second; without the constraint the filter's deceleration carries it
    # on to about -2 m/s (the ego then brakes for a lead "reversing" into it)
    out, _ = braking_lead(TrackerConfig())
    stood = np.array([t.velocity_mps[0, 0] for t in out[62:]])
    assert stood.min() >= 0.0 and stood[10:].max() < 1.0
    free, _ = braking_lead(TrackerConfig(forward_only=False))
    assert min(t.velocity_mps[0, 0] for t in free[62:]) < -1.0


# ---------------------------------------------------------- near face, gating
def test_a_guardrail_whose_far_end_comes_into_range_stays_put():
    # A static 0.5 m wide structure beside the ego lane (y = -3), its near end fixed at
    # x = 80 m; its far end comes into range as the ego approaches, so the detected
    # extent grows by 10 m/s (its centre would move at 5 m/s). Once, the detector
    # draws the box 1.8 m toward the lane (the guardrail box of the closed-loop evidence).
    near_end, y = 80.0, -3.0
    frames = []
    for k in range(30):
        length = 4.0 + 10.0 * k * DT
        jump = 1.8 if k == 15 else 0.0
        frames.append([(near_end + length / 2, y + jump, length, 0.5)])
    out = run(frames, TrackerConfig(), ego_speed=25.0)
    confirmed = [t for t in out if len(t)]
    assert confirmed and {int(i) for t in confirmed for i in t.track_ids} == {0}
    # on the road's edge lane it starts from the lane's flow (the ego's 25 m/s) and
    # reads as standing within a few frames of its confirmation
    assert abs(confirmed[0].velocity_mps[0, 0]) < 4.0
    for tracks in confirmed[3:]:
        assert np.abs(tracks.velocity_mps[0, 0]) < 1.0  # within 1 m/s of standing still
        assert np.abs(tracks.velocity_mps[0, 1]) < 0.5  # no lateral drift
        assert tracks.center_xy_m[0, 1] < -2.5  # never toward the corridor
    # the planner, on the last frame's view, has nothing in its path
    config = PlannerConfig.for_rig(rig_preset("car_1x32"), "car")
    pose = level_pose(25.0 * 29 * DT, 0.0, 0.0, 0.0)
    from scenarios.pipeline import track_obstacles

    assert not in_path(track_obstacles(out[-1], pose), config, 25.0)[0].any()


def test_a_car_in_the_next_lane_never_takes_the_leads_track():
    # the lead (ego lane) is seen in frames 0-9 and missed in 10-13; a car 3.7 m across
    # and 1 m behind it comes into view at frame 10 (out of an occlusion): the lead's
    # track is the only one near it, 3.8 m away, within a 4 m circle gate but far
    # outside the lead track's Mahalanobis gate (about 1.2 m across)
    lead = [(40.0 + 20.0 * k * DT, 0.0) for k in range(20)]
    side = [(39.0 + 20.0 * k * DT, 3.7) for k in range(20)]
    frames = [[a] if k < 10 else [s] if k < 14 else [a, s]
              for k, (a, s) in enumerate(zip(lead, side, strict=True))]  # fmt: skip
    out = run(frames, TrackerConfig(), ego_speed=20.0)
    for tracks in out[4:]:
        lead_rows = tracks.track_ids == 0
        assert lead_rows.sum() == 1  # coasting through the gap, then taking the lead again
        assert abs(tracks.center_xy_m[lead_rows, 1][0]) < 0.3
    assert out[-1].track_ids.tolist() == [0, 1]


def test_the_anchor_switches_faces_when_a_car_passes_the_observer_without_a_jump():
    # a car overtaken by the ego: 20 m ahead to 20 m behind at -10 m/s relative
    out = run([[(20.0 + 15.0 * k * DT, 3.5)] for k in range(45)], ego_speed=25.0)
    speeds = [t.velocity_mps[0, 0] for t in out[10:] if len(t)]
    assert len(speeds) == 35  # from 10 m ahead (frame 10) to 25 m behind, one track
    assert np.abs(np.array(speeds) - 15.0).max() < 0.2  # through the switch at frame 20
    assert all(abs(t.center_xy_m[0, 0] - (20.0 + 15.0 * k * DT)) < 0.5
               for k, t in enumerate(out) if len(t))  # fmt: skip


# -------------------------------------------------------------- prior, life
def test_a_new_track_starts_at_the_lane_flow_and_a_stopped_car_reads_stopped_after_three():
    # a confirmed lead at 18 m/s in the ego lane; a stopped car appears 30 m ahead of it
    lead = [(30.0 + 18.0 * k * DT, 0.0) for k in range(12)]
    frames = [[a] if k < 6 else [a, (120.0, 0.0)] for k, a in enumerate(lead)]
    config = TrackerConfig()
    tracker = Tracker(config, LANES, 3.5)
    state = TrackerState()
    speeds = []
    for k, rows in enumerate(frames):
        state, tracks = tracker.step(state, boxes(rows), k * DT, (25.0 * k * DT, 0.0), 25.0)
        if k >= 6:
            speeds.append(state.mean[state.track_ids == 1][0, 0, 1])
            reported = dict(zip(tracks.track_ids.tolist(), tracks.velocity_mps[:, 0], strict=True))
            assert (1 in reported) == (k >= 6 + config.confirm_hits - 1)
    assert speeds[0] == pytest.approx(18.0, abs=0.5)  # the lane's flow, not the ego's 25
    assert abs(speeds[config.confirm_hits - 1]) < 3.0  # stopped, once three detections say so
    # the stationary prior (the raw stack's) and the ego's speed where a lane has no track
    # (beyond the road's edge at 3.5 + 1.75 m: standing, a guardrail or a hedge)
    assert lane_flow(np.array([0.0, 3.4, 5.0, 5.5]), np.array([0.1]), np.array([18.0]), LANES,
                     3.5, 25.0).tolist() == [18.0, 25.0, 25.0, 0.0]  # fmt: skip


def test_a_second_box_on_a_tracked_car_starts_no_track():
    # A stopped car 50 m ahead of the ego at 10 m/s, boxed every frame, and a duplicate
    # box 1.5 m before or 2.4 m behind it (a second proposal, a fragment) in 2 of 3 frames,
    # its side flipping: the closed loop's bus at 50-75 m. The duplicates, once a track,
    # jump 3 m between frames: a second track closing at several m/s (the bus's partial
    # brakes on a stopped car 50 m ahead, 4 s early).
    frames = []
    for k in range(30):
        car = (50.0, 0.0)
        shift = 2.4 if (k // 3) % 2 else -1.5
        frames.append([car, (50.0 + shift, 0.0)] if k % 3 else [car])
    out = run(frames, ego_speed=10.0)
    assert all(t.track_ids.tolist() == [0] for t in out[2:])
    assert max(abs(t.velocity_mps[0, 0]) for t in out[6:]) < 0.5
    doubled = run(frames, TrackerConfig(one_box_per_object=False), ego_speed=10.0)
    second = [t.velocity_mps[t.track_ids != 0, 0] for t in doubled]
    assert max(np.abs(v).max() for v in second if len(v)) > 3.0  # the duplicates' track
    # two cars 1 m apart in a lane, seen together from the first frame: two tracks
    pair = run([[(40.0, 0.0), (45.5, 0.0)]] * 4, ego_speed=0.0)
    assert pair[-1].track_ids.tolist() == [0, 1]


def test_a_second_box_on_a_stopped_car_does_not_update_its_track():
    # The ego at 23.4 m/s; a stopped car 130 m ahead boxed (0.7) in frames 0 and 1, then
    # in frame 4 with a duplicate 1.5 m beyond it (0.5): rain 25 mm/h, seed 0. The track's
    # speed is still half the prior's (7.8 m/s), so its prediction lies nearer the
    # duplicate. Taken, the duplicate reads 4.5 +- 1.4 m/s; the track coasts away from
    # the car and a second track is born on it.
    def speeds(config):
        tracker, state, out = Tracker(config, LANES, 3.5), TrackerState(), []
        for k in range(8):
            rows, scores = {0: ([(132.25, 0.0)], [0.7]), 1: ([(132.25, 0.0)], [0.7]),
                            4: ([(132.25, 0.0), (133.75, 0.0)], [0.7, 0.5]),
                            6: ([(132.25, 0.0)], [0.7])}.get(k, ([], []))  # fmt: skip
            state, _ = tracker.step(state, boxes(rows, scores), k * DT, (23.4 * k * DT, 0.0), 23.4)
            out.append(state.mean[:, 0, 1].tolist())
        return out

    one = speeds(TrackerConfig())
    assert one[3] == [pytest.approx(7.8, abs=0.1)]
    assert all(len(v) == 1 and v[0] < 1.0 for v in one[4:])  # one track, stopped
    both = speeds(TrackerConfig(one_box_per_object=False))
    assert both[4][0] > 4.0 and len(both[-1]) == 2


def test_first_boxes_in_order_of_score():
    # a car's box (0.7), its duplicate 1.5 m ahead (0.5), a car 5 m behind it (0.4) and
    # a box 1.2 m across overlapping the car's by a third of its width (0.8): a box that
    # merely overlaps is a first box
    rows = np.array([[50.0, 0.0], [51.5, 0.0], [45.0, 0.0], [50.0, 1.2]])
    marks = np.stack([rows, rows - [2.25, 0.0]], axis=1)
    footprint = np.column_stack([rows, np.tile([4.5, 1.8, 0.0], (4, 1))])
    first = first_boxes(marks, footprint, np.array([0.7, 0.5, 0.4, 0.8]))
    assert first.tolist() == [True, False, True, True]
    assert first_boxes(marks[:2], footprint[:2], np.array([0.5, 0.7])).tolist() == [False, True]
    assert first_boxes(marks[:0], footprint[:0], np.zeros(0)).shape == (0,)


def test_a_car_inside_a_coasting_track_is_tracked_at_once():
    # A 10 x 3 m box riding with the ego beside it (the fog's returns around the sensor)
    # for 8 frames, then gone; from frame 8 a car 5 m ahead in the same place, slower than
    # the ego. The fog's track coasts over the car, but took no box: the car is a car
    # (refused inside the coasting footprint, it was tracked only once the fog's track
    # died, 1.1 s later; the fog scenario's collisions).
    frames = []
    for k in range(20):
        ego_x = 25.0 * k * DT
        fog = (ego_x + 3.0, 2.6, 10.0, 3.0, 0.0)
        frames.append([fog] if k < 8 else [(ego_x + 5.0 - 1.0 * (k - 8), 3.2)])
    out = run(frames, ego_speed=25.0)
    confirmed_at = 8 + TrackerConfig().confirm_hits - 1
    assert all(1 in t.track_ids.tolist() for t in out[confirmed_at:])


def test_inside_footprint_of_a_yawed_box():
    # a 4 x 2 m footprint at (10, 5) yawed 90 deg: 4 m along y, 2 m along x
    footprint = np.array([[10.0, 5.0, 4.0, 2.0, math.pi / 2]])
    points = np.array([[10.0, 6.9], [10.9, 5.0], [11.1, 5.0], [10.0, 7.1]])
    assert inside_footprint(points, footprint)[:, 0].tolist() == [True, True, False, False]
    assert inside_footprint(points, np.zeros((0, 5))).shape == (4, 0)


def test_confirmation_needs_n_hits_within_m_frames_of_birth():
    # 3 of 6 (the default): hits in frames 0, 2, 5 confirm at 5; 0, 3, 6 never
    def reported(hit_frames):
        return [len(t) for t in run([[(50.0 + 20 * k * DT, 0.0)] if k in hit_frames else []
                                     for k in range(8)], ego_speed=20.0)]  # fmt: skip

    assert reported({0, 2, 5}) == [0, 0, 0, 0, 0, 1, 1, 1]  # coasting after
    assert reported({0, 3, 6}) == [0] * 8
    # the raw stack's tracker reports every detection from its first frame
    assert [len(t) for t in run([[(50.0, 0.0)], [(52.0, 0.0)]], RAW_TRACKER)] == [1, 1]


def test_a_lead_whose_detections_drop_every_other_frame_is_followed_smoothly():
    # the ego at 25 m/s closes on a lead at a constant 20 m/s, 45 m ahead of its
    # front bumper, seen in every other frame only: one track, its speed within 1 m/s
    # of the truth once confirmed, and ACC does it without braking beyond comfort
    rig = rig_preset("car_1x32")
    config = PlannerConfig.for_rig(rig, "car")
    tracker = Tracker(TrackerConfig(), LANES, 3.5)
    from scenarios.pipeline import track_obstacles

    state, planner, actuator = TrackerState(), None, ActuatorState()
    x, v, lead_x = 0.0, 25.0, 45.0 + config.ego_front_m + 2.25
    ids, applied = set(), []
    for k in range(300):
        t = k * DT
        rows = [(lead_x + 20.0 * t, 0.0)] if k % 2 == 0 else []
        state, tracks = tracker.step(state, boxes(rows), t, (x, 0.0), v)
        ids |= set(tracks.track_ids.tolist())
        if len(tracks) and k > 10:
            assert tracks.velocity_mps[0, 0] == pytest.approx(20.0, abs=1.0)
        decision, planner = plan(track_obstacles(tracks, level_pose(x, 0, 0, 0)), v, config,
                                 planner)  # fmt: skip
        actuator = actuate(actuator, decision.accel_mps2, config.limits, DT, decision.emergency)
        a = actuator.accel_mps2
        applied.append(a)
        x, v = x + v * DT + a * DT * DT / 2, max(v + a * DT, 0.0)
    assert ids == {0}
    assert min(applied) >= -EGO_LIMITS["car"].comfort_decel_mps2
    assert v == pytest.approx(20.0, abs=0.3)  # settled behind it


def test_a_confirmed_track_coasts_at_its_predicted_position_then_goes():
    config = TrackerConfig()
    seen = [[(30.0 + 20.0 * k * DT, 0.0)] for k in range(10)]
    out = run([*seen, *[[]] * 14], config, ego_speed=20.0)
    coasting = out[10 : 10 + config.max_missed_frames]
    assert all(t.detection.tolist() == [-1] for t in coasting)
    for k, tracks in enumerate(coasting, start=10):
        assert tracks.center_xy_m[0, 0] == pytest.approx(30.0 + 20.0 * k * DT, abs=0.3)
    assert all(len(t) == 0 for t in out[10 + config.max_missed_frames :])


# --------------------------------------------------------------- assignment
def test_assignment_prefers_more_pairs_then_less_cost():
    cost = np.array([[1.1, 3.5], [0.9, 1.5]])
    # greedy would give detection 0 to track 1 (0.9) and leave track 0 empty
    assert associate(cost, cost <= 1.6, 1.6).tolist() == [0, 1]
    assert associate(cost, cost <= 1.0, 1.0).tolist() == [1, -1]
    assert associate(np.zeros((0, 2)), np.zeros((0, 2), bool), 1.0).tolist() == [-1, -1]


def test_min_cost_assignment_solves_scipys_problem():
    pytest.importorskip("numba")
    from scipy.optimize import linear_sum_assignment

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


# ------------------------------------------------------- determinism, input
def test_same_input_gives_the_same_tracks_and_leaves_the_state_alone():
    rng = np.random.default_rng(7)
    frames = [[tuple(r) for r in rng.uniform(0, 60, (4, 2)) + 2 * k] for k in range(8)]
    first, second = run(frames), run(frames)
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x.track_ids, y.track_ids)
        np.testing.assert_array_equal(x.velocity_mps, y.velocity_mps)
    tracker = Tracker(TrackerConfig(), LANES, 3.5)
    state, _ = tracker.step(TrackerState(), boxes(frames[0]), 0.0, (0.0, 0.0), 25.0)
    before = state.mean.copy()
    again, _ = tracker.step(state, boxes(frames[1]), DT, (2.5, 0.0), 25.0)
    np.testing.assert_array_equal(state.mean, before)  # a new state; the old one untouched
    assert not state.mean.flags.writeable and again is not state


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: TrackerConfig(confirm_hits=3, confirm_window=2), "confirm_hits"),
        (lambda: TrackerConfig(confirm_window=0), "confirm_window"),
        (lambda: TrackerConfig(gate_chi2=0.0), "gate_chi2"),
        (lambda: TrackerConfig(max_missed_frames=1.5), "max_missed_frames"),
        (lambda: TrackerConfig(velocity_prior="moving"), "velocity_prior"),
        (lambda: TrackerConfig(prior_speed_sigma_mps=math.nan), "prior_speed_sigma_mps"),
        (
            lambda: Tracker().step(TrackerState(time_s=1.0), boxes([]), 1.0, (0, 0), 0.0),
            "time_s",
        ),
        (lambda: Tracker().step(TrackerState(), boxes([]), math.nan, (0, 0), 0.0), "time_s"),
    ],
)
def test_bad_input_names_the_field(build, field):
    with pytest.raises(InputError, match=field):
        build()


def test_a_lateral_velocity_is_bounded_by_what_vehicles_do():
    # a box that slides 0.5 m sideways every frame (5 m/s, each step inside the gate):
    # the track follows it, but never at more than max_lateral_speed_mps
    config = TrackerConfig()
    out = run([[(60.0 + 20.0 * k * DT, -6.0 + 0.5 * k)] for k in range(12)], config, 20.0)
    lateral = [t.velocity_mps[0, 1] for t in out if len(t)]
    assert lateral and max(lateral) == pytest.approx(config.max_lateral_speed_mps)


def test_a_box_beyond_the_road_edge_gets_no_lateral_speed_but_a_car_on_the_road_keeps_its():
    # Bushes beyond the left edge (the lanes at 0, 3.5 and -3.5 m, 3.5 m wide: the edge at
    # 5.25 m), their box creeping 0.12 m a frame toward the lane as its points change (the
    # ego passing): a lateral "speed" of 1.2 m/s that, unbounded, predicts them into the
    # lane (the vegetation's phantom brakes)
    bush = [[(40.0, 7.5 - 0.12 * k, 3.0, 1.8)] for k in range(16)]
    speeds = [np.abs(t.velocity_mps[:, 1]).max() for t in run(bush, ego_speed=0.0)[4:]]
    assert max(speeds) == 0.0
    loose = TrackerConfig(off_road_lateral_speed_mps=3.0)
    assert max(np.abs(t.velocity_mps[:, 1]).max() for t in run(bush, loose, ego_speed=0.0)[4:]) > 1
    # a car changing from the left lane into the ego's at 1 m/s keeps its lateral speed
    change = [[(40.0 + 25.0 * k * DT, 3.5 - 1.0 * k * DT)] for k in range(20)]
    lateral = run(change, ego_speed=25.0)[-1].velocity_mps[0, 1]
    assert lateral == pytest.approx(-1.0, abs=0.3)


def test_boxes_are_turned_to_within_the_bound_of_the_roads_heading():
    from sim.tracking import road_aligned

    limit = TrackerConfig().max_yaw_to_road_rad
    yaw = np.array([0.05, 0.3, -1.4, math.pi - 0.3, -math.pi + 0.05, math.pi / 2])
    turned = road_aligned(yaw, limit)
    np.testing.assert_allclose(
        turned[:5], [0.05, limit, -limit, math.pi - limit, -math.pi + 0.05], atol=1e-12
    )
    assert abs(abs(turned[5] % math.pi - math.pi / 2) - (math.pi / 2 - limit)) < 1e-12
    # a 9 m box drawn across the lane over roadside bushes (the vegetation's phantom brakes)
    # is tracked along the road: its footprint no longer reaches across the lanes
    across = [[(47.0, -3.5, 9.0, 1.5, 1.4)]] * 4
    box = run(across, ego_speed=0.0)[-1].box_m[0]
    assert abs(box[2]) == pytest.approx(limit)
    raw = run(across, TrackerConfig(max_yaw_to_road_rad=math.pi / 2), ego_speed=0.0)[-1]
    assert raw.box_m[0, 2] == pytest.approx(1.4)


def test_boxes_without_scores_are_tracked_as_boxes_with_equal_scores():
    # ground-truth boxes or another detector's have no scores: births then rank alike, in
    # detection order (the benchmark's unscored boxes raised a TypeError in the birth rule)
    frames = [[(30.0 + 20.0 * k * DT, 0.0), (31.5 + 20.0 * k * DT, 0.0), (60.0, 3.5)]
              for k in range(6)]  # fmt: skip
    tracker = Tracker(TrackerConfig(), LANES, 3.5)
    scored, unscored = TrackerState(), TrackerState()
    for k, rows in enumerate(frames):
        with_scores = boxes(rows)
        without = Boxes3D(with_scores.centers, with_scores.sizes, with_scores.yaw,
                          with_scores.labels)  # fmt: skip
        scored, a = tracker.step(scored, with_scores, k * DT, (25.0 * k * DT, 0.0), 25.0)
        unscored, b = tracker.step(unscored, without, k * DT, (25.0 * k * DT, 0.0), 25.0)
        assert a.track_ids.tolist() == b.track_ids.tolist()
        np.testing.assert_array_equal(a.center_xy_m, b.center_xy_m)
    assert len(a) == 2  # the duplicate 1.5 m behind the lead started no track

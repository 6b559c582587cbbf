"""sim.control: IDM closed forms, stopping without contact, staged AEB, the predicted path,
the hold, actuation delay and jerk, the two stacks."""

import math
from dataclasses import replace

import numpy as np
import pytest

from adathresh.types import Boxes3D, InputError
from sim.control import (
    EGO_LIMITS,
    STACKS,
    ActuatorState,
    EgoLimits,
    Obstacles,
    PlannerConfig,
    PlannerState,
    actuate,
    delay_steps,
    ego_limits,
    in_path,
    plan,
    stack_preset,
    touches_ego,
)
from sim.lidar import level_pose, rig_preset

DT = 0.1  # the 10 Hz LiDAR frame
CAR = EGO_LIMITS["car"]
BUS = EGO_LIMITS["bus"]
CAR_CONFIG = PlannerConfig.for_rig(rig_preset("car_1x32"), "car")
BUS_CONFIG = PlannerConfig.for_rig(rig_preset("bus_6x32"), "bus")
RAW_CAR = PlannerConfig.for_rig(rig_preset("car_1x32"), "car", "raw")
RAW_BUS = PlannerConfig.for_rig(rig_preset("bus_6x32"), "bus", "raw")


def box(x, y=0.0, speed=math.nan, length=4.5, width=1.8, yaw=0.0, ident=7, lateral=0.0):
    """One obstacle in the vehicle frame."""
    return Obstacles([x], [y], [length], [width], [yaw], [speed], [ident], [lateral])


def decide(obstacles, v, config):
    """One frame's plan from a fresh planner state."""
    return plan(obstacles, v, config)[0]


def equilibrium_gap(v, config):
    """IDM's steady-state bumper gap behind a leader at the ego's speed v."""
    free = 1 - (v / config.desired_speed_mps) ** config.idm_delta
    return (config.jam_gap_m + v * config.time_headway_s) / math.sqrt(free)


def drive(config, lead_x_m, v0, seconds, lead_speed=0.0, known_speed=True):
    """Plan + actuation + an exact point mass, behind one car-sized obstacle.

    ``lead_x_m`` is the obstacle's centre in the vehicle frame at t = 0; it
    moves at ``lead_speed`` (reported to the planner, or NaN when not
    ``known_speed``). Returns per-frame arrays: ego position of the rear
    axle, speed, applied acceleration, gap, emergency flag.
    """
    x, v, state, memory = 0.0, v0, ActuatorState(), PlannerState()
    rows = []
    for k in range(round(seconds / DT)):
        lead = lead_x_m + lead_speed * k * DT
        seen = box(lead - x, speed=lead_speed if known_speed else math.nan)
        p, memory = plan(seen, v, config, memory)
        state = actuate(state, p.accel_mps2, config.limits, DT, p.emergency)
        a = state.accel_mps2
        rows.append((x, v, a, lead - x - 2.25 - config.ego_front_m, p.emergency))
        if a < 0 and v + a * DT <= 0:  # stops within the frame
            x, v = x + v * v / (-2 * a), 0.0
        else:
            x, v = x + v * DT + a * DT * DT / 2, v + a * DT
    return {
        key: np.array(col)
        for key, col in zip(
            ("x", "v", "a", "gap", "emergency"), zip(*rows, strict=True), strict=True
        )
    }


def jerk(accels):
    return np.abs(np.diff(accels, prepend=0.0)) / DT


# ---------------------------------------------------------------- limits
def test_car_defaults_are_nuplans_comfort_bounds():
    # nuPlan devkit, simulation_metric/low_level/ego_lon_acceleration_statistics.yaml
    # and ego_lon_jerk_statistics.yaml; the raw stack brakes fully below its TTC bound
    # (high_level/time_to_collision_within_bound_statistics.yaml)
    assert (CAR.max_accel_mps2, CAR.comfort_decel_mps2, CAR.jerk_mps3) == (2.40, 4.05, 4.13)
    assert RAW_CAR.aeb_full_ttc_s == 0.95
    # PRE-SAFE Brake's stages: partial from about 1.6 s, full from about 0.6 s
    assert (CAR_CONFIG.aeb_partial_ttc_s, CAR_CONFIG.aeb_full_ttc_s) == (1.6, 0.6)
    # the bus brakes more gently at every level than the car
    for name in ("comfort_decel_mps2", "hard_brake_decel_mps2", "max_decel_mps2", "jerk_mps3"):
        assert getattr(BUS, name) < getattr(CAR, name)
    assert BUS.hard_brake_decel_mps2 <= 3.0  # standing passengers lose balance beyond 2.5-3


def test_for_rig_puts_the_front_bumper_ahead_of_the_rear_axle():
    assert CAR_CONFIG.ego_front_m == pytest.approx(4.5 / 2 + 1.35)
    assert BUS_CONFIG.ego_front_m == pytest.approx(12.0 / 2 + 3.5)
    assert BUS_CONFIG.corridor_half_width_m == pytest.approx(2.55 / 2 + 0.5)
    assert BUS_CONFIG.limits is BUS


# ------------------------------------------------------------------- IDM
@pytest.mark.parametrize("v", [5.0, 15.0, 20.0, 24.0])
def test_idm_is_in_equilibrium_at_the_closed_form_gap(v):
    config = CAR_CONFIG
    s_e = equilibrium_gap(v, config)
    front = config.ego_front_m
    at = decide(box(front + s_e + 2.25, speed=v), v, config)
    assert at.accel_mps2 == pytest.approx(0.0, abs=1e-9)
    assert at.gap_m == pytest.approx(s_e)
    assert decide(box(front + 1.1 * s_e + 2.25, speed=v), v, config).accel_mps2 > 0
    assert decide(box(front + 0.9 * s_e + 2.25, speed=v), v, config).accel_mps2 < 0


def test_steady_following_settles_at_the_equilibrium_gap():
    run = drive(CAR_CONFIG, lead_x_m=80.0, v0=20.0, seconds=90.0, lead_speed=20.0)
    assert run["v"][-1] == pytest.approx(20.0, abs=1e-3)
    assert run["gap"][-1] == pytest.approx(equilibrium_gap(20.0, CAR_CONFIG), abs=0.01)
    # comfortable following: within the comfort band and its jerk limit throughout
    assert run["a"].min() >= -CAR.comfort_decel_mps2
    assert jerk(run["a"]).max() <= CAR.jerk_mps3 + 1e-9


@pytest.mark.parametrize("v", [0.0, 10.0, 25.0, 30.0])
def test_free_road_command_is_idm_free_term(v):
    expected = CAR.max_accel_mps2 * (1 - (v / 25.0) ** 4)
    assert decide(Obstacles.empty(), v, CAR_CONFIG).accel_mps2 == pytest.approx(
        max(expected, -CAR.comfort_decel_mps2)  # ACC's authority ends at comfort
    )


def test_free_road_approach_matches_the_closed_form_time():
    # dv/dt = a (1 - (v/v0)^4) from rest reaches u v0 at t = v0 / a * (atanh u + atan u) / 2
    a, v0, u = CAR.max_accel_mps2, 25.0, 0.95
    closed = v0 / a * (math.atanh(u) + math.atan(u)) / 2

    def time_to_95(limits):
        run = drive(replace(CAR_CONFIG, limits=limits), lead_x_m=1e4, v0=0.0, seconds=40.0)
        assert run["v"].max() <= v0 + 0.01  # approaches v0 without overshoot
        assert jerk(run["a"]).max() <= limits.jerk_mps3 + 1e-9
        return np.argmax(run["v"] >= u * v0) * DT

    # an ideal actuator (no delay, a ramp shorter than a frame): the ODE, to one frame
    ideal = replace(CAR, jerk_mps3=100.0, brake_jerk_mps3=100.0, delay_s=0.0)
    assert time_to_95(ideal) == pytest.approx(closed, abs=DT)
    # the car's dead time and jerk-limited start delay it, by at most their lag
    assert closed < time_to_95(CAR) <= closed + CAR.delay_s + a / CAR.jerk_mps3 / 2 + DT


# -------------------------------------------------------------- stopping
@pytest.mark.parametrize("known_speed", [True, False])
def test_raw_stack_stops_behind_a_stopped_car_from_25_mps_at_60_m(known_speed):
    start_gap = 60.0 - 2.25 - RAW_CAR.ego_front_m
    run = drive(RAW_CAR, 60.0, 25.0, 20.0, known_speed=known_speed)
    assert run["v"][-1] < 0.01
    assert run["gap"].min() > 0.5  # no contact
    travelled = run["x"][-1]
    # no shorter than physics allows: dead time at full speed, then full braking
    assert travelled >= 25.0 * CAR.delay_s + 25.0**2 / (2 * CAR.max_decel_mps2)
    assert travelled < start_gap
    # the brake builds up at the brake system's rate, never faster
    assert jerk(run["a"]).max() == pytest.approx(CAR.brake_jerk_mps3)
    assert run["a"].min() >= -CAR.max_decel_mps2


def test_production_stack_stops_at_comfort_from_120_m_and_brakes_hard_only_when_it_must():
    # 120 m: ACC's comfort braking suffices (25^2 / (2 * 4.05) = 77 m plus the lags)
    run = drive(CAR_CONFIG, 120.0, 25.0, 25.0)
    assert run["v"][-1] < 0.01 and run["gap"].min() > 0.5
    assert run["a"].min() >= -CAR.comfort_decel_mps2 and not run["emergency"].any()
    assert jerk(run["a"]).max() <= CAR.jerk_mps3 + 1e-9  # at the comfort jerk throughout
    # 60 m needs 5.4 m/s^2: ACC alone would hit it; the partial stage brakes as hard as
    # stopping needs (at most 7.5 of the 8 m/s^2, with the lags) and stops 2 m short;
    # staged by TTC alone it braked fully at 0.6 s, too late: it hit the car
    run = drive(CAR_CONFIG, 60.0, 25.0, 20.0)
    stages = run["emergency"]
    assert stages.any() and run["gap"].min() > 1.0 and run["v"][-1] < 0.01
    assert -CAR.max_decel_mps2 <= run["a"].min() < -CAR.comfort_decel_mps2
    late = drive(replace(CAR_CONFIG, aeb_brake_threat=False), 60.0, 25.0, 20.0)
    assert late["gap"].min() < 0.0


def test_unknown_speed_plans_exactly_as_stationary():
    for config in (CAR_CONFIG, RAW_CAR):
        for x in (45.0, 90.0, 140.0):
            unknown = decide(box(x), 25.0, config)
            assert unknown == decide(box(x, speed=0.0), 25.0, config)
            assert unknown.accel_mps2 < decide(box(x, speed=25.0), 25.0, config).accel_mps2


def test_bus_stops_from_120_m_with_its_gentler_limits():
    run = drive(RAW_BUS, 120.0, 25.0, 30.0)
    assert run["v"][-1] < 0.01 and run["gap"].min() > 0.5
    assert run["a"].min() == pytest.approx(-BUS.max_decel_mps2)
    assert jerk(run["a"]).max() <= BUS.brake_jerk_mps3 + 1e-9
    assert run["x"][-1] >= 25.0 * BUS.delay_s + 25.0**2 / (2 * BUS.max_decel_mps2)
    # the same stopped car at 60 m, which the car handles, is too close for the bus
    assert drive(RAW_BUS, 60.0, 25.0, 30.0)["gap"].min() <= 0.0


@pytest.mark.parametrize("limits", [CAR, BUS], ids=["car", "bus"])
def test_full_brake_stopping_distance_matches_the_closed_form(limits):
    # dead time tau, a linear ramp to a_max at jerk j (t_r = a / j), then a_max:
    # s = v t0 + v t_r - j t_r^3 / 6 + (v - j t_r^2 / 2)^2 / (2 a). The frame-held
    # ramp is the linear one shifted half a frame earlier: t0 = tau - dt / 2.
    v0, a, j = 25.0, limits.max_decel_mps2, limits.brake_jerk_mps3
    t_r, t0 = a / j, limits.delay_s - DT / 2
    expected = v0 * t0 + v0 * t_r - j * t_r**3 / 6 + (v0 - j * t_r**2 / 2) ** 2 / (2 * a)
    x, v, state = 0.0, v0, ActuatorState()
    while v > 0:
        state = actuate(state, -a, limits, DT)
        acc = state.accel_mps2
        if acc < 0 and v + acc * DT <= 0:
            x, v = x + v * v / (-2 * acc), 0.0
        else:
            x, v = x + v * DT + acc * DT * DT / 2, v + acc * DT
    assert x == pytest.approx(expected, abs=0.05)


# ------------------------------------------------------------- actuation
@pytest.mark.parametrize(
    ("delay_s", "dt_s", "steps"),
    [(0.0, 0.1, 0), (0.2, 0.1, 2), (0.3, 0.1, 3), (0.5, 0.1, 5), (0.2, 0.05, 4)],
)
def test_delay_is_exactly_the_configured_number_of_steps(delay_s, dt_s, steps):
    limits = EgoLimits("test", 2.0, 3.0, 4.0, 8.0, 4.0, 20.0, delay_s)
    assert delay_steps(delay_s, dt_s) == steps
    state, applied = ActuatorState(), []
    for k in range(20):
        state = actuate(state, -1.0 if k >= 5 else 0.0, limits, dt_s)
        applied.append(state.accel_mps2)
    assert np.flatnonzero(applied)[0] == 5 + steps


def test_jerk_limit_ramps_at_the_comfort_rate_and_brakes_at_the_brake_rate():
    limits = EgoLimits("test", 2.0, 3.0, 4.0, 8.0, 4.0, 20.0, 0.0)
    state, up = ActuatorState(), []
    for _ in range(8):
        state = actuate(state, 2.0, limits, DT)
        up.append(state.accel_mps2)
    np.testing.assert_allclose(up, [0.4, 0.8, 1.2, 1.6, 2.0, 2.0, 2.0, 2.0])
    down = []
    for _ in range(6):
        state = actuate(state, -8.0, limits, DT)  # beyond comfort: the brake's rate
        down.append(state.accel_mps2)
    np.testing.assert_allclose(down, [0.0, -2.0, -4.0, -6.0, -8.0, -8.0])
    state = actuate(state, -50.0, limits, DT)  # clipped to the maximum deceleration
    assert state.accel_mps2 == -8.0
    released = []
    for _ in range(5):  # released at the brake's rate down to comfort (3), then the comfort jerk
        state = actuate(state, 0.0, limits, DT)
        released.append(state.accel_mps2)
    np.testing.assert_allclose(released, [-6.0, -4.0, -2.0, -1.6, -1.2])


# --------------------------------------------------------------- in path
def test_footprint_overlap_decides_in_path_not_the_centre():
    h = 1.8 / 2 + 0.5  # the car's half width and the corridor margin
    half_w = 0.9
    assert in_path(box(40.0, y=h + half_w - 0.01), CAR_CONFIG)[0][0]  # edge 1 cm inside
    assert not in_path(box(40.0, y=h + half_w + 0.01), CAR_CONFIG)[0][0]  # edge 1 cm outside
    assert not in_path(box(40.0, y=-(h + half_w + 0.01)), CAR_CONFIG)[0][0]
    # turned across the lane, the same box reaches 2.25 m sideways
    assert in_path(box(40.0, y=h + 2.0, yaw=math.pi / 2), CAR_CONFIG)[0][0]
    assert not in_path(box(40.0, y=h + 2.0), CAR_CONFIG)[0][0]


def test_an_obstacle_just_outside_the_corridor_is_ignored():
    h = 1.4  # the car's corridor: half its 1.8 m width and 0.5 m
    for config, brake in ((CAR_CONFIG, CAR.comfort_decel_mps2), (RAW_CAR, CAR.max_decel_mps2)):
        outside = decide(box(30.0, y=h + 0.9 + 0.01, speed=25.0), 25.0, config)
        assert outside == decide(Obstacles.empty(), 25.0, config)
        assert outside.cause_id == -1 and outside.gap_m == math.inf
        inside = decide(box(30.0, y=h + 0.9 - 0.01), 25.0, config)
        assert inside.cause_id == 7 and inside.accel_mps2 == -brake


def test_gap_is_between_bumpers_and_ttc_from_the_closing_speed():
    front = CAR_CONFIG.ego_front_m
    p = decide(box(front + 30.0 + 2.25, speed=15.0), 25.0, CAR_CONFIG)
    assert p.gap_m == pytest.approx(30.0)
    assert p.ttc_s == pytest.approx(30.0 / 10.0)
    assert not p.emergency
    # the raw stack, below 0.95 s: at once the maximum, attributed to the obstacle
    p = decide(box(front + 9.0 + 2.25, speed=15.0), 25.0, RAW_CAR)
    assert p.ttc_s == pytest.approx(0.9)
    assert p.emergency and p.accel_mps2 == -CAR.max_decel_mps2 and p.cause_id == 7
    # an obstacle pulling away has no TTC
    assert decide(box(front + 9.0 + 2.25, speed=30.0), 25.0, CAR_CONFIG).ttc_s == math.inf


def test_obstacles_behind_the_bumper_or_beyond_the_lookahead_are_ignored():
    front, reach = CAR_CONFIG.ego_front_m, CAR_CONFIG.lookahead_m
    mask, gaps, _ = in_path(
        Obstacles(
            [front - 2.3, front - 2.0, front + reach + 2.2, front + reach + 2.3],
            [0.0] * 4,
            [4.5] * 4,
            [1.8] * 4,
            [0.0] * 4,
            [0.0] * 4,
            [1, 2, 3, 4],
        ),
        RAW_CAR,
    )
    assert mask.tolist() == [False, True, True, False]
    assert gaps[1] == 0.0  # overlapping the bumper: contact, TTC 0
    assert decide(box(front - 2.0), 10.0, RAW_CAR).emergency
    touching = decide(box(front - 2.0, speed=30.0), 10.0, RAW_CAR)  # even pulling away
    assert touching.ttc_s == 0.0 and touching.emergency


def test_a_stopped_lead_the_ego_brakes_for_stays_in_the_path_at_contact():
    # traced in 50 m fog (fog-50m-stopped-car-car, seed 6, paper): 0.2 m from the stopped
    # car at 3.5 m/s, the track's rear reached behind the bumper, the forward-only path
    # lost it and the command turned to +2.4 m/s^2 into the car
    front, v = CAR_CONFIG.ego_front_m, 3.5
    state = PlannerState()
    for gap in (2.0, 1.0, 0.4):
        p, state = plan(box(front + gap + 2.25, speed=0.0), v, CAR_CONFIG, state)
    assert p.aeb_stage > 0 and state.below_counts
    contact, _ = plan(box(front - 0.3 + 2.25, speed=0.0), v, CAR_CONFIG, state)
    assert contact.accel_mps2 == -CAR.max_decel_mps2 and contact.gap_m == 0.0
    # the same box without the braking before it is the ego's own clutter: not a lead
    assert decide(box(front - 0.3 + 2.25, speed=0.0), v, CAR_CONFIG).accel_mps2 > 0
    # and a box centred behind the bumper leaves the path even while braking for it
    behind, _ = plan(box(front - 0.1, speed=0.0), v, CAR_CONFIG, state)
    assert behind.gap_m == math.inf


def test_cause_is_the_obstacle_that_sets_the_command():
    front = CAR_CONFIG.ego_front_m
    near_fast = (front + 12.0 + 2.25, 0.0, 24.0, 1)  # close but hardly closing
    far_stopped = (front + 60.0 + 2.25, 0.0, 0.0, 2)  # far but stopped
    x, y, speed, ids = zip(near_fast, far_stopped, strict=True)
    both = Obstacles(x, y, [4.5, 4.5], [1.8, 1.8], [0.0, 0.0], speed, ids)
    p = decide(both, 25.0, CAR_CONFIG)
    alone = [
        decide(box(xi, speed=si, ident=i), 25.0, CAR_CONFIG)
        for xi, si, i in zip(x, speed, ids, strict=True)
    ]
    assert p.accel_mps2 == min(q.accel_mps2 for q in alone)
    assert p.cause_id == min(alone, key=lambda q: q.accel_mps2).cause_id
    assert p.gap_m == pytest.approx(12.0)  # the nearest, whoever binds


def test_from_boxes_reads_footprints():
    boxes = Boxes3D([[20.0, 1.0, 0.8]], [[4.0, 2.0, 1.6]], [0.1], ["Car"])
    obstacles = Obstacles.from_boxes(boxes)
    assert (obstacles.x_m[0], obstacles.y_m[0], obstacles.length_m[0]) == (20.0, 1.0, 4.0)
    assert obstacles.ids.tolist() == [0] and math.isnan(obstacles.speed_mps[0])
    assert len(Obstacles.from_boxes(Boxes3D.empty())) == 0


def test_from_world_moves_footprints_and_velocities_into_the_vehicle_frame():
    turn = math.radians(30.0)  # the ego heads 30 degrees left of the world's x
    c, s = math.cos(turn), math.sin(turn)
    obstacles = Obstacles.from_world(
        [100.0 + 20.0 * c, 100.0],  # 20 m straight ahead; 10 m along the world's y
        [4.0 + 20.0 * s, 14.0],
        [4.5, 4.5],
        [1.8, 1.8],
        [turn, math.radians(-170.0)],
        [[10.0 * c, 10.0 * s], [np.nan, np.nan]],
        [3, 4],
        level_pose(100.0, 4.0, 0.0, turn),
    )
    np.testing.assert_allclose(obstacles.x_m, [20.0, 10.0 * s])
    np.testing.assert_allclose(obstacles.y_m, [0.0, 10.0 * c], atol=1e-12)
    np.testing.assert_allclose(obstacles.yaw_rad, [0.0, math.radians(160.0)], atol=1e-12)
    assert obstacles.speed_mps[0] == pytest.approx(10.0) and math.isnan(obstacles.speed_mps[1])
    assert obstacles.lateral_speed_mps[0] == pytest.approx(0.0, abs=1e-12)
    assert decide(obstacles, 10.0, CAR_CONFIG).cause_id == 3  # the one straight ahead
    assert not obstacles.accel_mps2.any() and not obstacles.accel_sigma_mps2.any()
    braking = Obstacles.from_world(
        [120.0], [4.0], [4.5], [1.8], [0.0], [[10.0, 0.0]], [3], level_pose(100.0, 4.0, 0.0, turn),
        acceleration_mps2=[[-6.0, 0.0]], acceleration_sigma_mps2=[[1.0, 0.0]],
    )  # fmt: skip
    assert braking.accel_mps2[0] == pytest.approx(-6.0 * c)  # along the ego's heading
    assert braking.accel_sigma_mps2[0] == pytest.approx(c)


def test_touches_ego_by_separating_axes():
    front, half_w = CAR_CONFIG.ego_front_m, CAR_CONFIG.ego_width_m / 2  # ego: x in [-0.9, 3.6]
    touching = [
        box(front + 2.25 - 0.01),  # overlapping the front bumper by 1 cm
        box(front - 4.5 - 2.25 + 0.01),  # just into the rear bumper
        box(1.0, y=half_w + 0.9 - 0.01),  # alongside, overlapping by 1 cm
    ]
    apart = [box(front + 2.25 + 0.01), box(1.0, y=half_w + 0.9 + 0.01)]
    assert all(touches_ego(o, CAR_CONFIG, 4.5)[0] for o in touching)
    assert not any(touches_ego(o, CAR_CONFIG, 4.5)[0] for o in apart)
    # a 2 m square turned 45 degrees, its edge facing the ego's front-left corner P
    # from d along the diagonal: apart iff d > 1 (its half side), while the
    # bounding boxes overlap for every d < 2
    corner, diagonal = np.array([front, half_w]), np.array([1.0, 1.0]) / math.sqrt(2)
    for d, touches in ((1.05, False), (0.95, True), (1.9, False)):
        for sign in (1.0, -1.0):  # the front-left and the front-right corner
            x, y = (corner + d * diagonal) * [1.0, sign]
            square = box(x, y=y, length=2.0, width=2.0, yaw=math.pi / 4)
            assert touches_ego(square, CAR_CONFIG, 4.5)[0] == touches
    # the same square ahead of the bumper or beside the body, reaching sqrt(2) m:
    # there only the ego's own axes separate it
    reach, centre_x = math.sqrt(2), front - 4.5 / 2
    for gap, touches in ((0.05, False), (-0.05, True)):
        ahead = box(front + reach + gap, length=2.0, width=2.0, yaw=math.pi / 4)
        beside = box(centre_x, y=half_w + reach + gap, length=2.0, width=2.0, yaw=math.pi / 4)
        assert touches_ego(ahead, CAR_CONFIG, 4.5)[0] == touches
        assert touches_ego(beside, CAR_CONFIG, 4.5)[0] == touches


# ------------------------------------------------------------------ AEB
def test_aeb_stages_engage_on_the_same_obstacle_two_frames_in_a_row():
    front, v = CAR_CONFIG.ego_front_m, 20.0
    by_ttc = replace(CAR_CONFIG, aeb_brake_threat=False)  # the TTC stages alone
    state, stages = PlannerState(), []
    # a stopped obstacle whose TTC falls 2.0, 1.5, 1.4, 0.55, 0.5 s (gap = v * TTC)
    for ttc in (2.0, 1.5, 1.4, 0.55, 0.5):
        p, state = plan(box(front + v * ttc + 2.25, speed=0.0), v, by_ttc, state)
        stages.append((p.aeb_stage, p.accel_mps2))
    partial = -CAR_CONFIG.aeb_partial_share * CAR.max_decel_mps2
    assert [s for s, _ in stages] == [0, 0, 1, 1, 2]
    assert stages[2][1] == pytest.approx(min(partial, -CAR.comfort_decel_mps2))
    assert stages[4][1] == -CAR.max_decel_mps2
    # one frame below the threshold, or two different obstacles one frame each: no stage
    state = PlannerState()
    for ident in (1, 2, 3):
        p, state = plan(box(front + v * 0.5 + 2.25, speed=0.0, ident=ident), v, by_ttc, state)
        assert p.aeb_stage == 0 and p.accel_mps2 == -CAR.comfort_decel_mps2
    # the raw stack brakes fully in the first frame below its 0.95 s
    assert decide(box(front + v * 0.9 + 2.25, speed=0.0), v, RAW_CAR).aeb_stage == 2


def test_the_aeb_threat_is_the_threshold_over_the_ttc_or_the_need_over_the_acc():
    front, v = CAR_CONFIG.ego_front_m, 20.0
    threshold = max(CAR_CONFIG.aeb_partial_ttc_s, CAR_CONFIG.aeb_full_ttc_s)
    by_ttc = replace(CAR_CONFIG, aeb_brake_threat=False)
    for ttc in (4.0, 1.6, 0.8):  # a stopped obstacle in the lane, gap = v * TTC
        p = decide(box(front + v * ttc + 2.25, speed=0.0), v, by_ttc)
        assert p.aeb_threat == pytest.approx(threshold / ttc)
    # with the brake threat: the need v^2 / (2 (gap - s0)) over the ACC's authority
    gap = v * 4.0
    need = v**2 / (2 * (gap - CAR_CONFIG.jam_gap_m))
    p = decide(box(front + gap + 2.25, speed=0.0), v, CAR_CONFIG)
    assert p.aeb_threat == pytest.approx(max(threshold / 4.0, need / CAR_CONFIG.acc_decel_mps2))
    # beside the lane (no AEB target), on a free road, or 1 cm ahead (capped)
    from sim.control import THREAT_CAP

    assert decide(box(front + v * 0.8 + 2.25, y=3.5, speed=0.0), v, by_ttc).aeb_threat == 0.0
    entering = decide(box(front + v * 0.8 + 2.25, y=2.6, speed=0.0, lateral=-1.0), v, by_ttc)
    assert entering.ttc_s == pytest.approx(0.8) and entering.aeb_threat == 0.0  # ACC's, not AEB's
    assert decide(box(1e3, speed=30.0), v, by_ttc).aeb_threat == 0.0
    assert decide(box(front + 2.25 + 0.01, speed=0.0), v, by_ttc).aeb_threat == THREAT_CAP


def test_required_deceleration_closed_form():
    from sim.control import required_deceleration

    need = required_deceleration([50.0, 10.0, 1.0, 30.0], [14.0, 14.0, 5.0, -3.0], 2.0)
    assert need[0] == pytest.approx(14.0**2 / (2 * 48.0))
    assert need[1] == pytest.approx(14.0**2 / 16.0)
    assert need[2] == math.inf and need[3] == 0.0  # within the margin; moving away


def closest_gap(gap_m, ego_mps, lead_mps, lead_decel, ego_decel):
    """The smallest bumper gap while both brake at constant decelerations to a standstill
    (no reversing), stepped at 0.1 ms."""
    t = np.arange(0.0, 60.0, 1e-4)

    def travel(v, a):
        stop = v / a if a > 0 else np.inf
        tt = np.minimum(t, stop)
        return v * tt - a * tt * tt / 2

    return float((gap_m + travel(lead_mps, lead_decel) - travel(ego_mps, ego_decel)).min())


@pytest.mark.parametrize(
    "gap, ego, lead, decel",
    [(20.0, 30.0, 20.0, 1.0),  # the ego closes in while the lead still moves
     (35.4, 22.9, 19.0, 6.0),  # the lead stops first: the braking-lead case, 1 s in
     (60.0, 25.0, 25.0, 6.0)],  # not closing yet, but the lead will stop
)  # fmt: skip
def test_required_deceleration_of_a_braking_lead_keeps_exactly_the_margin(gap, ego, lead, decel):
    # Brannstrom et al. 2010's required deceleration with the lead's own braking: at it,
    # the closest approach is the margin (s0 = 2 m), to a centimetre; 2 % less and the ego
    # comes closer than that
    from sim.control import required_deceleration

    need = float(required_deceleration([gap], [ego - lead], 2.0, [lead], [decel])[0])
    assert closest_gap(gap, ego, lead, decel, need) == pytest.approx(2.0, abs=0.01)
    assert closest_gap(gap, ego, lead, decel, 0.98 * need) < 1.9
    # the same lead at constant speed (no deceleration given, or 0) needs only the closing's
    plain = required_deceleration([gap], [ego - lead], 2.0)
    assert required_deceleration([gap], [ego - lead], 2.0, [lead], [0.0]) == plain
    assert plain[0] == pytest.approx(max(ego - lead, 0.0) ** 2 / (2 * (gap - 2.0)))


def test_a_braking_lead_engages_the_partial_stage_while_its_closing_speed_does_not():
    # 1 s after the braking-lead scenario's lead began braking at 6 m/s^2 (the ego at
    # 22.9 m/s, the lead at 19.0, 35.4 m ahead): stopping behind it needs 4.13 m/s^2, more
    # than ACC's 4.05; the closing speed alone says 0.23. A track's -5.0 +- 1.2 m/s^2
    # counts as 3.8 (one standard deviation less) and a -0.5 +- 1.2 as none
    v, gap = 22.9, 35.4
    x = CAR_CONFIG.ego_front_m + gap + 2.25

    def lead(accel, sigma=0.0):
        return Obstacles([x], [0.0], [4.5], [1.8], [0.0], [19.0], [7], accel_mps2=[accel],
                         accel_sigma_mps2=[sigma])  # fmt: skip

    def stages(obstacles):
        state, out = PlannerState(), []
        for _ in range(2):
            decision, state = plan(obstacles, v, CAR_CONFIG, state)
            out.append(decision.aeb_stage)
        return out

    assert stages(lead(-6.0)) == [0, 1]  # two frames in a row engage it
    assert stages(lead(0.0)) == [0, 0] and stages(lead(-0.5, 1.2)) == [0, 0]
    assert stages(lead(-5.0, 1.2)) == [0, 0]  # 3.8 after the shrink: within ACC's authority
    assert stages(lead(-7.2, 1.2)) == [0, 1]  # 6.0 after it


def test_a_stopped_ego_never_engages_emergency_braking():
    # stopped 1.1 m behind a stopped car (within s0) whose track still reads -0.6 m/s:
    # the brake threat is infinite, but braking moves nothing; the hold brakes
    stopped = box(CAR_CONFIG.ego_front_m + 1.1 + 2.25, speed=-0.6)
    state = PlannerState()
    for _ in range(3):
        decision, state = plan(stopped, 0.0, CAR_CONFIG, state)
        assert decision.aeb_stage == 0 and decision.aeb_threat == 0.0
    assert plan(stopped, 5.0, CAR_CONFIG, state)[0].aeb_threat > 1.0  # moving, it would


def test_the_partial_stage_brakes_as_hard_as_stopping_needs_beyond_the_acc():
    # The bus (comfort 1.5, partial stage 2, maximum 4 m/s^2) first sees a stopped car
    # 48.8 m ahead at 14 m/s: stopping s0 = 4.3 m short needs 2.2 m/s^2, more than ACC
    # may brake; before, it braked at 1.5 until the full stage at TTC 0.6 s and hit the
    # car at 7.7 m/s in every one of 45 seeds
    bus = PlannerConfig.for_rig(rig_preset("bus_6x32"), "bus")
    front, v, gap = bus.ego_front_m, 14.0, 48.8
    need = v**2 / (2 * (gap - bus.jam_gap_m))
    assert bus.acc_decel_mps2 < need < bus.limits.max_decel_mps2
    state = PlannerState()
    first, state = plan(box(front + gap + 2.25, speed=0.0), v, bus, state)
    second, state = plan(box(front + gap + 2.25 - 1.4, speed=0.0), v, bus, state)
    assert first.aeb_stage == 0 and first.accel_mps2 == -bus.acc_decel_mps2
    assert second.aeb_stage == 1
    assert -second.accel_mps2 == pytest.approx(
        max(
            bus.aeb_partial_share * bus.limits.max_decel_mps2,
            v**2 / (2 * (gap - 1.4 - bus.jam_gap_m)),
        )  # fmt: skip
    )
    # a need beyond the maximum brakes at the maximum; without the threat, ACC's 1.5
    late, _ = plan(box(front + 12.0 + 2.25, speed=0.0), v, bus, state)
    assert late.accel_mps2 == -bus.limits.max_decel_mps2
    off = replace(bus, aeb_brake_threat=False)
    state = PlannerState()
    for shift in (0.0, 1.4):
        p, state = plan(box(front + gap + 2.25 - shift, speed=0.0), v, off, state)
    assert p.aeb_stage == 0 and p.accel_mps2 == -bus.acc_decel_mps2


def test_an_aeb_stage_builds_up_at_the_brake_systems_rate_even_within_the_comfort_band():
    limits = replace(CAR, delay_s=0.0)
    comfort, brake = ActuatorState(), ActuatorState()
    for _ in range(3):
        comfort = actuate(comfort, -4.0, limits, DT)  # ACC: the comfort jerk
        brake = actuate(brake, -4.0, limits, DT, emergency=True)  # AEB: the brake's jerk
    assert comfort.accel_mps2 == pytest.approx(-3 * CAR.jerk_mps3 * DT)
    assert brake.accel_mps2 == -4.0


# ------------------------------------------------------------ predicted path
def test_a_cut_in_is_in_path_before_it_crosses_the_line_and_a_lane_keeper_is_not():
    h, v = 1.4, 25.0  # the car's corridor half width
    beside = 3.5  # the next lane's centre; its near edge 2.6 m out, 1.2 m beyond the corridor
    ahead = CAR_CONFIG.ego_front_m + 20.0 + 2.25
    keeping = box(ahead, y=beside, speed=20.0)
    cutting = box(ahead, y=beside, speed=20.0, lateral=-1.0)  # 1 m/s toward the ego lane
    assert not in_path(keeping, CAR_CONFIG, v)[0][0]
    # it reaches the corridor in (3.5 - 0.9 - 1.4) / 1.0 = 1.2 s, within the 3 s horizon
    mask, gap, entry = in_path(cutting, CAR_CONFIG, v)
    assert mask[0] and entry[0] == pytest.approx(1.2) and gap[0] == pytest.approx(20.0)
    assert not in_path(cutting, RAW_CAR, v)[0][0]  # the raw stack sees the box only
    slow = box(ahead, y=beside, speed=20.0, lateral=-0.3)  # 4 s to the corridor: not yet
    assert not in_path(slow, CAR_CONFIG, v)[0][0]
    assert in_path(box(ahead, y=h + 0.5, speed=20.0), CAR_CONFIG, v)[0][0]  # overlapping now

    # a lateral speed counts beyond two of its standard deviations: 1.0 +- 0.2 m/s does
    # (0.6 m/s sure: 2 s to the line), 0.4 +- 0.3 m/s is no evidence of a cut-in
    def drifting(lateral, sigma):
        return Obstacles([ahead], [beside], [4.5], [1.8], [0.0], [20.0], [7], [lateral], [sigma])

    assert in_path(drifting(-1.0, 0.2), CAR_CONFIG, v)[2][0] == pytest.approx(2.0)
    assert not in_path(drifting(-0.4, 0.3), CAR_CONFIG, v)[0][0]
    # a car 1 m ahead in the next lane, 1 m/s slower, drifting toward the lane at 0.6 m/s:
    # it crosses the line after (3.5 - 0.9 - 1.4) / 0.6 = 2 s, when it is behind the
    # bumper (no forward target); 3 m ahead it is still ahead then (TTC 3 s > 2 s)
    near = box(CAR_CONFIG.ego_front_m + 2.25 + 1.0, y=beside, speed=v - 1.0, lateral=-0.6)
    assert not in_path(near, CAR_CONFIG, v)[0][0]
    ahead3 = box(CAR_CONFIG.ego_front_m + 2.25 + 3.0, y=beside, speed=v - 1.0, lateral=-0.6)
    p = decide(ahead3, v, CAR_CONFIG)
    assert p.gap_m == pytest.approx(3.0) and p.ttc_s == pytest.approx(3.0) and not p.emergency
    # the same at the ego's speed never closes: no TTC, whenever it crosses the line
    same = box(CAR_CONFIG.ego_front_m + 2.25 + 3.0, y=beside, speed=v, lateral=-0.6)
    assert decide(same, v, CAR_CONFIG).ttc_s == math.inf
    # AEB brakes only for a target in the corridor: a car 2 m ahead closing at 2 m/s (TTC
    # 1 s), 0.3 s from the line, is answered by ACC at comfort; once across it, by AEB
    state = PlannerState()
    close = box(CAR_CONFIG.ego_front_m + 4.25, y=h + 0.9 + 0.18, speed=v - 2.0, lateral=-0.6)
    for _ in range(3):
        p, state = plan(close, v, CAR_CONFIG, state)
        assert p.ttc_s == pytest.approx(1.0) and p.aeb_stage == 0
        assert p.accel_mps2 == -CAR.comfort_decel_mps2
    across = box(CAR_CONFIG.ego_front_m + 4.25, y=h + 0.9 - 0.1, speed=v - 2.0)
    for stage in (0, 1):
        p, state = plan(across, v, CAR_CONFIG, state)
        assert p.aeb_stage == stage
    # a box alongside, reaching into the corridor and behind the bumper (a template box
    # grown forward from a bus in the next lane, fog around the ego): not in the path of
    # a forward stack; the raw stack brakes fully for it
    alongside = box(CAR_CONFIG.ego_front_m, y=h + 0.9 - 0.1, speed=v - 1.0, length=12.0)
    assert not in_path(alongside, CAR_CONFIG, v)[0][0]
    assert decide(alongside, v, CAR_CONFIG) == decide(Obstacles.empty(), v, CAR_CONFIG)
    assert decide(alongside, v, RAW_CAR).aeb_stage == 2
    # the same car 2 m/s slower is behind the bumper by then: not in the path at all
    assert not in_path(box(CAR_CONFIG.ego_front_m, y=beside, speed=v - 2.0, lateral=-0.6),
                       CAR_CONFIG, v)[0][0]  # fmt: skip


# ------------------------------------------------------------------ hold
def test_the_hold_releases_on_a_path_clear_for_one_second_and_the_raw_one_never():
    front = CAR_CONFIG.ego_front_m
    stopped = box(front + 1.5 + 2.25, speed=0.0)  # 1.5 m ahead, inside IDM's jam gap
    for config, releases in ((CAR_CONFIG, True), (RAW_CAR, False)):
        p, state = plan(stopped, 0.1, config, PlannerState())
        assert state.holding
        commands = []
        for _ in range(15):  # then the road is clear
            p, state = plan(Obstacles.empty(), 0.0, config, state)
            commands.append(p.accel_mps2 > 0)
        release = round(config.hold_release_s / DT) if releases else None
        assert commands == [k + 1 >= release if releases else False for k in range(15)]
    # an obstacle driving off releases both at once
    for config in (CAR_CONFIG, RAW_CAR):
        _, state = plan(stopped, 0.1, config, PlannerState())
        p, state = plan(box(front + 3.0 + 2.25, speed=2.0), 0.0, config, state)
        assert not state.holding and p.accel_mps2 > -config.hold_decel_mps2


def test_after_a_phantom_stop_the_ego_drives_on_once_the_path_is_clear():
    # with the actuator in the loop: a phantom obstacle standing 80 m ahead for 14 s brakes
    # the ego (20 m/s) to a stop at comfort; it vanishes; 1 s later the hold releases and
    # the ego moves off (the actuator's dead time must not re-engage the hold it released)
    config = CAR_CONFIG
    x, v, actuator, state = 0.0, 20.0, ActuatorState(), PlannerState()
    ghost = config.ego_front_m + 80.0 + 2.25
    speeds = []
    for k in range(200):
        seen = box(ghost - x, speed=0.0) if k < 140 else Obstacles.empty()
        p, state = plan(seen, v, config, state)
        actuator = actuate(actuator, p.accel_mps2, config.limits, DT, p.emergency)
        a = actuator.accel_mps2
        x, v = x + max(v * DT + a * DT * DT / 2, 0.0), max(v + a * DT, 0.0)
        speeds.append(v)
    assert max(speeds[120:140]) == 0.0  # stopped for the phantom, and held
    assert speeds[140 + 10 + 5] > 0.0 and speeds[-1] > 2.0  # released, and on its way


def test_the_stacks_are_named_and_documented():
    assert list(STACKS) == ["production", "raw"]
    assert stack_preset("raw").tracker.confirm_hits == 1 and STACKS["production"].summary


# ------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: EgoLimits("x", 2.0, 5.0, 4.0, 8.0, 4.0, 20.0, 0.2), "comfort_decel_mps2"),
        (lambda: EgoLimits("x", 2.0, 3.0, 9.0, 8.0, 4.0, 20.0, 0.2), "hard_brake_decel_mps2"),
        (lambda: EgoLimits("x", 2.0, 3.0, 4.0, 8.0, -4.0, 20.0, 0.2), "jerk_mps3"),
        (lambda: EgoLimits("x", 2.0, 3.0, 4.0, 8.0, 4.0, 3.0, 0.2), "EgoLimits.jerk_mps3"),
        (lambda: EgoLimits("", 2.0, 3.0, 4.0, 8.0, 4.0, 20.0, 0.2), "EgoLimits.name"),
        (lambda: EgoLimits("x", math.nan, 3.0, 4.0, 8.0, 4.0, 20.0, 0.2), "max_accel_mps2"),
        (lambda: EgoLimits("x", 2.0, 3.0, 4.0, 8.0, 4.0, 20.0, 5.0), "delay_s"),
        (lambda: PlannerConfig(desired_speed_mps=0.0), "desired_speed_mps"),
        (lambda: PlannerConfig(corridor_margin_m=-0.1), "corridor_margin_m"),
        (lambda: PlannerConfig(aeb_full_ttc_s="1"), "aeb_full_ttc_s"),
        (lambda: PlannerConfig(aeb_partial_ttc_s=0.5, aeb_full_ttc_s=1.0), "aeb_full_ttc_s"),
        (lambda: PlannerConfig(hold_release_s=-1.0), "hold_release_s"),
        (lambda: PlannerConfig.for_rig(rig_preset("car_1x32"), "car", "fast"), "raw"),
        (lambda: PlannerConfig(limits="car"), "limits"),
        (lambda: ego_limits("truck"), "car, van, bus"),
        (lambda: plan(Obstacles.empty(), -1.0, CAR_CONFIG), "ego_speed_mps"),
        (lambda: plan(Obstacles.empty(), math.nan, CAR_CONFIG), "ego_speed_mps"),
        (lambda: box(10.0, speed=math.inf), "speed_mps"),
        (lambda: box(10.0, width=0.0), "width_m"),
        (lambda: Obstacles([1.0], [0.0], [4.0], [2.0], [0.0], [0.0], [1.5]), "ids"),
        (lambda: Obstacles([1.0, 2.0], [0.0], [4.0], [2.0], [0.0], [0.0], [1]), "y_m"),
        (lambda: actuate(ActuatorState(0.0, ((0.0, False),) * 5), 0.0, CAR, DT), "pending"),
        (lambda: actuate(ActuatorState(), 0.0, CAR, 0.0), "dt_s"),
    ],
)
def test_bad_input_names_the_field(build, field):
    with pytest.raises(InputError, match=field):
        build()

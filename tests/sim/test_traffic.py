"""sim.traffic: frame conversion, determinism, validation, ego control, scenarios."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from adathresh.types import InputError
from sim.traffic import (
    DRIVER_MODELS,
    SCENARIO_NAMES,
    SPAWN_GAP_M,
    VEHICLE_CLASSES,
    HighwayTraffic,
    RoadGeometry,
    TrafficConfig,
    highway_to_world,
    make_scenario,
    spawn_layout,
    verify_highway_env,
)

DT = 0.1  # default policy period


def run(traffic, accels):
    """States after each command of ``accels`` (after a reset done by the caller)."""
    return [traffic.step(a) for a in accels]


@pytest.fixture(scope="module")
def empty_road():
    """The ego alone in lane 1 of 3 at 25 m/s."""
    return HighwayTraffic(TrafficConfig(ego_lane=1), make_scenario("empty-road"))


# ----------------------------------------------------------------- frames
def test_import_leaves_highway_env_unloaded():
    code = "import sys, sim.traffic; sys.exit('highway_env' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_highway_to_world_mirrors_y_heading_and_lateral_velocity():
    pose = highway_to_world(12.0, 4.0, 0.1, 20.0, 3.0)
    assert pose == (12.0, -4.0, -0.1, 20.0, -3.0)
    assert math.copysign(1.0, highway_to_world(0.0, 0.0).y) == 1.0  # no -0.0
    assert highway_to_world(0.0, 0.0, 3.5).yaw == pytest.approx(2 * math.pi - 3.5)


def test_highway_vehicle_appears_mirrored_in_the_state(empty_road):
    state = empty_road.reset(seed=0)
    ego_hw = empty_road._env.vehicle
    assert ego_hw.position[1] == 4.0 and ego_hw.lane_index[2] == 1
    assert (state.ego.y_m, state.ego.lane) == (-4.0, 1)
    assert state.ego.y_m == empty_road.road_geometry.lane_center_y_m[1]

    ego_hw.heading = 0.1  # white box: turn highway-env's vehicle toward its +y
    turned = empty_road.state().ego
    assert turned.yaw_rad == pytest.approx(-0.1, abs=1e-15)
    assert turned.vx_mps == pytest.approx(25.0 * math.cos(0.1), abs=1e-12)
    assert turned.vy_mps == pytest.approx(-25.0 * math.sin(0.1), abs=1e-12)


def test_road_geometry_default_lanes(empty_road):
    road = empty_road.road_geometry
    assert road.lanes_count == 3 and road.lane_width_m == 4.0
    np.testing.assert_array_equal(road.lane_center_y_m, [0.0, -4.0, -8.0])
    np.testing.assert_array_equal(road.boundary_y_m, [2.0, -2.0, -6.0, -10.0])
    assert (road.y_min_m, road.y_max_m) == (-10.0, 2.0)
    assert road.boundary_line_types == ("continuous", "striped", "striped", "continuous")
    assert (road.start_x_m, road.length_m) == (0.0, 2000.0)


def test_road_geometry_other_lane_width():
    config = TrafficConfig(lanes_count=4, lane_width_m=3.5, ego_lane=2, road_length_m=3000.0)
    traffic = HighwayTraffic(config, make_scenario("slow-lead"))
    road = traffic.road_geometry
    np.testing.assert_allclose(road.lane_center_y_m, [0.0, -3.5, -7.0, -10.5])
    assert (road.y_min_m, road.y_max_m, road.length_m) == (-12.25, 1.75, 3000.0)
    state = traffic.reset(seed=0)
    assert state.ego.y_m == state.actors[0].y_m == -7.0


def test_road_geometry_rejects_inconsistent_shapes():
    with pytest.raises(InputError, match="boundary_y_m"):
        RoadGeometry([0.0, -4.0], 4.0, [2.0, -2.0], ("continuous",) * 3, 0.0, 100.0)
    with pytest.raises(InputError, match="boundary_line_types"):
        RoadGeometry([0.0], 4.0, [2.0, -2.0], ("solid", "striped"), 0.0, 100.0)


# ------------------------------------------------------------ determinism
def random_traffic():
    return HighwayTraffic(TrafficConfig(vehicles_count=20, vehicles_density=1.5))


def test_same_seed_gives_bit_identical_states():
    accels = np.random.default_rng(7).uniform(-4.0, 2.0, 50)
    first, second = random_traffic(), random_traffic()
    runs = [[t.reset(seed=3), *run(t, accels)] for t in (first, second)]
    assert runs[0] == runs[1]  # dataclass equality: every float compared exactly
    assert len(runs[0][-1].actors) == 20

    again = [first.reset(seed=3), *run(first, accels)]
    assert again == runs[0]
    other = [first.reset(seed=4), *run(first, accels)]
    assert other[0].actors != runs[0][0].actors and other[-1] != runs[0][-1]


def test_actor_ids_are_stable_and_ego_is_zero():
    traffic = random_traffic()
    start = traffic.reset(seed=1)
    later = run(traffic, [0.0] * 20)[-1]
    assert start.ego.actor_id == later.ego.actor_id == 0
    ids = [a.actor_id for a in start.actors]
    assert ids == list(range(1, 21)) == [a.actor_id for a in later.actors]
    classes = [a.vehicle_class for a in start.actors]
    assert classes == [a.vehicle_class for a in later.actors]


def test_step_and_state_need_a_seeded_reset():
    traffic = HighwayTraffic(TrafficConfig(), make_scenario("empty-road"))
    with pytest.raises(RuntimeError, match="reset"):
        traffic.step(0.0)
    with pytest.raises(RuntimeError, match="reset"):
        traffic.state()


# ------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"driver": "idm2"}, "driver"),
        ({"simulation_hz": 15, "policy_hz": 10}, "policy_hz"),
        ({"policy_hz": 5}, "policy_hz"),
        ({"simulation_hz": 20, "policy_hz": 30}, "policy_hz"),
        ({"vehicles_count": -1}, "vehicles_count"),
        ({"lanes_count": 0}, "lanes_count"),
        ({"lanes_count": 2.0}, "lanes_count"),
        ({"vehicles_density": 0.0}, "vehicles_density"),
        ({"lane_width_m": float("nan")}, "lane_width_m"),
        ({"ego_lane": 3}, "ego_lane"),
        ({"ego_speed_mps": -1.0}, "ego_speed_mps"),
        ({"other_speed_range_mps": (25.0, 20.0)}, "other_speed_range_mps"),
        ({"other_speed_range_mps": (20.0, 35.0)}, r"other_speed_range_mps\[1\]"),
        ({"accel_range_mps2": (1.0, 4.0)}, "accel_range_mps2"),
        ({"duration_s": 0.0}, "duration_s"),
        ({"road_length_m": 500.0}, "road_length_m"),
        ({"vehicle_mix": {"car": 0.5, "truck": 0.4}}, "vehicle_mix"),
        ({"vehicle_mix": {"car": 0.5, "tram": 0.5}}, "vehicle_mix"),
        ({"vehicle_mix": {"car": 1.5, "van": -0.5}}, "vehicle_mix"),
        ({"vehicle_mix": "car"}, "vehicle_mix"),
    ],
)
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(InputError, match=rf"^{field}"):
        TrafficConfig(**kwargs)


def test_unknown_driver_lists_the_valid_ones():
    with pytest.raises(InputError, match="idm, linear, aggressive, defensive"):
        TrafficConfig(driver="human")


def test_vehicle_mix_accepts_a_mapping():
    assert TrafficConfig(vehicle_mix={"bus": 1.0}).vehicle_mix == (("bus", 1.0),)


def test_verify_highway_env_rejects_what_highway_env_would_ignore(empty_road):
    env = empty_road._env
    with pytest.raises(RuntimeError, match="vehicle_count"):
        verify_highway_env(env, {"vehicle_count": 3})
    with pytest.raises(RuntimeError, match="lateal"):
        verify_highway_env(env, {"action": {"type": "ContinuousAction", "lateal": False}})
    with pytest.raises(RuntimeError, match="vehicles_count"):
        verify_highway_env(env, {"observation": {"type": "Kinematics", "vehicles_count": 3}})
    with pytest.raises(RuntimeError, match="for action"):
        verify_highway_env(env, {"action": {"type": "DiscreteMetaAction"}})
    verify_highway_env(env, empty_road._requested)


@pytest.mark.parametrize("driver", sorted(DRIVER_MODELS))
def test_every_driver_model_runs(driver):
    traffic = HighwayTraffic(TrafficConfig(vehicles_count=5, driver=driver))
    state = traffic.reset(seed=0)
    assert run(traffic, [0.0] * 5)[-1].time_s == 0.5
    assert all(a.x_m > state.ego.x_m for a in state.actors)


# ------------------------------------------------------------ ego control
def test_constant_deceleration_gives_the_closed_form_speed(empty_road):
    empty_road.reset(seed=0)
    state = run(empty_road, [-2.0] * 10)[-1]
    assert state.time_s == 1.0
    assert state.ego.speed_mps == pytest.approx(23.0, abs=1e-6)
    assert state.ego.x_m == pytest.approx(100.0 + sum(25.0 - 0.2 * k for k in range(10)) * DT)


def test_commands_are_clamped_to_the_configured_range(empty_road):
    empty_road.reset(seed=0)
    assert run(empty_road, [100.0] * 10)[-1].ego.speed_mps == pytest.approx(29.0, abs=1e-9)
    with pytest.raises(InputError, match="accel_mps2"):
        empty_road.step(float("nan"))


def test_full_braking_stops_and_never_reverses(empty_road):
    start = empty_road.reset(seed=0)
    states = run(empty_road, [-1e9] * 60)
    speeds = np.array([s.ego.speed_mps for s in states])
    xs = np.array([start.ego.x_m] + [s.ego.x_m for s in states])
    assert speeds.min() == 0.0 and np.all(np.diff(xs) >= 0.0)
    stop = int(np.argmax(speeds == 0.0))
    assert (stop + 1) * DT == pytest.approx(25.0 / 8.0, abs=DT)  # -8 m/s^2 is the clamp
    assert np.all(speeds[stop:] == 0.0)
    # Explicit Euler moves on the old speed: at most one step's travel past v^2 / 2a.
    assert 0.0 <= xs[-1] - xs[0] - 25.0**2 / 16.0 <= 25.0 * DT


def test_lane_keeping_holds_the_lane_centre(empty_road):
    centre = empty_road.road_geometry.lane_center_y_m[1]
    empty_road.reset(seed=0)
    accels = 2.0 * np.sin(np.arange(100) * DT)
    offsets = [abs(s.ego.y_m - centre) for s in run(empty_road, accels)]
    assert max(offsets) < 0.05

    empty_road.reset(seed=0)
    ego_hw = empty_road._env.vehicle  # white box: start 0.5 m off centre, turned 0.02 rad
    ego_hw.position[1] += 0.5
    ego_hw.heading = 0.02
    states = run(empty_road, accels)
    offsets = np.array([abs(s.ego.y_m - centre) for s in states])
    assert offsets[0] > 0.4 and np.all(offsets[30:] < 0.05)
    assert all(s.ego.lane == 1 for s in states)


def test_truncated_after_the_duration():
    config = TrafficConfig(duration_s=1.0, ego_lane=0)
    traffic = HighwayTraffic(config, make_scenario("empty-road"))
    traffic.reset(seed=0)
    flags = [s.truncated for s in run(traffic, [0.0] * 11)]
    assert flags == [False] * 9 + [True, True]


# -------------------------------------------------------------- scenarios
def test_scenario_names_and_errors():
    assert SCENARIO_NAMES == ("empty-road", "highway-traffic", "stopped-car", "slow-lead", "cut-in")
    with pytest.raises(InputError, match="valid: empty-road, highway-traffic"):
        make_scenario("stoped-car")
    with pytest.raises(InputError, match="distance; valid: distance_m, vehicle_class"):
        make_scenario("stopped-car", distance=60)
    with pytest.raises(InputError, match="valid: \\(none\\)"):
        make_scenario("empty-road", distance_m=60)
    with pytest.raises(InputError, match="stopped-car.distance_m"):
        make_scenario("stopped-car", distance_m=4.0)  # the boxes would overlap
    with pytest.raises(InputError, match="slow-lead.vehicle_class"):
        make_scenario("slow-lead", vehicle_class="tank")
    with pytest.raises(InputError, match="cut-in.side"):
        make_scenario("cut-in", side="up")
    with pytest.raises(InputError, match="trigger"):
        make_scenario("cut-in", trigger_time_s=None)


def test_scenario_that_does_not_fit_the_ego_lane_is_rejected():
    with pytest.raises(InputError, match="ego_lane"):
        HighwayTraffic(TrafficConfig(ego_lane=0), make_scenario("cut-in", side="left"))
    with pytest.raises(InputError, match="ego_lane"):
        HighwayTraffic(TrafficConfig(lanes_count=1), make_scenario("cut-in"))


def test_random_ego_lane_respects_the_scenario():
    traffic = HighwayTraffic(TrafficConfig(lanes_count=2), make_scenario("cut-in", side="right"))
    assert {traffic.reset(seed=s).ego.lane for s in range(5)} == {0}


@pytest.mark.parametrize("body", ["car", "truck"])
def test_stopped_car_collision_at_the_closed_form_time(body):
    scenario = make_scenario("stopped-car", distance_m=60.0, vehicle_class=body)
    traffic = HighwayTraffic(TrafficConfig(ego_lane=1), scenario)
    traffic.reset(seed=0)
    gap = 60.0 - (VEHICLE_CLASSES["car"].length_m + VEHICLE_CLASSES[body].length_m) / 2
    states = run(traffic, [0.0] * 30)
    crash = next(s for s in states if s.ego_crashed)
    # Collisions are checked once per 0.1 s step: found within a step of contact.
    assert gap / 25.0 <= crash.time_s <= gap / 25.0 + DT + 1e-9
    assert crash.actors[0].crashed  # highway-env marks both parties


def test_braking_early_avoids_the_stopped_car():
    traffic = HighwayTraffic(TrafficConfig(ego_lane=1), make_scenario("stopped-car"))
    traffic.reset(seed=0)
    states = run(traffic, [-8.0] * 60)
    assert not any(s.ego_crashed for s in states)
    last = states[-1]
    bumper_gap = last.actors[0].x_m - last.ego.x_m - 4.5
    assert last.ego.speed_mps == 0.0 and bumper_gap == pytest.approx(55.5 - 25.0**2 / 16, abs=2.5)
    assert (last.actors[0].x_m, last.actors[0].speed_mps) == (160.0, 0.0)


def test_slow_lead_holds_its_speed():
    scenario = make_scenario("slow-lead", distance_m=40.0, speed_mps=15.0, vehicle_class="van")
    traffic = HighwayTraffic(TrafficConfig(ego_lane=2), scenario)
    traffic.reset(seed=0)
    lead = run(traffic, [0.0] * 20)[-1].actors[0]
    assert (lead.speed_mps, lead.lane, lead.vehicle_class) == (15.0, 2, "van")
    assert lead.x_m == pytest.approx(140.0 + 15.0 * 2.0, abs=1e-9)


def test_cut_in_at_a_time_ends_in_the_ego_lane_ahead():
    config = TrafficConfig(ego_lane=1, ego_speed_mps=20.0)
    traffic = HighwayTraffic(config, make_scenario("cut-in", distance_m=30.0, speed_mps=20.0))
    geometry = traffic.road_geometry
    start = traffic.reset(seed=0)
    assert start.actors[0].lane == 0 and start.actors[0].y_m == geometry.lane_center_y_m[0]
    states = run(traffic, [0.0] * 50)
    assert states[9].actors[0].y_m == geometry.lane_center_y_m[0]  # t = 1.0: not yet
    cutter, ego = states[-1].actors[0], states[-1].ego
    assert cutter.lane == ego.lane == 1 and cutter.x_m > ego.x_m + 20.0
    assert abs(cutter.y_m - geometry.lane_center_y_m[1]) < 0.1
    assert not states[-1].ego_crashed


def test_cut_in_at_a_gap():
    scenario = make_scenario(
        "cut-in", distance_m=40.0, speed_mps=20.0, trigger_time_s=None, trigger_gap_m=30.0
    )
    traffic = HighwayTraffic(TrafficConfig(ego_lane=1, ego_speed_mps=25.0), scenario)
    traffic.reset(seed=0)
    states = run(traffic, [0.0] * 40)
    # The gap closes at 5 m/s: 30 m at t = 2 s (states[19]); the lane change starts next step.
    lateral = [s.actors[0].y_m for s in states]
    assert lateral[19] == 0.0 and lateral[20] < 0.0
    cutter, ego = states[-1].actors[0], states[-1].ego
    assert cutter.lane == ego.lane == 1 and cutter.x_m > ego.x_m


# --------------------------------------------------------- vehicle bodies
def test_vehicle_dimensions_per_class():
    boxes = {name: (b.length_m, b.width_m, b.height_m) for name, b in VEHICLE_CLASSES.items()}
    assert boxes == {
        "car": (4.5, 1.8, 1.5),
        "van": (5.2, 2.0, 2.0),
        "truck": (12.0, 2.5, 3.5),
        "bus": (12.0, 2.55, 3.2),
    }


def test_highway_env_collides_with_the_real_footprint():
    traffic = HighwayTraffic(TrafficConfig(vehicles_count=8, vehicle_mix={"truck": 1.0}))
    state = traffic.reset(seed=0)
    assert {(a.vehicle_class, a.length_m, a.width_m, a.height_m) for a in state.actors} == {
        ("truck", 12.0, 2.5, 3.5)
    }
    for vehicle in traffic._env.road.vehicles[1:]:
        assert (vehicle.LENGTH, vehicle.WIDTH) == (12.0, 2.5)
        assert vehicle.diagonal == pytest.approx(math.hypot(12.0, 2.5))
        assert np.ptp(vehicle.polygon()[:, 0]) == pytest.approx(12.0)


def test_traffic_beyond_the_road_is_reported(caplog):
    config = TrafficConfig(vehicles_count=30, road_length_m=1500.0, vehicles_density=0.5)
    traffic = HighwayTraffic(config)
    with caplog.at_level("WARNING", logger="sim.traffic"):
        state = traffic.reset(seed=0)
    assert max(a.x_m for a in state.actors) > 1500.0
    assert "beyond the 1500 m road" in caplog.text


def test_spawn_layout_leaves_a_gap_in_each_lane():
    config = TrafficConfig(vehicles_count=400, vehicles_density=3.0, road_length_m=5000.0)
    spawns = spawn_layout(config, ego_lane=1, rng=np.random.default_rng(0))
    assert spawns == spawn_layout(config, ego_lane=1, rng=np.random.default_rng(0))
    assert len(spawns) == 400 and min(s.s_m for s in spawns) > config.ego_start_m
    ego = type(spawns[0])(1, config.ego_start_m, 0.0, "car")
    half_length = {name: body.length_m / 2 for name, body in VEHICLE_CLASSES.items()}
    for lane in range(config.lanes_count):
        row = sorted((s for s in [ego, *spawns] if s.lane == lane), key=lambda s: s.s_m)
        for behind, ahead in zip(row, row[1:], strict=False):
            bumpers = half_length[behind.vehicle_class] + half_length[ahead.vehicle_class]
            assert ahead.s_m - behind.s_m - bumpers >= SPAWN_GAP_M - 1e-9
    counts = {name: sum(s.vehicle_class == name for s in spawns) for name in VEHICLE_CLASSES}
    for name, fraction in config.vehicle_mix:
        assert abs(counts[name] - 400 * fraction) < 4 * math.sqrt(400 * fraction * (1 - fraction))
    speeds = [s.speed_mps for s in spawns]
    assert 21.0 <= min(speeds) and max(speeds) <= 24.0


@pytest.mark.slow
def test_dense_mixed_traffic_runs_a_full_episode():
    config = TrafficConfig(vehicles_count=50, vehicles_density=2.0)
    traffic = HighwayTraffic(config)
    traffic.reset(seed=0)
    states = run(traffic, [0.0] * 400)
    assert states[-1].truncated and states[-1].time_s == 40.0
    assert all(len(s.actors) == 50 for s in states)


@pytest.mark.slow
def test_states_are_identical_across_processes():
    code = (
        "from sim.traffic import HighwayTraffic, TrafficConfig\n"
        "t = HighwayTraffic(TrafficConfig(vehicles_count=30, driver='linear'))\n"
        "t.reset(seed=11)\n"
        "print(repr([t.step(-1.0 if k % 7 else 1.0) for k in range(60)][-1]))\n"
    )
    outputs = {
        subprocess.run(
            [sys.executable, "-c", code],
            env={**os.environ, "PYTHONHASHSEED": hash_seed},
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for hash_seed in ("1", "2")
    }
    assert len(outputs) == 1 and "TrafficState" in outputs.pop()

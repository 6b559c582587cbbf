"""sim.traffic's road: the indexed search against highway-env's own, the ring window, spawning."""

import math

import numpy as np
import pytest

from adathresh.types import InputError
from sim.traffic import (
    SPAWN_GAP_M,
    VEHICLE_CLASSES,
    HighwayTraffic,
    TrafficConfig,
    highway,
    spawn_layout,
    traffic_count,
)
from sim.traffic.statistics import follow_lane

DT = 0.1


def twin(backend: str, **kwargs) -> HighwayTraffic:
    """Open-road traffic (no ring) on one of the two backends."""
    base = dict(
        lanes_count=4,
        vehicles_count=40,
        window_m=250.0,
        recycle=False,
        vehicle_mix={"car": 0.6, "van": 0.1, "truck": 0.2, "bus": 0.1},
        other_speed_range_mps=(15.0, 30.0),
    )
    return HighwayTraffic(TrafficConfig(backend=backend, **{**base, **kwargs}))


def lane_changes(states) -> int:
    return sum(
        a.lane != b.lane
        for s0, s1 in zip(states, states[1:], strict=False)
        for a, b in zip(s0.actors, s1.actors, strict=True)
    )


# ------------------------------------------- the indexed road is highway-env's
@pytest.mark.parametrize("driver", ["idm", "linear"])
def test_indexed_road_gives_bit_identical_states_to_highway_env(driver):
    accels = np.random.default_rng(5).uniform(-1.0, 1.0, 150)
    runs = {}
    for backend in ("indexed", "highway-env"):
        traffic = twin(backend, driver=driver, ego_speed_mps=35.0)
        runs[backend] = [traffic.reset(seed=2)] + [traffic.step(a) for a in accels]
    assert runs["indexed"] == runs["highway-env"]  # every float of every actor, exactly
    states = runs["indexed"]
    # The run exercises what the index replaces: lane changes (MOBIL's side-lane
    # queries) and collisions (the ego drives at 35 m/s into 21-24 m/s traffic).
    assert lane_changes(states) >= 3
    assert any(a.crashed for a in states[-1].actors)


@pytest.mark.parametrize("driver", ["idm", "linear"])
def test_fast_scalar_clip_gives_bit_identical_states_to_numpys_clip(driver):
    accels = np.random.default_rng(5).uniform(-1.0, 1.0, 150)
    runs = []
    try:
        for fast in (True, False):
            highway.fast_scalar_clip(fast)
            traffic = twin("indexed", driver=driver, ego_speed_mps=35.0)
            runs.append([traffic.reset(seed=2)] + [traffic.step(a) for a in accels])
    finally:
        highway.fast_scalar_clip(True)
    assert runs[0] == runs[1]  # every float of every actor, exactly
    assert lane_changes(runs[0]) >= 3  # steering clips in lane changes too


def test_scalar_clip_is_numpys_clip_to_the_bit():
    values = [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.0, math.inf, -math.inf, math.nan, math.pi / 4]
    bounds = [-1, 1, 0, -0.0, 0.0, -math.pi / 4, np.float64(0.5), math.nan, math.inf, -math.inf]
    values += list(np.random.default_rng(0).normal(size=200))
    near = [b + d for b in (-1.0, 1.0, math.pi / 4, 0.5) for d in (-1e-4, -1e-12, 1e-12, 1e-4)]
    values += near + [np.nextafter(b, t) for b in (-1.0, 1.0, 0.5) for t in (-2, 2)]
    for a in values:
        for a_min in bounds:
            for a_max in bounds:
                for x in (float(a), np.float64(a)):
                    want, got = np.clip(x, a_min, a_max), highway._scalar_clip(x, a_min, a_max)
                    assert type(got) is type(want)
                    assert np.array_equal(got, want, equal_nan=True)
                    assert np.signbit(got) == np.signbit(want)
    # what the plain path does not take goes to numpy
    assert highway._scalar_clip(5, 0, 3) == 3 and type(highway._scalar_clip(5, 0, 3)) is np.int64
    np.testing.assert_array_equal(highway._scalar_clip(np.array([-2.0, 2.0]), -1, 1), [-1, 1])


def random_road(rng, n: int, lanes: int = 4):
    """Vehicles at random positions, some between lanes, some at the same x (ties)."""
    network = highway.make_network(lanes, 4.0, 30.0, "indexed")
    road = highway.make_road(network, rng, None)
    cls = highway.body_class(highway.driver_class("idm"), VEHICLE_CLASSES["car"])
    xs = rng.uniform(100.0, 300.0, n)
    xs[: n // 4] = xs[n // 4 : 2 * (n // 4)]  # exact ties in x
    for x in xs:
        vehicle = highway.make_vehicle(cls, road, int(rng.integers(lanes)), float(x), 20.0)
        vehicle.position[1] += rng.choice([0.0, rng.uniform(-2.5, 2.5)])  # in between lanes
        vehicle.heading = float(rng.normal(0.0, 0.05))
    return road


def test_neighbour_search_matches_highway_env_on_random_layouts():
    hw = highway.highway_env_modules()
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(20):
        road = random_road(rng, 24)
        stock = hw.road.Road(network=road.network, vehicles=road.vehicles)
        road._index()
        for vehicle in road.vehicles:
            for lane in range(4):
                index = ("0", "1", lane)
                assert road.neighbour_vehicles(vehicle, index) == stock.neighbour_vehicles(
                    vehicle, index
                )
                checked += 1
            assert road.neighbour_vehicles(vehicle) == stock.neighbour_vehicles(vehicle)
    assert checked == 20 * 24 * 4


def test_axis_lane_coordinates_are_highway_envs_to_the_bit():
    stock = highway._lanes(3, 3.5, 30.0, "highway-env")
    axis = highway._lanes(3, 3.5, 30.0, "indexed")
    rng = np.random.default_rng(2)
    positions = np.column_stack([rng.uniform(-50, 1e4, 500), rng.uniform(-5, 12, 500)])
    positions = np.vstack([positions, [[0.0, 0.0], [-0.0, -0.0], [0.0, 3.5], [-0.0, 7.0]]])
    for fast, slow in zip(axis, stock, strict=True):
        for position in positions:
            got, want = fast.local_coordinates(position), slow.local_coordinates(position)
            assert got == want and np.signbit(got).tolist() == np.signbit(want).tolist()
    with pytest.raises(ValueError, match="along"):
        highway._axis_lane_class()([0.0, 0.0], [0.0, 10.0])


def test_closest_lane_matches_highway_env():
    hw = highway.highway_env_modules()
    lanes = highway._lanes(5, 3.75, 30.0, "highway-env")
    parallel = highway.make_network(5, 3.75, 30.0, "indexed")
    stock = hw.road.RoadNetwork()
    for lane in lanes:
        stock.add_lane("0", "1", lane)
    rng = np.random.default_rng(1)
    ys = np.concatenate([rng.uniform(-5.0, 22.0, 2000), 3.75 * (np.arange(6) - 0.5)])  # midlines
    for y in ys:
        position = np.array([rng.uniform(0.0, 1e4), y])
        heading = float(rng.normal(0.0, 0.3))
        for h in (heading, None):
            assert parallel.get_closest_lane_index(position, h) == stock.get_closest_lane_index(
                position, h
            )


def test_pairs_called_apart_are_cleared_by_highway_env_too():
    rng = np.random.default_rng(3)
    road = highway.make_road(highway.make_network(3, 4.0, 30.0, "indexed"), rng, None)
    classes = [highway.body_class(highway.driver_class("idm"), b) for b in VEHICLE_CLASSES.values()]
    apart = touching = 0
    for _ in range(3000):
        a, b = (
            highway.make_vehicle(classes[int(rng.integers(4))], road, 1, 500.0, 20.0)
            for _ in range(2)
        )
        b.position += rng.normal(0.0, [6.0, 3.0])
        for v in (a, b):
            v.heading = float(rng.normal(0.0, 0.2))
            v.speed = float(rng.uniform(0.0, 40.0))
        dt = float(rng.choice([0.1, 0.5]))
        intersecting, will_intersect, _ = a._is_colliding(b, dt)
        if highway._apart(a, b, dt):
            apart += 1
            assert not intersecting and not will_intersect
        touching += intersecting or will_intersect
        road.vehicles.clear()
    assert apart > 600 and touching > 600  # both kinds of pairs occur


def test_collision_checks_only_skip_pairs_that_cannot_touch():
    # Two buses side by side in adjacent narrow lanes touch (2.55 m wide, 2.5 m apart):
    # the pair is close in x, so the index checks it, and highway-env marks both.
    traffic = HighwayTraffic(
        TrafficConfig(lanes_count=2, lane_width_m=2.5, ego="bus", ego_lane=0, recycle=False),
        __import__("sim.traffic", fromlist=["make_scenario"]).make_scenario(
            "cut-in", distance_m=1.0, vehicle_class="bus", side="right"
        ),
    )
    state = traffic.reset(seed=0)
    assert not state.ego_crashed
    state = traffic.step(0.0)
    assert state.ego_crashed and state.actors[0].crashed


# ------------------------------------------------------------ the ring window
@pytest.fixture(scope="module")
def ring_run():
    config = TrafficConfig(lanes_count=4, vehicles_density=1.5, other_speed_range_mps=(14.0, 30.0))
    traffic = HighwayTraffic(config)
    states = [traffic.reset(seed=0)]
    for k in range(600):  # 60 s behind its leader at up to 25 m/s, braking hard for 3 s
        accel = follow_lane(states[-1], 25.0)
        states.append(traffic.step(min(accel, -3.0) if 200 <= k < 230 else accel))
    return config, traffic, states


def test_ring_keeps_every_vehicle_in_the_window(ring_run):
    config, traffic, states = ring_run
    n = traffic_count(config)  # 4 full lanes of the 300 m ring, the ego included
    assert n + 1 == 4 * round(300.0 / ((12 + 22.0) * math.exp(-4 / 8) / 1.5) / 4)
    for state in states:
        assert len(state.actors) == n
        dx = np.array([a.x_m - state.ego.x_m for a in state.actors])
        assert np.all((dx >= -config.window_m) & (dx < config.window_m))


def test_recycled_vehicles_are_new_and_only_appear_at_the_window_edge(ring_run):
    config, traffic, states = ring_run
    seen = {a.actor_id for a in states[0].actors}
    entered = {"ahead": 0, "behind": 0}
    for before, after in zip(states, states[1:], strict=False):
        old = {a.actor_id: a for a in before.actors}
        for a in after.actors:
            if a.actor_id in old:  # the same vehicle moves continuously
                assert abs(a.x_m - old[a.actor_id].x_m) <= 40.0 * DT + 1e-9
                continue
            assert a.actor_id not in seen and a.actor_id > max(seen)  # a fresh id
            # It entered across the seam: at the far end of the window, beyond the sensors.
            assert abs(a.x_m - after.ego.x_m) >= config.window_m - 40.0 * DT
            seen.add(a.actor_id)
            entered["ahead" if a.x_m > after.ego.x_m else "behind"] += 1
    assert min(entered.values()) >= 2  # the run recycles both ways
    ids = [a.actor_id for a in states[-1].actors]
    assert ids == sorted(ids)


def test_ring_drivers_see_the_vehicles_beyond_the_seam(ring_run):
    config, traffic, states = ring_run
    road = traffic._road
    road._index()
    ring = 2 * config.window_m
    for lane, (xs, vs) in road._rows.items():
        front, _ = road.neighbour_vehicles(vs[-1], ("0", "1", lane))
        _, rear = road.neighbour_vehicles(vs[0], ("0", "1", lane))
        assert front.position[0] == vs[0].position[0] + ring and front.LENGTH == vs[0].LENGTH
        assert rear.position[0] == vs[-1].position[0] - ring
        assert front is not vs[0] and vs[0].position[0] == xs[0]  # an image, not the vehicle


def test_ring_traffic_is_collision_free_and_changes_lanes(ring_run):
    _, _, states = ring_run
    assert not any(a.crashed for s in states for a in s.actors) and not states[-1].ego_crashed
    changes = sum(
        a.lane != b.lane
        for s0, s1 in zip(states, states[1:], strict=False)
        for a, b in zip(s0.actors, s1.actors, strict=False)
        if a.actor_id == b.actor_id
    )
    assert changes >= 5


# ------------------------------------------------------------------ spawning
@pytest.mark.parametrize("recycle", [True, False])
def test_spawn_layout_surrounds_the_ego_with_gaps_in_each_lane(recycle):
    config = TrafficConfig(
        lanes_count=4, vehicles_density=2.5, window_m=800.0, ego_start_m=1000.0, recycle=recycle
    )
    spawns = spawn_layout(config, ego_lane=1, rng=np.random.default_rng(0))
    assert spawns == spawn_layout(config, ego_lane=1, rng=np.random.default_rng(0))
    n = traffic_count(config)
    assert len(spawns) == n > 150
    dx = np.array([s.s_m - config.ego_start_m for s in spawns])
    assert np.all((dx >= -800.0) & (dx < 800.0))
    # ahead, behind and beside: both halves and every lane hold their share
    assert abs(np.mean(dx > 0) - 0.5) < 0.1
    beside = [s.lane for s in spawns if abs(s.s_m - config.ego_start_m) < 50.0]
    assert {0, 2, 3} <= set(beside)
    ego = type(spawns[0])(1, config.ego_start_m, 0.0, "car")
    half = {name: body.length_m / 2 for name, body in VEHICLE_CLASSES.items()}
    for lane in range(config.lanes_count):
        row = sorted((s for s in [ego, *spawns] if s.lane == lane), key=lambda s: s.s_m)
        pairs = list(zip(row, row[1:], strict=False))
        if recycle:  # across the seam too
            pairs.append(
                (row[-1], type(row[0])(lane, row[0].s_m + 1600.0, 0.0, row[0].vehicle_class))
            )
        for behind, ahead in pairs:
            bumpers = half[behind.vehicle_class] + half[ahead.vehicle_class]
            assert ahead.s_m - behind.s_m - bumpers >= SPAWN_GAP_M - 1e-9
    counts = {name: sum(s.vehicle_class == name for s in spawns) for name in VEHICLE_CLASSES}
    for name, fraction in config.vehicle_mix:
        assert abs(counts[name] - n * fraction) < 4 * math.sqrt(n * fraction * (1 - fraction))
    speeds = [s.speed_mps for s in spawns]
    assert 21.0 <= min(speeds) and max(speeds) <= 24.0


def test_spawn_layout_counts_balanced_lanes_and_overfull_windows():
    assert traffic_count(TrafficConfig(vehicles_count=7)) == 7
    mean = (12 + 22.5) * math.exp(-3 / 8)  # highway-env's spacing at density 1, 3 lanes
    # From the density: the same number in every lane, the ego included.
    assert traffic_count(TrafficConfig()) + 1 == 3 * round(300.0 / mean / 3) == 12
    assert traffic_count(TrafficConfig(vehicles_density=2.0)) + 1 == 3 * round(600.0 / mean / 3)
    for seed, (count, ego_lane) in enumerate(((40, 0), (41, 2), (42, 3), (1, 1), (2, 0))):
        config = TrafficConfig(lanes_count=4, vehicles_count=count, window_m=300.0)
        spawns = spawn_layout(config, ego_lane, np.random.default_rng(seed))
        per_lane = [sum(s.lane == lane for s in spawns) + (lane == ego_lane) for lane in range(4)]
        assert sum(per_lane) == count + 1 and max(per_lane) - min(per_lane) <= 1
    packed = TrafficConfig(lanes_count=1, vehicles_count=40, vehicle_mix={"truck": 1.0})
    with pytest.raises(
        InputError, match="vehicles_count, vehicles_density: the 41 vehicles of lane 0 do not fit"
    ):
        spawn_layout(packed, 0, np.random.default_rng(0))

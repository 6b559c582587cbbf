"""Weather inside the simulation pipeline: counts per source, fixed bushes, determinism."""

import numpy as np
import pytest

from scenarios.pipeline import Pipeline
from scenarios.scan import ScanSpec
from sim.lidar_data import Source
from sim.traffic import TrafficConfig


def _frames(weather, frames=2, seed=4, rig="car_1x32", traffic=None):
    scan = ScanSpec(scenario="highway-traffic", rig=rig, frames=frames, seed=seed, weather=weather,
                    traffic=traffic or TrafficConfig())  # fmt: skip
    sim = Pipeline(scan.episode(), closed_loop=False)
    return sim, list(sim.sweeps())


def _counts(frames):
    out = {}
    for f in frames:
        for name, n in f.cloud.source_counts().items():
            out[name] = out.get(name, 0) + n
    return out


def test_fog_shows_in_the_per_source_counts():
    # traffic already within 50 m fog's speeds (sim.odd: 11.8 m/s for the drivers, 10.5 for
    # the car), so that the fog drives the same traffic as the clear air
    slow = TrafficConfig(
        speed_limit_mps=11.0, ego_speed_mps=10.0, other_speed_range_mps=(9.0, 11.0)
    )
    _, clear = _frames("clear", traffic=slow)
    _, fog = _frames("fog:visibility_m=50", traffic=slow)
    c, f = _counts(clear), _counts(fog)
    assert "FOG" not in c and f["FOG"] > 3_000
    # hard targets are lost or converted, never created
    assert f.get("GROUND", 0) < c["GROUND"] and f.get("VEHICLE", 0) < c["VEHICLE"]
    # the traffic and the clear sweep underneath are the same
    np.testing.assert_array_equal(clear[1].objects.centers, fog[1].objects.centers)
    fog_points = np.concatenate([fr.cloud.xyz_m[fr.cloud.source == Source.FOG] for fr in fog])
    sensor = np.array([1.35, 0.0, 1.9])  # car_1x32's sensor in the vehicle frame
    fog_range = np.linalg.norm(fog_points - sensor, axis=1)
    assert np.quantile(fog_range, 0.99) < 10.0  # fog returns concentrate near the sensor


def test_weather_is_deterministic_and_seeded():
    a = _frames("rain-25mmh+vegetation-dense")[1]
    b = _frames("rain-25mmh+vegetation-dense")[1]
    c = _frames("rain-25mmh+vegetation-dense", seed=5)[1]
    np.testing.assert_array_equal(a[1].cloud.xyz_m, b[1].cloud.xyz_m)
    assert not np.array_equal(a[1].cloud.xyz_m, c[1].cloud.xyz_m)


def test_bushes_stay_put_in_the_world_while_the_ego_drives():
    sim, frames = _frames("vegetation-dense", frames=6)
    volumes = sim.vegetation
    assert volumes is not None and len(volumes) > 0
    inside_all = []
    for f in frames:
        veg = f.cloud.xyz_m[f.cloud.source == Source.VEGETATION].astype(float)
        world = veg @ f.vehicle_to_world[:3, :3].T + f.vehicle_to_world[:3, 3]
        inside = np.zeros(len(world), bool)
        for c, h, yaw in zip(volumes.center_m, volumes.half_size_m, volumes.yaw_rad, strict=True):
            rel = world - c
            cs, sn = np.cos(yaw), np.sin(yaw)
            local = np.column_stack(
                [cs * rel[:, 0] + sn * rel[:, 1], -sn * rel[:, 0] + cs * rel[:, 1], rel[:, 2]]
            )
            inside |= np.all(np.abs(local) <= h + 0.1, axis=1)  # range noise margin
        inside_all.append(inside.mean() if len(inside) else 1.0)
    assert frames[0].state.ego.x_m < frames[-1].state.ego.x_m - 10  # it drove
    assert min(inside_all) > 0.99


@pytest.mark.parametrize("spec", ["fog:visibility_m=-1", "hail:rate_mm_h=3", "rain:rate=nan"])
def test_bad_weather_specs_fail_before_simulating(spec):
    from adathresh.types import InputError

    with pytest.raises(InputError):
        Pipeline(ScanSpec(weather=spec).episode())


def test_every_frame_draws_fresh_weather_and_the_seed_repeats_it():
    """Rays to the sky meet nothing in any frame: their fog tells the frames' streams apart."""

    def sky_fog(seed):
        _, frames = _frames("fog:visibility_m=25", frames=3, seed=seed)
        images = [f.images[0] for f in frames]
        sky = np.logical_and.reduce([np.isinf(im.hard_range_m) for im in images])
        return [(im.source == Source.FOG) & sky for im in images], sky

    first, sky = sky_fog(4)
    assert sky.sum() > 10_000 and all(m.sum() > 500 for m in first)
    assert not np.array_equal(first[0], first[1]) and not np.array_equal(first[1], first[2])
    again, _ = sky_fog(4)
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))


def test_the_scan_ego_is_driven_by_the_oracle_not_held_into_the_car_ahead():
    # A stopped car 120 m ahead at 25 m/s: holding the speed, the ego reaches it after
    # 4.6 s (the scans of busy traffic had a car glued to the ego's bumper from frame
    # 70-90 on, every frame after it a 0-10 m false positive); the oracle brakes and
    # stops short of it, as in a run's oracle row.
    scan = ScanSpec(scenario="stopped-car", scenario_params=(("distance_m", 120.0),), frames=100)
    sim = Pipeline(scan.episode(), closed_loop=False)
    gaps, speeds = [], []
    for sweep in sim.sweeps():
        ego, car = sweep.state.ego, sweep.state.actors[0]
        gaps.append(car.x_m - ego.x_m - (car.length_m + ego.length_m) / 2)
        speeds.append(ego.speed_mps)
    assert min(gaps) > 1.0
    assert speeds[-1] < 0.5 and speeds[0] > 20.0

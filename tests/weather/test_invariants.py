"""Only physically possible returns: every weather model and preset, every rig, several seeds.

Each case renders a small highway scene (vehicles ahead, behind and beside,
guardrails, poles, signs, bushes) through a rig, applies the weather to every
sweep, and checks what any real sensor guarantees, with oracles that do not
use the range image's own bookkeeping:

* no return beyond the sensor's rated range or closer than its minimum range;
* none below the road, beyond range noise;
* none on a ray that the carrying vehicle's body blocks (the ray is cast
  against the body's box by ``scenarios.fidelity.blocked_by_body``,
  independently of the simulator);
* clutter (fog, rain, snow, vegetation, crosstalk) only in front of the
  ray's first hard surface;
* every return's realised power at or above the detection threshold;
* at most one return per ray, and every ray of the sweep accounted for once
  by each effect's bookkeeping.

``make test`` runs every model and preset on every rig with one seed;
``--full`` adds four seeds at three places along the road.
"""

import numpy as np
import pytest

from scenarios.fidelity import blocked_by_body
from sim.lidar import RIGS, level_pose, rig_preset
from sim.lidar_data import Source
from sim.render import render_rig
from sim.scene import SHAPE_OF_CLASS, SceneConfig, VehicleBox, assemble, build_static
from sim.traffic import RoadGeometry, ego_vehicle
from weather import (
    MODELS,
    PRESETS,
    Roadside,
    Vehicles,
    WeatherContext,
    apply_weather,
    parse_spec,
    place_volumes,
)

SPECS = [*MODELS, *PRESETS, "fog-25m+rain:rate_mm_h=50,spray_visibility_m=15+snow-2.5mmh"]
CLUTTER = (Source.FOG, Source.RAIN, Source.SNOW, Source.VEGETATION, Source.NOISE)
EGO_X = 300.0

# (x ahead of the ego, lane offset in lanes, class, length, width, height, speed)
_TRAFFIC = (
    (14.0, 0, "car", 4.5, 1.8, 1.5, 27.0),
    (-11.0, 0, "van", 5.2, 2.0, 2.0, 25.0),
    (2.0, 1, "car", 4.5, 1.8, 1.5, 24.0),
    (-3.0, -1, "heavy", 12.0, 2.55, 3.2, 22.0),
    (35.0, -1, "heavy", 16.5, 2.55, 4.0, 23.0),
    (60.0, 1, "car", 4.5, 1.8, 1.5, 28.0),
)


def ego_shape(rig) -> str:
    """The body shape the pipeline gives the rig's vehicle (the traffic ego's class)."""
    return SHAPE_OF_CLASS[ego_vehicle(rig).body.name]


def _world(rig_name: str, spec_text: str, x_m: float):
    rig = rig_preset(rig_name)
    road = RoadGeometry.straight(3, 3.75, length_m=1000.0)
    static = build_static(road, SceneConfig(pole_spacing_m=25.0, sign_spacing_m=50.0))
    lane = -3.75
    cars = [
        VehicleBox(k + 1, x_m + dx, lane + dl * 3.75, 0.0, length, width, height, 0.5, shape)
        for k, (dx, dl, shape, length, width, height, _) in enumerate(_TRAFFIC)
    ]
    body_x = x_m  # the ego's body centre; its rear axle is reference_x_m from it
    ego = VehicleBox(
        0, body_x, lane, 0.0, rig.vehicle_length_m, rig.vehicle_width_m, rig.vehicle_height_m, 0.0,
        ego_shape(rig),
    )  # fmt: skip
    scene = assemble(static, cars, ego, window=(x_m - 250.0, x_m + 250.0))
    vehicle_to_world = level_pose(body_x + rig.reference_x_m, lane, 0.0, 0.0)
    spec = parse_spec(spec_text)
    volumes = None
    if spec.vegetation is not None:
        roadside = Roadside(road.y_max_m, road.y_min_m, 0.0, 1000.0)
        volumes = place_volumes(roadside, spec.vegetation, np.random.default_rng(11))
    movers = [ego, *cars]
    speeds = [25.0] + [t[-1] for t in _TRAFFIC]
    vehicles = Vehicles(
        np.array([[v.x_m, v.y_m, v.height_m / 2] for v in movers]),
        np.array([[v.length_m, v.width_m, v.height_m] for v in movers]),
        np.zeros(len(movers)),
        np.array(speeds),
    )
    return rig, scene, vehicle_to_world, spec, volumes, vehicles


def _check(rig_name: str, spec_text: str, seed: int, x_m: float = EGO_X) -> dict:
    rig, scene, pose, spec, volumes, vehicles = _world(rig_name, spec_text, x_m)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(rig.sensors))]
    images = render_rig(scene, rig, pose, rngs)
    clutter = 0
    for image, mount in zip(images, rig.poses, strict=True):
        context = WeatherContext(np.linalg.inv(pose @ mount), volumes, vehicles)
        result = apply_weather(
            image, spec, np.random.SeedSequence([seed, image.sensor_id]), context
        )
        out, cal = result.image, image.calibration
        # bookkeeping: each effect accounts for every ray exactly once
        for report in result.reports:
            assert report.n_rays == out.range_m.size
            assert sum(report.totals().values()) == out.range_m.size
        hit = out.hit
        r = out.range_m[hit]
        assert r.min(initial=np.inf) >= cal.min_range_m and r.max(initial=0) <= cal.max_range_m
        assert np.all(out.margin[hit] >= 1.0)  # realised power at or above the threshold
        # none on a ray the body blocks, in any weather
        blocked = blocked_by_body(rig, mount, image.directions(), cal.max_range_m, ego_shape(rig))
        assert blocked.any() or rig_name != "car_1x32"  # the car's roof is seen
        assert not hit[blocked].any(), f"{int(hit[blocked].sum())} returns on rays the body blocks"
        # clutter in front of the first hard surface (the sensor faults' jitter aside)
        tolerance = 5 * (cal.range_noise_m + (spec.noise.range_sigma_m if spec.noise else 0.0))
        is_clutter = np.isin(out.source, CLUTTER)
        assert np.all(out.range_m[is_clutter] < image.hard_range_m[is_clutter] + tolerance)
        clutter += int(is_clutter.sum())
        # never below the road; at most one point per ray, in the vehicle frame
        cloud = out.to_points()
        assert len(cloud) == int(hit.sum())
        z_world = cloud.xyz_m[:, 2].astype(float) + pose[2, 3]
        assert z_world.min(initial=0.0) >= -tolerance, "a return below the road"
    return {"clutter": clutter}


@pytest.mark.parametrize("rig", sorted(RIGS))
@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("seed", [1])
def test_every_return_is_physically_possible(rig, spec, seed):
    _check(rig, spec, seed)


@pytest.mark.slow
@pytest.mark.parametrize("rig", sorted(RIGS))
@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("seed", [2, 3, 4, 5])
def test_every_return_is_physically_possible_along_the_road(rig, spec, seed):
    for x in (200.0, 450.0, 700.0):
        _check(rig, spec, seed, x)


def test_the_checks_see_clutter_and_the_blocked_rays():
    """The invariants are tested on sweeps that have clutter near the body to get wrong."""
    assert _check("car_1x32", "fog-25m", 1)["clutter"] > 1000
    assert _check("bus_6x32", "rain-50mmh", 1)["clutter"] > 500
    assert _check("van_4x32", "vegetation-dense", 1)["clutter"] > 500

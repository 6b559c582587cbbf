"""Sensor rendering: closed-form ranges, the detection probability, intensities, occluders."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.special import ndtr

from adathresh.types import InputError
from sim.lidar import bus_6x32, car_1x32, hdl32e, hdl64e, level_pose
from sim.lidar_data import PointCloud, Source
from sim.render import merged_cloud, render_rig, render_sweep, sweep_hits
from sim.scene import SceneConfig, VehicleBox, assemble, build_static
from sim.traffic import RoadGeometry

BARE = SceneConfig(guardrail=False, pole_spacing_m=1e6)


def _quiet(sensor, **calibration):
    """The sensor without range noise (and with any calibration fields changed)."""
    cal = replace(sensor.calibration, range_noise_m=0.0, **calibration)
    return replace(sensor, calibration=cal)


def _scene(vehicles=(), ego=None, lanes=3):
    return assemble(
        build_static(RoadGeometry.straight(lanes, length_m=2000), BARE),
        list(vehicles),
        ego,
        window=(-100, 2100),
    )


def _wall(distance_m, reflectivity, object_id=5):
    """A 60 m wide, 30 m tall wall facing a sensor at x = 500, ``distance_m`` ahead."""
    return VehicleBox(object_id, 500.0 + distance_m + 0.1, 0.0, 0.0, 0.2, 60.0, 30.0, reflectivity)


def test_ground_ranges_follow_closed_forms_and_every_ray_ends_at_its_first_surface():
    sensor, h = _quiet(hdl32e()), 1.9
    image = render_sweep(_scene(), sensor, level_pose(500.0, 0.0, h, 0.0), np.random.default_rng(0))
    el = np.radians(sensor.elevation_deg)
    down = el < 0
    expected = h / np.sin(-el[down])
    col = np.argmin(np.abs(sensor.column_azimuth_deg()))  # along +x: asphalt or paint
    # every downward ray ends at the ground within the rated range, returned or not
    within = expected <= sensor.max_range_m
    np.testing.assert_allclose(image.hard_range_m[down, col][within], expected[within], rtol=1e-6)
    assert np.isinf(image.hard_range_m[down, col][~within]).all()
    assert np.isinf(image.hard_range_m[~down]).all()  # no scene above the horizon
    got = image.range_m[down, col]
    seen = np.isfinite(got)
    np.testing.assert_allclose(got[seen], expected[seen], rtol=1e-6)
    assert np.all(image.source[down, col][seen] == Source.GROUND)
    # a calibrated-reflectivity sensor reports the ground's reflectivity x cos^0 (KITTI's law)
    assert BARE.ground_incidence_exponent == 0.0
    np.testing.assert_allclose(
        image.intensity[down, col][seen], BARE.asphalt_reflectivity, rtol=1e-6
    )
    assert np.all(image.margin[image.hit] >= 1.0) and np.all(image.margin[~image.hit] == 0)


def test_detection_probability_is_the_normal_cdf_of_the_log_margin():
    """A wall of known reflectivity: detected rays match Phi(ln q / sigma) per range band."""
    sensor = _quiet(hdl32e())
    cal = sensor.calibration
    for distance, rho in ((20.0, 0.05), (40.0, 0.3), (70.0, 0.5)):
        scene = _scene([_wall(distance, rho)])
        pose = level_pose(500.0, 0.0, 1.0, 0.0)
        hits = sweep_hits(scene, sensor, pose)
        on = scene.tag_object_id[hits.tag] == 5
        q = cal.margin(hits.signal[on] / hits.range_m[on] ** 2)
        p = cal.detection_probability(q)
        expected, spread = p.sum(), np.sqrt((p * (1 - p)).sum())
        assert 0.05 < p.mean() < 0.95  # the band tests the curve, not its tails
        counts = [
            np.count_nonzero(
                render_sweep(scene, sensor, pose, np.random.default_rng(s)).object_id == 5
            )
            for s in range(4)
        ]
        assert abs(np.mean(counts) - expected) < 3 * spread / 2  # 4 sweeps: sigma / 2
    # the same curve in closed form: a 10 % target at the reference range is a coin flip,
    # e times the margin is one sigma up
    assert cal.detection_probability(1.0) == pytest.approx(0.5)
    assert cal.detection_probability(np.exp(cal.detection_sigma)) == pytest.approx(ndtr(1.0))


def test_a_sharp_calibration_detects_exactly_the_margins_of_at_least_one():
    sensor = _quiet(hdl32e(), detection_sigma=0.0)
    scene = _scene([_wall(60.0, 0.2)])
    pose = level_pose(500.0, 0.0, 1.0, 0.0)
    hits = sweep_hits(scene, sensor, pose)
    detected = sensor.calibration.margin(hits.signal / hits.range_m**2) >= 1.0
    image = render_sweep(scene, sensor, pose, np.random.default_rng(3))
    assert set(np.flatnonzero(image.hit.ravel())) == set(hits.ray[detected])


def test_intensity_of_a_lambertian_wall_follows_the_sensor_response():
    """KITTI's response: range-compensated to 20 m, then R^(-2 exponent), times reflectivity^0.5."""
    sensor = _quiet(
        hdl64e(), intensity_sigma=0.0, intensity_floor=0.0, intensity_step=0.0, detection_sigma=0.0
    )
    cal = sensor.calibration
    rho = 0.5
    pose = level_pose(500.0, 0.0, 1.0, 0.0)
    for distance in (10.0, 20.0, 40.0, 80.0):
        image = render_sweep(_scene([_wall(distance, rho)]), sensor, pose, np.random.default_rng(0))
        on = image.object_id == 5
        r, i = image.range_m[on], image.intensity[on]
        cos = distance / r  # normal incidence on the wall at the sensor's height
        falloff = np.minimum(1.0, (cal.normalisation_range_m / r) ** 2)
        expected = cal.intensity_scale * (rho * cos * falloff) ** cal.intensity_exponent
        np.testing.assert_allclose(i, np.minimum(expected, 1.0), rtol=1e-5)
    # the numbers: 0.65 sqrt(0.5) = 0.46 within 20 m, half that at 40 m, a quarter at 80 m
    assert cal.intensity_scale * rho**0.5 == pytest.approx(0.46, abs=0.005)


def test_kitti_intensity_zeros_below_the_floor_and_noise_is_log_normal():
    cal = hdl64e().calibration
    z = np.random.default_rng(0).standard_normal(200_000).astype(np.float32)
    power = np.float32(0.2 / 30.0**2)  # asphalt at 30 m
    i = cal.intensity(np.full(z.shape, power), np.full(z.shape, 30.0, np.float32), z)
    median = cal.intensity_scale * (0.2 * (20 / 30) ** 2) ** 0.5
    share_zero = ndtr(np.log(cal.intensity_floor / median) / cal.intensity_sigma)
    assert np.mean(i == 0) == pytest.approx(share_zero, abs=0.01)
    assert np.median(i[i > 0]) > median and i[i > 0].min() >= cal.intensity_floor


def test_dark_cars_thin_out_before_white_ones():
    sensor = hdl32e()
    pose = level_pose(500.0, 0.0, 1.9, 0.0)
    white = VehicleBox(5, 527.25, 0.0, 0.0, 4.5, 1.8, 1.5, 0.56, "car")
    black = VehicleBox(6, 527.25, 0.0, 0.0, 4.5, 1.8, 1.5, 0.01, "car")

    def points_on(car, seed):
        image = render_sweep(_scene([car]), sensor, pose, np.random.default_rng(seed))
        return np.count_nonzero(image.object_id == car.object_id)

    counts = [sum(points_on(car, s) for s in range(3)) for car in (white, black)]
    assert counts[0] > 3 * counts[1] > 0


def test_ego_body_occludes_without_returns_and_ends_the_rays_it_blocks():
    rig = car_1x32()
    ego = VehicleBox(0, 500.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5)
    vehicle_to_world = level_pose(500.0 + rig.reference_x_m, 0.0, 0.0, 0.0)
    images = render_rig(_scene(ego=ego), rig, vehicle_to_world, [np.random.default_rng(0)])
    image = images[0]
    assert not np.any(image.object_id == 0)
    # the roof blocks the steep beams: their rays have no open part and no return
    roof = image.hard_range_m == 0
    assert roof.sum() > 1000 and not image.hit[roof].any()
    assert np.all(image.open_end_m[roof] == 0)
    cloud = merged_cloud(images)
    # ground points lie at z = 0 in the vehicle frame, none under the car's own body
    ground = cloud.xyz_m[cloud.source == Source.GROUND]
    np.testing.assert_allclose(ground[:, 2], 0.0, atol=0.1)
    body_x = -rig.reference_x_m
    under = (np.abs(ground[:, 0] - body_x) < 2.0) & (np.abs(ground[:, 1]) < 0.8)
    assert not under.any()


def test_rig_merges_every_sensor_and_is_deterministic():
    rig = bus_6x32()
    scene = _scene([VehicleBox(1, 530.0, -4.0, 0.0, 4.5, 1.8, 1.5, 0.5)])
    pose = level_pose(500.0, 0.0, 0.0, 0.0)

    def frame(seed):
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
        return merged_cloud(render_rig(scene, rig, pose, rngs))

    a, b = frame(1), frame(1)
    np.testing.assert_array_equal(a.xyz_m, b.xyz_m)
    assert set(np.unique(a.sensor_id)) == set(range(6))
    assert not np.array_equal(a.xyz_m, frame(2).xyz_m)
    with pytest.raises(InputError, match="6 sensors"):
        render_rig(scene, rig, pose, [np.random.default_rng(0)])


def test_compiled_range_image_arrays_match_their_numpy_twin():
    pytest.importorskip("numba")
    from sim.render import _image_arrays, _image_arrays_numpy

    rng = np.random.default_rng(4)
    shape, m, n_tags = (4, 50), 120, 7
    ray = np.sort(rng.choice(shape[0] * shape[1], m, replace=False))
    args = (
        shape,
        ray,
        rng.random(m) < 0.8,
        rng.uniform(1, 100, m).astype(np.float32),
        rng.random(m, np.float32),
        rng.uniform(1, 5, m).astype(np.float32),
        rng.integers(0, n_tags, m).astype(np.int32),
        rng.integers(1, 9, n_tags).astype(np.uint8),
        rng.integers(-1, 30, n_tags).astype(np.int32),
    )
    fast, slow = _image_arrays(*args), _image_arrays_numpy(*args)
    for a, b in zip(fast, slow, strict=True):
        assert a.shape == shape and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert np.isinf(slow[0]).sum() == shape[0] * shape[1] - args[2].sum()


def test_compiled_merged_cloud_equals_the_merged_clouds_of_each_sweep():
    pytest.importorskip("numba")
    rig = bus_6x32()
    cars = [VehicleBox(i + 1, 520.0 + 9 * i, -4.0 + 3 * (i % 3), 0.1 * i, 4.5, 1.8, 1.5, 0.5)
            for i in range(5)]  # fmt: skip
    images = render_rig(_scene(cars), rig, level_pose(500.0, 0.0, 0.0, 0.2),
                        [np.random.default_rng(s) for s in range(6)])  # fmt: skip
    fast = merged_cloud(images)
    slow = PointCloud.merge([image.to_points() for image in images])
    assert len(fast) == sum(int(np.isfinite(image.range_m).sum()) for image in images) > 1000
    for name, column in slow.columns().items():
        assert fast.columns()[name].dtype == column.dtype
        np.testing.assert_array_equal(fast.columns()[name], column, err_msg=name)
    assert merged_cloud([]).xyz_m.shape == (0, 3)


def test_compiled_detection_of_hits_matches_its_numpy_twin():
    pytest.importorskip("numba")
    from sim.render import _detected, _detected_numpy

    sensor = hdl32e()
    cars = [VehicleBox(i + 1, 510.0 + 12 * i, -3.5 * (i % 3), 0.2 * i, 4.5, 1.8, 1.5, 0.1 + 0.1 * i)
            for i in range(6)]  # fmt: skip
    hits = sweep_hits(_scene(cars), sensor, level_pose(500.0, 0.0, 1.9, 0.0))
    normal = np.random.default_rng(2).standard_normal(len(hits.ray), np.float32)
    fast, slow = (
        _detected(hits, sensor.calibration, normal),
        _detected_numpy(hits, sensor.calibration, normal),
    )
    for a, b in zip(fast, slow, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert 0 < len(fast[0]) < len(hits.ray)  # some pulses are missed, most detected

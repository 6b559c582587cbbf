"""Sensor rendering: closed-form ranges and intensities, the detection limit, occluders."""

from dataclasses import replace

import numpy as np
import pytest

from sim.lidar import bus_6x32, car_1x32, hdl32e, level_pose
from sim.scan import Source
from sim.scene import SceneConfig, VehicleBox, assemble, build_static
from sim.sweep import MIN_REFLECTIVITY, merged_cloud, render_rig, render_sweep
from sim.traffic import RoadGeometry

NOISELESS = replace(hdl32e(), range_noise_m=0.0)
BARE = SceneConfig(guardrail=False, pole_spacing_m=1e6)


def _scene(vehicles=(), ego=None, lanes=3):
    return assemble(
        build_static(RoadGeometry.straight(lanes, length_m=2000), BARE),
        list(vehicles),
        ego,
        window=(-100, 2100),
    )


def test_ground_ranges_and_intensities_follow_closed_forms():
    h = 1.9
    image = render_sweep(
        _scene(), NOISELESS, level_pose(500.0, 0.0, h, 0.0), np.random.default_rng(0)
    )
    el = np.radians(NOISELESS.elevation_deg)
    down = el < 0
    expected = h / np.sin(-el[down])
    # along +x (column at azimuth 0) every downward beam hits asphalt or paint
    col = np.argmin(np.abs(NOISELESS.column_azimuth_deg()))
    got = image.range_m[down, col]
    # rough asphalt: reflectivity * cos(incidence) ** exponent, with cos = sin(-elevation)
    ground_signal = BARE.asphalt_reflectivity * np.sin(-el[down]) ** BARE.ground_incidence_exponent
    seen = np.isfinite(got)
    np.testing.assert_allclose(got[seen], expected[seen], rtol=1e-6)
    np.testing.assert_allclose(image.intensity[down, col][seen], ground_signal[seen], rtol=1e-5)
    assert np.all(image.source[down, col][seen] == Source.GROUND)
    assert not np.isfinite(image.range_m[~down]).any()  # no scene above the horizon
    # grazing ground fades: the detection limit rho*cos/R^2 >= MIN_REFLECTIVITY/R_max^2
    visible = ground_signal / expected**2 >= MIN_REFLECTIVITY / NOISELESS.max_range_m**2
    np.testing.assert_array_equal(seen, visible)


def test_vehicle_face_range_and_dark_cars_fade():
    car = VehicleBox(5, 520.0 + 2.25, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5)  # rear face at 20 m
    image = render_sweep(
        _scene([car]), NOISELESS, level_pose(500.0, 0.0, 1.0, 0.0), np.random.default_rng(0)
    )
    col = np.argmin(np.abs(NOISELESS.column_azimuth_deg()))
    beam = int(np.flatnonzero(NOISELESS.elevation_deg == 0.0)[0])
    assert image.range_m[beam, col] == pytest.approx(20.0, abs=1e-5)
    assert image.object_id[beam, col] == 5 and image.source[beam, col] == Source.VEHICLE
    assert image.intensity[beam, col] == pytest.approx(0.5, abs=1e-6)
    # a black car (reflectivity 0.05) at 90 m is below the detection limit at normal incidence
    far = VehicleBox(6, 590.0 + 2.25, 0.0, 0.0, 4.5, 1.8, 1.5, 0.05)
    image = render_sweep(
        _scene([far]), NOISELESS, level_pose(500.0, 0.0, 1.0, 0.0), np.random.default_rng(0)
    )
    assert not np.any(image.object_id == 6)
    assert 0.05 / 90**2 < MIN_REFLECTIVITY / 100**2


def test_ego_body_occludes_without_returns_and_points_land_in_vehicle_frame():
    rig = car_1x32()
    ego = VehicleBox(0, 500.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5)
    vehicle_to_world = level_pose(500.0 + rig.reference_x_m, 0.0, 0.0, 0.0)
    images = render_rig(_scene(ego=ego), rig, vehicle_to_world, [np.random.default_rng(0)])
    assert not np.any(images[0].object_id == 0)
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

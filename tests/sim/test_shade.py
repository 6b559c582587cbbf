"""The compiled shading kernel against its numpy twin."""

import numpy as np
import pytest

from sim.lidar import level_pose, vlp32c
from sim.raycast import cast_sweep
from sim.scene import SceneConfig, VehicleBox, assemble, build_static
from sim.shade import shade, shade_numpy
from sim.traffic import RoadGeometry

pytest.importorskip("numba")


@pytest.mark.parametrize("seed, exponent", [(0, 0.0), (1, 0.0), (2, 0.6), (3, 1.0)])
def test_shade_kernel_matches_numpy_twin(seed, exponent):
    rng = np.random.default_rng(seed)
    road = RoadGeometry.straight(4, 3.75, length_m=1000)
    config = SceneConfig(pole_spacing_m=20, ground_incidence_exponent=exponent)
    static = build_static(road, config)
    cars = [
        VehicleBox(
            i + 1,
            450 + rng.uniform(-60, 60),
            -3.75 * rng.integers(0, 4),
            rng.uniform(-0.3, 0.3),
            4.5,
            1.8,
            1.5,
            rng.uniform(0.1, 0.8),
        )
        for i in range(25)
    ]
    ego = VehicleBox(0, 450.0, 0.0, 0.0, 5.2, 2.0, 2.0, 0.0)
    scene = assemble(static, cars, ego, window=(300, 600))
    sensor = vlp32c()
    pose = level_pose(450.0 + rng.uniform(-1, 1), rng.uniform(-1, 1), 2.2, rng.uniform(-0.5, 0.5))
    prims = scene.primitives.transformed(np.linalg.inv(pose))
    range_m, tag = cast_sweep(prims, sensor)
    args = (
        scene,
        prims,
        range_m,
        tag,
        sensor.ray_directions(),
        pose,
        sensor.min_range_m,
        sensor.max_range_m,
    )
    fast, slow = shade(*args), shade_numpy(*args)
    np.testing.assert_array_equal(fast.hard_range_m, slow.hard_range_m)
    np.testing.assert_array_equal(fast.ray, slow.ray)  # the same rays can return
    np.testing.assert_array_equal(fast.range_m, slow.range_m)
    np.testing.assert_allclose(fast.signal, slow.signal, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(fast.tag, slow.tag)
    # the ego's body blocks rays without returning: hard range 0, no hit
    body = fast.hard_range_m.ravel() == 0
    assert body.any() and not np.isin(fast.ray, np.flatnonzero(body)).any()
    # the scene exercises every branch: ground (asphalt, paint, shoulder), boxes, poles
    assert {0} < set(np.unique(fast.tag).tolist())
    on_ground = fast.tag == 0
    cos_incidence = np.abs(sensor.ray_directions().reshape(-1, 3)[fast.ray[on_ground], 2])
    reflectivity = fast.signal[on_ground] / cos_incidence**exponent
    assert len(np.unique(np.round(reflectivity, 6))) >= 3

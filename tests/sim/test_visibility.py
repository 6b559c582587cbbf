"""Occlusion labels: the share of its free rays that reach an object (visible_fraction)."""

import numpy as np
import pytest

from sim.lidar import level_pose, rig_preset
from sim.raycast import cast_sweep
from sim.raycast.primitives import Primitives
from sim.render import visible_fraction
from sim.scene import SceneConfig, VehicleBox, assemble, build_static
from sim.traffic import RoadGeometry

EGO_X = 450.0
FREE, BEHIND, HIDDEN, FAR = 1, 2, 3, 4
CARS = [
    VehicleBox(FREE, 470.0, -7.5, 0.0, 4.5, 1.8, 1.5, 0.5),  # alone two lanes over
    VehicleBox(10, 470.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5),  # the lead car ...
    VehicleBox(BEHIND, 485.0, -1.6, 0.1, 4.5, 1.8, 1.5, 0.5),  # ... shadows part of this one
    VehicleBox(11, 430.0, 0.0, 0.0, 12.0, 2.5, 4.0, 0.5),  # a truck behind the ego ...
    VehicleBox(HIDDEN, 405.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5),  # ... hides this car entirely
    VehicleBox(FAR, 680.0, -3.75, 0.0, 4.5, 1.8, 1.5, 0.5),  # beyond both rated ranges (100, 200 m)
]


def _scene(rig):
    static = build_static(RoadGeometry.straight(4, 3.75, length_m=1000), SceneConfig())
    size = (rig.vehicle_length_m, rig.vehicle_width_m, rig.vehicle_height_m)
    ego = VehicleBox(0, EGO_X, 0.0, 0.0, *size, 0.0)
    return assemble(static, CARS, ego, window=(300, 700))


def _only(prims, tags):
    box, cyl = np.isin(prims.box_tag, tags), np.isin(prims.cyl_tag, tags)
    return Primitives(
        None,
        prims.ground_tag,
        prims.box_center[box],
        prims.box_half[box],
        prims.box_yaw[box],
        prims.box_tag[box],
        prims.cyl_center[cyl],
        prims.cyl_z[cyl],
        prims.cyl_radius[cyl],
        prims.cyl_tag[cyl],
    )


def _brute_force(scene, rig, vehicle_to_world, object_id):
    """Rays whose first hit is the object, and rays that hit it with nothing else there."""
    tags = np.flatnonzero(scene.tag_object_id == object_id)
    reached = free = 0
    for sensor, mount in zip(rig.sensors, rig.poses, strict=True):
        prims = scene.primitives.transformed(np.linalg.inv(vehicle_to_world @ mount))
        r, tag = cast_sweep(prims, sensor)
        r_alone, _ = cast_sweep(_only(prims, tags), sensor)
        in_range = (r >= sensor.min_range_m) & (r <= sensor.max_range_m)
        reached += np.count_nonzero(np.isin(tag, tags) & in_range)
        free += np.count_nonzero((r_alone >= sensor.min_range_m) & (r_alone <= sensor.max_range_m))
    return reached, free


@pytest.mark.parametrize("rig_name", ["car_1x32", "bus_6x32"])
def test_visible_fraction_is_the_share_of_free_rays_that_reach_the_object(rig_name):
    rig = rig_preset(rig_name)
    scene = _scene(rig)
    pose = level_pose(EGO_X, 0.0, 0.0, 0.0)
    ids = [FREE, BEHIND, HIDDEN, FAR]
    got = dict(zip(ids, visible_fraction(scene, rig, pose, ids), strict=True))
    counts = {oid: _brute_force(scene, rig, pose, oid) for oid in ids}
    for oid, (reached, free) in counts.items():
        assert got[oid] == (reached / free if free else 0.0), oid
    assert 0 < counts[BEHIND][0] < counts[BEHIND][1]  # partly in the lead car's shadow
    assert counts[HIDDEN][0] == 0 < counts[HIDDEN][1]  # all in the truck's
    assert counts[FAR] == (0, 0)
    if rig_name == "car_1x32":  # the roof sensor sees the car two lanes over whole
        assert got[FREE] == 1.0

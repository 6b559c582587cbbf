import numpy as np
import pytest

from adathresh.types import InputError
from sim.lidar_data import Source
from sim.scene import (
    GROUND_TAG,
    SceneConfig,
    VehicleBox,
    assemble,
    build_static,
)
from sim.traffic import RoadGeometry


def test_straight_road_layout():
    road = RoadGeometry.straight(3, 4.0)
    assert road.lane_center_y_m.tolist() == [0.0, -4.0, -8.0]
    assert road.boundary_y_m.tolist() == [2.0, -2.0, -6.0, -10.0]
    assert road.boundary_line_types == ("continuous", "striped", "striped", "continuous")
    assert (road.y_min_m, road.y_max_m) == (-10.0, 2.0)


def test_ground_reflectivity_markings_asphalt_shoulder():
    road = RoadGeometry.straight(2, 4.0)
    scene = assemble(build_static(road), [])
    cfg = scene.config
    x = np.array([1.0, 1.0, 6.0, 1.0, 1.0])
    y = np.array([0.0, -2.0, -2.0, 2.0, 5.0])  # lane, stripe on, stripe gap, edge line, shoulder
    np.testing.assert_array_equal(
        scene.ground_reflectivity(x, y),
        [
            cfg.asphalt_reflectivity,
            cfg.marking_reflectivity,
            cfg.asphalt_reflectivity,
            cfg.marking_reflectivity,
            cfg.shoulder_reflectivity,
        ],
    )


def test_assemble_tags_map_to_objects_and_sources():
    road = RoadGeometry.straight(2, 4.0, length_m=1000)
    static = build_static(road, SceneConfig(pole_spacing_m=100))
    cars = [
        VehicleBox(7, 30.0, 0.0, 0.1, 4.5, 1.8, 1.5, 0.4),
        VehicleBox(9, 60.0, -4.0, 0.0, 12.0, 2.5, 3.5, 0.6),
    ]
    ego = VehicleBox(0, 0.0, 0.0, 0.0, 4.5, 1.8, 1.5, 0.5)
    scene = assemble(static, cars, ego, window=(-150, 150))
    p = scene.primitives
    assert scene.tag_source[GROUND_TAG] == Source.GROUND and p.ground_z == 0.0
    vehicle_tags = p.box_tag[scene.tag_source[p.box_tag] == Source.VEHICLE]
    assert scene.tag_object_id[vehicle_tags].tolist() == [7, 9]
    assert scene.tag_reflectivity[vehicle_tags].tolist() == [0.4, 0.6]
    bus = p.box_tag == vehicle_tags[1]
    np.testing.assert_allclose(p.box_center[bus][0], [60.0, -4.0, 1.75])
    np.testing.assert_allclose(p.box_half[bus][0], [6.0, 1.25, 1.75])
    ego_tag = p.box_tag[-1]
    assert scene.tag_source[ego_tag] == Source.NONE and scene.tag_object_id[ego_tag] == 0
    # poles only inside the window, on both shoulders
    assert p.n_cylinders == 2 * 2 and np.all(np.abs(p.cyl_center[:, 0]) <= 150)
    # two guardrails, the sign at x = 0 (one every 250 m), two vehicles and the ego
    assert p.n_boxes == 2 + 1 + 2 + 1
    assert np.all(scene.tag_source[p.cyl_tag] == Source.STRUCTURE)


def test_bad_config():
    with pytest.raises(InputError, match="asphalt_reflectivity"):
        SceneConfig(asphalt_reflectivity=0)
    with pytest.raises(InputError, match="lanes"):
        RoadGeometry.straight(0)

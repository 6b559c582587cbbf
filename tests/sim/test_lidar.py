import math

import numpy as np
import pytest

from adathresh.types import InputError
from sim.lidar import (
    RIGS,
    SensorModel,
    hdl32e,
    hdl64e,
    level_pose,
    rig_preset,
    sensor_preset,
    vlp32c,
)


def test_hdl32e_table():
    s = hdl32e()
    el = np.sort(s.elevation_deg)
    assert len(np.unique(el)) == 32
    np.testing.assert_allclose(np.diff(el), 4 / 3, atol=0.01)
    assert (el[0], el[-1]) == (-30.67, 10.67)
    assert s.elevation_deg[15] == 0.0  # laser 15 fires horizontally
    assert s.azimuth_step_deg == pytest.approx(0.166, abs=0.001)  # 46.08 us cycle at 10 Hz
    assert s.n_rays == pytest.approx(69_000, rel=0.01)  # ~695 kpts/s at 10 Hz
    assert s.max_range_m == 100.0


def test_vlp32c_table_and_offsets():
    s = vlp32c()
    el = np.sort(s.elevation_deg)
    assert len(np.unique(el)) == 32 and (el[0], el[-1]) == (-25.0, 15.0)
    dense = el[(el >= -4.0) & (el <= 1.667)]
    assert len(dense) == 18
    np.testing.assert_allclose(np.diff(dense), 1 / 3, atol=0.002)
    assert set(np.abs(s.azimuth_offset_deg)) == {1.4, 4.2}
    assert s.azimuth_step_deg == pytest.approx(0.2)
    az = s.ray_azimuth_deg()
    np.testing.assert_allclose(az[:, 900] - s.column_azimuth_deg()[900], s.azimuth_offset_deg)
    assert az.min() >= -180 and az.max() < 180


def test_hdl64e_matches_kitti_rings():
    el = hdl64e().elevation_deg
    assert len(el) == 64
    assert el.max() == pytest.approx(2.86) and el.min() == pytest.approx(-23.6, abs=0.01)
    assert np.mean(-np.diff(el)) == pytest.approx(26.46 / 63, abs=0.001)


def test_ray_directions_are_unit_and_match_angles():
    s = vlp32c()
    d = s.ray_directions()
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    np.testing.assert_allclose(np.degrees(np.arcsin(d[:, 0, 2])), s.elevation_deg, atol=1e-9)


@pytest.mark.parametrize(
    "name, count, sensor",
    [("car_1x32", 1, "hdl32e"), ("van_4x32", 4, "vlp32c"), ("bus_6x32", 6, "vlp32c")],
)
def test_rig_presets(name, count, sensor):
    rig = rig_preset(name)
    assert len(rig.sensors) == count and all(s.name == sensor for s in rig.sensors)
    # sensors sit on the roof, within the body's footprint
    for pose in rig.poses:
        x, y, z = pose[:3, 3]
        assert z >= rig.vehicle_height_m
        assert abs(y) <= rig.vehicle_width_m / 2
    # their yaws spread around the vehicle for multi-sensor rigs
    yaws = sorted(np.degrees(np.arctan2(p[1, 0], p[0, 0])) for p in rig.poses)
    assert count == 1 or yaws[-1] - yaws[0] >= 180


def test_bad_input():
    with pytest.raises(InputError, match="valid: hdl32e"):
        sensor_preset("hdl16")
    with pytest.raises(InputError, match="valid"):
        rig_preset("truck_8x32")
    with pytest.raises(InputError, match="n_azimuth"):
        SensorModel("x", [0.0], [0.0], n_azimuth=0)
    with pytest.raises(InputError, match="elevation_deg"):
        SensorModel("x", [95.0], [0.0], n_azimuth=10)
    tilted = level_pose(0, 0, 2)
    tilted[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    with pytest.raises(InputError, match="level"):
        from sim.lidar import Rig

        Rig("t", (hdl32e(),), (tilted,), 4, 2, 1.5)
    assert set(RIGS) == {"car_1x32", "van_4x32", "bus_6x32", "car_1x64"}


def test_kitti_car_sees_the_road_1_73_m_below_its_hdl64e():
    # KITTI's recording car (Geiger et al. 2013): the calibration setting of the detector
    from sim.lidar import car_1x64
    from sim.lidar_data import Source
    from tests.sim.frames import render

    rig = car_1x64()
    assert [s.name for s in rig.sensors] == ["hdl64e"]
    cloud, poses = render([], rig=rig)
    ground = cloud.xyz_m[cloud.source == Source.GROUND]
    assert np.median(ground[:, 2]) - poses[0][2, 3] == pytest.approx(-1.73, abs=0.02)


def test_front_blind_zone_of_the_rigs():
    from sim.control import PlannerConfig
    from sim.lidar import rig_preset

    bus = rig_preset("bus_6x32")
    # VLP-32C 3.3 m up at x = 9.4 m, lowest beam -25 deg; the bumper at 9.5 m
    expected = 9.4 + (3.3 - 1.5) / math.tan(math.radians(25.0)) - 9.5
    assert bus.front_blind_m(1.5) == pytest.approx(expected)
    assert rig_preset("car_1x32").front_blind_m(1.5) == 0.0  # 1.9 m up, the roof's centre
    # the bus stops where it still sees a car's rear; the car keeps IDM's 2 m
    assert PlannerConfig.for_rig(bus, "bus").jam_gap_m == pytest.approx(expected + 0.5)
    assert PlannerConfig.for_rig(rig_preset("car_1x32"), "car").jam_gap_m == 2.0

"""LiDAR sensor models and multi-sensor rigs, as data.

Presets carry the manufacturers' vertical angle tables:

* ``hdl32e``: Velodyne HDL-32E, elevations -30.67 ... +10.67 deg in 4/3 deg
  steps (ROS ``velodyne_pointcloud/params/32db.yaml``; HDL-32E User's
  Manual), 100 m range, 0.166 deg azimuth step at 10 Hz (a 46.08 us firing
  cycle), +-2 cm range accuracy.
* ``vlp32c``: Velodyne VLP-32C, elevations -25 ... +15 deg, dense 1/3 deg
  spacing around the horizon, with per-laser azimuth offsets of +-1.4 and
  +-4.2 deg (``VeloView-VLP-32C.yaml``), 200 m, 0.2 deg at 10 Hz, +-3 cm.
* ``hdl64e``: Velodyne HDL-64E as it appears in KITTI's scans (for
  comparison with KITTI): 64 rings, an upper block of 32 from +2.86 deg in
  0.337 deg steps and a lower block of 32 ending at -23.6 deg in 0.495 deg
  steps with a 0.667 deg gap, 0.18 deg azimuth step (2000 columns), 120 m.
  These are the apparent ring elevations and spacing measured on the real
  KITTI frames in ``shared/data/kitti_real`` (its README), not the factory
  table, so that simulated densities compare with KITTI's.

Beam divergence defaults to 3 mrad (LISA's and the snow simulation's value;
the datasheets' figures were not confirmed).

Detection and intensity (:class:`sim.lidar_data.SensorCalibration`): the HDL-64E
is calibrated on KITTI (:data:`KITTI_HDL64E`); the HDL-32E and VLP-32C share
its detection curve, scaled to their rated ranges, and report calibrated
reflectivity (Velodyne's later sensors range-compensate their intensity).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from adathresh.types import InputError, frozen_array
from sim.lidar_data import SensorCalibration

_HDL32E_ELEVATION_DEG = np.array(
    [
        -30.67,
        -9.33,
        -29.33,
        -8.00,
        -28.00,
        -6.67,
        -26.67,
        -5.33,
        -25.33,
        -4.00,
        -24.00,
        -2.67,
        -22.67,
        -1.33,
        -21.33,
        0.00,
        -20.00,
        1.33,
        -18.67,
        2.67,
        -17.33,
        4.00,
        -16.00,
        5.33,
        -14.67,
        6.67,
        -13.33,
        8.00,
        -12.00,
        9.33,
        -10.67,
        10.67,
    ]
)
_VLP32C_ELEVATION_DEG = np.array(
    [
        -25.0,
        -1.0,
        -1.667,
        -15.639,
        -11.31,
        0.0,
        -0.667,
        -8.843,
        -7.254,
        0.333,
        -0.333,
        -6.148,
        -5.333,
        1.333,
        0.667,
        -4.0,
        -4.667,
        1.667,
        1.0,
        -3.667,
        -3.333,
        3.333,
        2.333,
        -2.667,
        -3.0,
        7.0,
        4.667,
        -2.333,
        -2.0,
        15.0,
        10.333,
        -1.333,
    ]
)
_VLP32C_AZIMUTH_OFFSET_DEG = np.array(
    [
        1.4,
        -4.2,
        1.4,
        -1.4,
        1.4,
        -1.4,
        4.2,
        -1.4,
        1.4,
        -4.2,
        1.4,
        -1.4,
        4.2,
        -1.4,
        4.2,
        -1.4,
        1.4,
        -4.2,
        1.4,
        -4.2,
        4.2,
        -1.4,
        1.4,
        -1.4,
        1.4,
        -1.4,
        1.4,
        -4.2,
        4.2,
        -1.4,
        1.4,
        -1.4,
    ]
)


def _hdl64e_kitti_elevation_deg() -> np.ndarray:
    upper = 2.86 - 0.337 * np.arange(32)
    lower = upper[-1] - 0.667 - 0.495 * np.arange(32)
    return np.concatenate([upper, lower])


@dataclass(frozen=True)
class SensorModel:
    """A spinning LiDAR: its ray geometry and its calibration.

    Attributes
    ----------
    name : str
    elevation_deg : ndarray, shape (B,)
        Elevation of each laser in firing order (laser id), degrees.
    azimuth_offset_deg : ndarray, shape (B,)
        Per-laser azimuth offset added to the column azimuth, degrees.
    n_azimuth : int
        Columns per revolution (firings per laser per sweep).
    rotation_hz : float
        Revolutions per second (one sweep per revolution).
    calibration : SensorCalibration
        Range limits, range noise, beam divergence, detection and intensity
        (:class:`sim.lidar_data.SensorCalibration`): the one definition that the
        shading and the weather both read (range images carry it).
    """

    name: str
    elevation_deg: np.ndarray
    azimuth_offset_deg: np.ndarray
    n_azimuth: int
    rotation_hz: float = 10.0
    calibration: SensorCalibration = field(default_factory=SensorCalibration)

    def __post_init__(self):
        el = frozen_array(self.elevation_deg, "elevation_deg", np.float64, (None,))
        if len(el) < 1 or np.any(np.abs(el) >= 90):
            raise InputError("elevation_deg: needs at least one beam, each within (-90, 90) deg")
        object.__setattr__(self, "elevation_deg", el)
        object.__setattr__(
            self,
            "azimuth_offset_deg",
            frozen_array(self.azimuth_offset_deg, "azimuth_offset_deg", np.float64, (len(el),)),
        )
        if int(self.n_azimuth) != self.n_azimuth or self.n_azimuth < 1:
            raise InputError(f"n_azimuth: must be a positive integer, got {self.n_azimuth!r}")
        object.__setattr__(self, "n_azimuth", int(self.n_azimuth))
        if not np.isfinite(self.rotation_hz) or self.rotation_hz <= 0:
            raise InputError("rotation_hz: must be a finite number > 0")
        if not isinstance(self.calibration, SensorCalibration):
            raise InputError("calibration: expected a sim.lidar_data.SensorCalibration")

    @property
    def min_range_m(self) -> float:
        return self.calibration.min_range_m

    @property
    def max_range_m(self) -> float:
        return self.calibration.max_range_m

    @property
    def range_noise_m(self) -> float:
        return self.calibration.range_noise_m

    @property
    def beam_divergence_rad(self) -> float:
        return self.calibration.beam_divergence_rad

    @property
    def n_beams(self) -> int:
        return len(self.elevation_deg)

    @property
    def n_rays(self) -> int:
        return self.n_beams * self.n_azimuth

    @property
    def azimuth_step_deg(self) -> float:
        return 360.0 / self.n_azimuth

    def column_azimuth_deg(self) -> np.ndarray:
        """Azimuth of each column, shape (A,), degrees in [-180, 180)."""
        return -180.0 + self.azimuth_step_deg * np.arange(self.n_azimuth)

    @functools.cached_property
    def _ray_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        # Computed once per sensor: every sweep of every backend casts these exact rays.
        az = self.column_azimuth_deg()[None, :] + self.azimuth_offset_deg[:, None]
        az = (az + 180.0) % 360.0 - 180.0
        el = np.radians(self.elevation_deg)[:, None]
        rad = np.radians(az)
        dirs = np.stack(
            [
                np.cos(el) * np.cos(rad),
                np.cos(el) * np.sin(rad),
                np.broadcast_to(np.sin(el), rad.shape),
            ],
            axis=-1,
        )
        dirs = np.ascontiguousarray(dirs)
        az.setflags(write=False)
        dirs.setflags(write=False)
        return az, dirs

    def ray_azimuth_deg(self) -> np.ndarray:
        """Azimuth of every ray, shape (B, A): column azimuth plus laser offset (read-only)."""
        return self._ray_geometry[0]

    def ray_directions(self) -> np.ndarray:
        """Unit directions of every ray in the sensor frame, shape (B, A, 3) (read-only)."""
        return self._ray_geometry[1]

    def firing_time_s(self) -> np.ndarray:
        """Time of each column within the sweep, shape (A,), seconds from its start."""
        return np.arange(self.n_azimuth) / (self.n_azimuth * self.rotation_hz)


KITTI_HDL64E = SensorCalibration(
    max_range_m=120.0,
    range_noise_m=0.02,
    reference_reflectivity=0.1,
    reference_range_m=45.0,
    detection_sigma=2.0,
    intensity_scale=0.65,
    intensity_exponent=0.5,
    normalisation_range_m=20.0,
    intensity_sigma=0.4,
    intensity_floor=0.14,
)
"""The HDL-64E of KITTI, calibrated on the six frames of ``shared/data/kitti_real``.

Detection (``reference_range_m``, ``detection_sigma``) was fitted to the
share of open rays that return ground per 10 m of range (20-70 m), the
intensity response to the median and the share of zeros of all points per
range bin (``python -m scenarios.fidelity`` prints both); the points on each
labelled vehicle were not fitted and check the result. The fit agrees with
the datasheet ("50 m for pavement, 120 m for cars and foliage"): asphalt
(0.2) at 50 m is detected 60 % of the time. ``detection_sigma`` 2.0 is more
than the 1.28 of fully developed speckle alone (the log of an exponential
variate, Goodman): real surfaces add texture and patches. The intensity is
range-compensated to 20 m and falls as 1/R beyond (exponent 0.5), and reads
0 below 0.14, as KITTI's reflectance does.
"""


def _rated(max_range_m: float, range_noise_m: float) -> SensorCalibration:
    """A calibrated-reflectivity sensor, detection scaled from its rated range like KITTI's.

    The HDL-64E's 50 % range for a 10 % target (45 m) is 0.375 of its rated
    120 m; the same ratio is assumed for the other Velodynes' ratings.
    """
    return SensorCalibration(
        max_range_m=max_range_m,
        range_noise_m=range_noise_m,
        reference_range_m=max_range_m * KITTI_HDL64E.reference_range_m / KITTI_HDL64E.max_range_m,
        detection_sigma=KITTI_HDL64E.detection_sigma,
    )


def hdl32e() -> SensorModel:
    """Velodyne HDL-32E (see the module docstring for sources)."""
    return SensorModel(
        "hdl32e",
        _HDL32E_ELEVATION_DEG,
        np.zeros(32),
        n_azimuth=2170,
        calibration=_rated(100.0, 0.02),
    )


def vlp32c() -> SensorModel:
    """Velodyne VLP-32C with its per-laser azimuth offsets."""
    return SensorModel(
        "vlp32c",
        _VLP32C_ELEVATION_DEG,
        _VLP32C_AZIMUTH_OFFSET_DEG,
        n_azimuth=1800,
        calibration=_rated(200.0, 0.03),
    )


def hdl64e() -> SensorModel:
    """Velodyne HDL-64E with KITTI's apparent ring elevations and calibration."""
    return SensorModel(
        "hdl64e",
        _hdl64e_kitti_elevation_deg(),
        np.zeros(64),
        n_azimuth=2000,
        calibration=KITTI_HDL64E,
    )


SENSORS = {"hdl32e": hdl32e, "vlp32c": vlp32c, "hdl64e": hdl64e}


def sensor_preset(name: str) -> SensorModel:
    """A sensor model by preset name."""
    try:
        return SENSORS[name]()
    except KeyError:
        raise InputError(f"sensor: unknown preset {name!r}; valid: {', '.join(SENSORS)}") from None


def level_pose(x_m: float, y_m: float, z_m: float = 0.0, yaw_rad: float = 0.0) -> np.ndarray:
    """4x4 transform of a level frame at (x, y, z) turned by ``yaw_rad`` about z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = (x_m, y_m, z_m)
    return pose


@dataclass(frozen=True)
class Rig:
    """Sensors mounted on a vehicle.

    Attributes
    ----------
    name : str
    sensors : tuple of SensorModel
    poses : tuple of ndarray (4, 4)
        Sensor-to-vehicle transforms; sensors are level (yaw only), which the
        fast raycaster relies on.
    vehicle_length_m, vehicle_width_m, vehicle_height_m : float
        The carrying vehicle's body, for its own box in the scene.
    reference_x_m : float
        Longitudinal position of the vehicle reference point (rear axle)
        measured from the body centre; the vehicle frame's origin sits there.
    """

    name: str
    sensors: tuple
    poses: tuple
    vehicle_length_m: float
    vehicle_width_m: float
    vehicle_height_m: float
    reference_x_m: float = 0.0

    def __post_init__(self):
        if len(self.sensors) != len(self.poses) or not self.sensors:
            raise InputError("rig: needs one pose per sensor and at least one sensor")
        poses = tuple(frozen_array(p, "pose", np.float64, (4, 4)) for p in self.poses)
        for p in poses:
            if not np.allclose(p[2, :3], [0, 0, 1]) or not np.allclose(p[:2, 2], 0):
                raise InputError("rig: sensors must be mounted level (rotation about z only)")
        object.__setattr__(self, "sensors", tuple(self.sensors))
        object.__setattr__(self, "poses", poses)

    @property
    def front_bumper_x_m(self) -> float:
        """The front bumper's x in the vehicle frame (the rear axle's)."""
        return self.vehicle_length_m / 2 - self.reference_x_m

    def front_blind_m(self, height_m: float) -> float:
        """How far ahead of the front bumper a face ``height_m`` tall stays under every
        front-most sensor's lowest beam, metres (0 when one sees it at the bumper).

        A sensor at height h above the road with its lowest beam at elevation e
        < 0 first reaches ``height_m`` at ``(h - height_m) / tan(-e)`` from its
        mount: closer than that, only the object's far parts return (a bus's
        VLP-32C, 3.3 m up with its lowest beam at -25 deg, loses a car's 1.5 m
        tall rear face within 3.9 m of the bumper).
        """
        reach = []
        for sensor, pose in self.front_sensors():
            drop, lowest = pose[2, 3] - height_m, np.radians(np.min(sensor.elevation_deg))
            if drop <= 0 or lowest >= 0:
                reach.append(pose[0, 3])
            else:
                reach.append(pose[0, 3] + drop / np.tan(-lowest))
        return max(0.0, float(min(reach)) - self.front_bumper_x_m)

    def front_sensors(self) -> list[tuple]:
        """The (sensor, pose) pairs within a metre of the front-most one: the body hides the
        road ahead of it from those behind."""
        foremost = max(pose[0, 3] for pose in self.poses)
        return [(s, p) for s, p in zip(self.sensors, self.poses, strict=True)
                if p[0, 3] >= foremost - 1.0]  # fmt: skip

    @property
    def export_to_vehicle(self) -> np.ndarray:
        """4x4 pose of the rig's virtual sensor, which stands in for KITTI's Velodyne frame.

        At the mean horizontal position of the sensors and the height of the
        highest one, facing forward: for a single sensor, that sensor's own
        position.
        """
        positions = np.array([p[:3, 3] for p in self.poses])
        x, y = positions[:, :2].mean(axis=0)
        return level_pose(x, y, positions[:, 2].max())


def _rig(name, sensor, mounts, length, width, height, reference_x):
    return Rig(
        name,
        tuple(sensor() for _ in mounts),
        tuple(level_pose(x, y, z, np.radians(yaw)) for x, y, z, yaw in mounts),
        length,
        width,
        height,
        reference_x,
    )


def car_1x32() -> Rig:
    """A passenger car (4.5 x 1.8 x 1.5 m) with one HDL-32E on the roof centre."""
    return _rig("car_1x32", hdl32e, [(1.35, 0.0, 1.9, 0.0)], 4.5, 1.8, 1.5, -1.35)


def van_4x32() -> Rig:
    """A van (5.2 x 2.0 x 2.0 m; the paper's Kia Carnival) with four VLP-32C at the roof corners."""
    hx, hy, z = 2.5, 0.95, 2.15
    ref = -1.6
    mounts = [
        (hx - ref, hy, z, 45.0),
        (hx - ref, -hy, z, -45.0),
        (-hx - ref, hy, z, 135.0),
        (-hx - ref, -hy, z, -135.0),
    ]
    return _rig("van_4x32", vlp32c, mounts, 5.2, 2.0, 2.0, ref)


def bus_6x32() -> Rig:
    """A 12 m city bus (12 x 2.55 x 3.2 m; the paper's Hyundai Elec-city) with six VLP-32C.

    Front and rear corners look diagonally out, two mid-side sensors look
    sideways, so that together they cover 360 degrees around the body.
    """
    hx, hy, z = 5.9, 1.2, 3.3
    ref = -3.5
    mounts = [
        (hx - ref, hy, z, 45.0),
        (hx - ref, -hy, z, -45.0),
        (-ref, hy, z, 90.0),
        (-ref, -hy, z, -90.0),
        (-hx - ref, hy, z, 135.0),
        (-hx - ref, -hy, z, -135.0),
    ]
    return _rig("bus_6x32", vlp32c, mounts, 12.0, 2.55, 3.2, ref)


def car_1x64() -> Rig:
    """KITTI's recording car with its HDL-64E: the paper's detector was trained and
    evaluated on its scans (the calibration setting of the mock detector).

    A VW Passat B6 Variant (4.77 x 1.82 x 1.52 m, the maker's data) with the
    HDL-64E 1.73 m above the road (Geiger et al., "Vision meets robotics: the
    KITTI dataset", IJRR 2013, Fig. 3), here above the body's centre.
    """
    return _rig("car_1x64", hdl64e, [(1.4, 0.0, 1.73, 0.0)], 4.77, 1.82, 1.52, -1.4)


RIGS = {
    "car_1x32": car_1x32,
    "van_4x32": van_4x32,
    "bus_6x32": bus_6x32,
    "car_1x64": car_1x64,
}


def rig_preset(name: str) -> Rig:
    """A rig by preset name."""
    try:
        return RIGS[name]()
    except KeyError:
        raise InputError(f"rig: unknown preset {name!r}; valid: {', '.join(RIGS)}") from None

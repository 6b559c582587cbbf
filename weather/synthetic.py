"""Analytic range images for tests, benchmarks and figures (no raycaster).

A sensor at height ``sensor_height_m`` above a flat ground, oriented boxes
(cars, walls) and sky: each ray's first intersection is solved in closed
form; it returns when the calibration's threshold is reached, with the
calibration's intensity (by default reflectivity x cos(incidence) for the
boxes; the ground scatters back like the simulator's, ``cos^0``: see
:mod:`sim.scene`). The default layout is an HDL-32E: 32 beams at
-30.67 + k * 4/3 deg (ROS ``velodyne_pointcloud/params/32db.yaml``) and
2170 columns (0.166 deg at 10 Hz), 69,440 rays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.lidar_data import RangeImage, SensorCalibration, Source
from weather.context import Vehicles
from weather.vegetation import Roadside

HDL32E_ELEVATION_DEG = -30.0 - 2.0 / 3.0 + np.arange(32) * 4.0 / 3.0
HDL32E_COLUMNS = 2170

EXACT = SensorCalibration(intensity_step=0.0)
"""The default sensor calibration with unrounded intensities (exact, for the tests)."""


def hdl32e_geometry(n_azimuth: int = HDL32E_COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """Beam elevations (32,) and ray azimuths (32, n_azimuth) in degrees."""
    azimuth = -180.0 + 360.0 / n_azimuth * np.arange(n_azimuth)
    return HDL32E_ELEVATION_DEG.copy(), np.broadcast_to(azimuth, (32, n_azimuth)).copy()


@dataclass(frozen=True)
class Box:
    """An oriented box in the sensor frame (x forward, y left, z up)."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]  # length (along yaw), width, height
    yaw_rad: float = 0.0
    reflectivity: float = 0.5
    source: Source = Source.VEHICLE
    object_id: int = 0


def _box_hits(directions: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """Range of the first hit (inf if none) and |cos(incidence)| for rays from the origin."""
    c, s = np.cos(box.yaw_rad), np.sin(box.yaw_rad)
    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    origin = axes @ -np.asarray(box.center_m, dtype=float)
    d = directions @ axes.T
    half = np.asarray(box.size_m, dtype=float) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - origin) / d
        t2 = (half - origin) / d
    near = np.minimum(t1, t2)
    t_in = np.nanmax(near, axis=-1)
    t_out = np.nanmin(np.maximum(t1, t2), axis=-1)
    hit = (t_out >= t_in) & (t_in > 0)
    face = np.nanargmax(near, axis=-1)
    cos = np.abs(np.take_along_axis(d, face[..., None], axis=-1)[..., 0])
    return np.where(hit, t_in, np.inf), cos


def scene_image(
    elevation_deg: np.ndarray,
    azimuth_deg: np.ndarray,
    *,
    sensor_height_m: float = 1.8,
    ground_reflectivity: float = 0.3,
    boxes: tuple[Box, ...] = (),
    calibration: SensorCalibration | None = None,
) -> RangeImage:
    """A range image of flat ground, boxes and sky.

    Every ray ends at its first surface within the rated range (its hard
    range); it returns when that surface's mean margin reaches 1 (a sharp
    threshold, no draws), with the calibration's intensity for its power.

    Parameters
    ----------
    elevation_deg : ndarray, shape (B,)
    azimuth_deg : ndarray, shape (B, A)
    sensor_height_m : float
        Height of the sensor above the ground (ground at z = -height); 0 or
        negative for no ground.
    ground_reflectivity : float
        The ground's signal at any incidence (the simulator's rough-ground law).
    boxes : tuple of Box
    calibration : SensorCalibration, optional
        Default: :data:`EXACT` (an HDL-32E reporting calibrated reflectivity).
    """
    cal = EXACT if calibration is None else calibration
    el = np.radians(np.asarray(elevation_deg, dtype=float))[:, None]
    az = np.radians(np.asarray(azimuth_deg, dtype=float))
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) + 0 * az], -1)
    down = -d[..., 2]
    rng_m = np.full(az.shape, np.inf)
    signal = np.zeros(az.shape)
    source = np.zeros(az.shape, dtype=np.uint8)
    object_id = np.full(az.shape, -1, dtype=np.int32)
    if sensor_height_m > 0:
        ground = down > 0
        rng_m[ground] = sensor_height_m / down[ground]
        signal[ground] = ground_reflectivity
        source[ground] = Source.GROUND
    for box in boxes:
        t, cos = _box_hits(d, box)
        nearer = t < rng_m
        rng_m[nearer] = t[nearer]
        signal[nearer] = box.reflectivity * cos[nearer]
        source[nearer] = box.source
        object_id[nearer] = box.object_id
    hard = np.where(rng_m <= cal.max_range_m, rng_m, np.inf)
    power = np.where(np.isfinite(hard), signal / (hard * hard), 0.0).astype(np.float32)
    margin = cal.margin(power)
    seen = margin >= 1.0
    return RangeImage(
        np.where(seen, hard, np.inf),
        np.where(seen, cal.intensity(power, np.where(seen, hard, 1.0)), 0.0),
        np.where(seen, source, Source.NONE),
        np.where(seen, object_id, -1),
        elevation_deg,
        azimuth_deg,
        margin=np.where(seen, margin, 0.0),
        hard_range_m=hard,
        calibration=cal,
    )


def wall_image(
    wall_range_m: float,
    *,
    reflectivity: float = 0.5,
    sensor_height_m: float = 1.8,
    n_azimuth: int = HDL32E_COLUMNS,
    wall_height_m: float = 4.0,
) -> RangeImage:
    """HDL-32E layout: ground, a wall across the road ahead at ``wall_range_m``, sky."""
    el, az = hdl32e_geometry(n_azimuth)
    wall = Box(
        (wall_range_m + 0.5, 0.0, wall_height_m / 2 - sensor_height_m),
        (1.0, 400.0, wall_height_m),
        reflectivity=reflectivity,
        source=Source.STRUCTURE,
        object_id=1,
    )
    return scene_image(el, az, sensor_height_m=sensor_height_m, boxes=(wall,))


@dataclass(frozen=True)
class HighwayScene:
    """A demonstration highway sweep with what the weather context needs."""

    image: RangeImage
    road: Roadside
    vehicles: Vehicles
    world_to_sensor: np.ndarray


# (x, y, speed) of the other cars: world frame, heading +x, y to the left.
_CARS = (
    (12.0, 3.5, 25.0),
    (28.0, 0.0, 27.0),
    (-16.0, -3.5, 22.0),
    (45.0, -3.5, 24.0),
    (62.0, 3.5, 26.0),
    (-35.0, 0.0, 25.0),
    (80.0, 0.0, 25.0),
)


def highway_scene(n_azimuth: int = HDL32E_COLUMNS, sensor_height_m: float = 1.8) -> HighwayScene:
    """Three lanes (3.5 m) along world +x, seven cars, the ego sensor at the origin.

    The world frame has the ground at z = 0 and the sensor at (0, 0,
    ``sensor_height_m``) looking along +x; road edges at y = +-5.25 m.
    """
    size = (4.5, 1.8, 1.5)
    boxes = tuple(
        Box((x, y, size[2] / 2 - sensor_height_m), size, reflectivity=0.5, object_id=k + 1)
        for k, (x, y, _) in enumerate(_CARS)
    )
    el, az = hdl32e_geometry(n_azimuth)
    image = scene_image(el, az, sensor_height_m=sensor_height_m, boxes=boxes)
    vehicles = Vehicles(
        center_m=[(x, y, size[2] / 2) for x, y, _ in _CARS],
        size_m=[size] * len(_CARS),
        yaw_rad=np.zeros(len(_CARS)),
        speed_mps=[v for _, _, v in _CARS],
    )
    world_to_sensor = np.eye(4)
    world_to_sensor[2, 3] = -sensor_height_m
    road = Roadside(left_edge_y_m=5.25, right_edge_y_m=-5.25, x_start_m=-120.0, x_end_m=120.0)
    return HighwayScene(image, road, vehicles, world_to_sensor)

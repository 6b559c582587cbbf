"""Seeing a scene through a sensor: raycast, intensity, detection limit, range noise.

For every ray the raycaster gives the first surface hit. A hit becomes a
return when it lies within the sensor's range limits and is bright enough:
the received power of a diffuse target is proportional to
``reflectivity * cos(incidence) / R**2`` and must reach that of a target of
reflectivity ``min_reflectivity`` at normal incidence at the rated maximum
range (LISA's detection model, Kilic et al. 2021, with the reference
reflectivity as a documented assumption). So dark cars and grazing road
surface fade out before the rated range, as on real sensors. The reported
intensity is ``reflectivity * cos(incidence)`` times the sensor's optional
range falloff, in [0, 1]; the range gets Gaussian noise of the sensor's
accuracy.
"""

from __future__ import annotations

import numpy as np

from sim.lidar import Rig, SensorModel
from sim.raycast import cast_sweep
from sim.scan import PointCloud, RangeImage
from sim.scene import Scene, isolate
from sim.shade import shade, shade_numpy

MIN_REFLECTIVITY = 0.1
"""Reflectivity just detectable at normal incidence at the rated maximum range."""


def detected_returns(
    scene: Scene, sensor: SensorModel, sensor_to_world: np.ndarray, backend: str = "auto"
):
    """The noiseless returns of one sweep (the deterministic part of :func:`render_sweep`).

    Returns
    -------
    ray : ndarray of int, shape (k,)
        Flat index of each returning ray in the (B, A) grid.
    range_m, signal : ndarray, shape (k,)
        True range and reflectivity x cos(incidence).
    tag : ndarray of int32, shape (k,)
    """
    prims = scene.primitives.transformed(np.linalg.inv(sensor_to_world))
    range_m, tag = cast_sweep(prims, sensor, backend=backend)
    shader = shade_numpy if backend == "numpy" else shade
    return shader(
        scene,
        prims,
        range_m,
        tag,
        sensor.ray_directions(),
        sensor_to_world,
        sensor.min_range_m,
        sensor.max_range_m,
        MIN_REFLECTIVITY,
    )


def render_sweep(
    scene: Scene,
    sensor: SensorModel,
    sensor_to_world: np.ndarray,
    rng: np.random.Generator,
    sensor_to_vehicle: np.ndarray | None = None,
    sensor_id: int = 0,
    time_s: float = 0.0,
    backend: str = "auto",
) -> RangeImage:
    """One sweep of ``sensor`` at ``sensor_to_world`` (a level 4x4 pose).

    Parameters
    ----------
    scene : Scene
    sensor : SensorModel
    sensor_to_world : ndarray, shape (4, 4)
    rng : numpy.random.Generator
        Draws the range noise.
    sensor_to_vehicle : ndarray, shape (4, 4), optional
        Stored in the range image so that points land in the vehicle frame
        (default: the identity, points in the sensor frame).
    sensor_id : int
    time_s : float
    backend : str
        Raycasting backend (see :func:`sim.raycast.cast_sweep`).
    """
    idx, r, signal, t = detected_returns(scene, sensor, sensor_to_world, backend)
    if sensor.intensity_falloff:
        signal = signal * np.minimum(1.0, r**-sensor.intensity_falloff)
    if sensor.range_noise_m:
        r = np.maximum(r + rng.normal(0.0, sensor.range_noise_m, r.shape), 1e-3)

    n = sensor.n_rays
    out_range = np.full(n, np.inf, np.float32)
    out_range[idx] = r
    intensity = np.zeros(n, np.float32)
    intensity[idx] = np.clip(signal, 0.0, 1.0)
    source = np.zeros(n, np.uint8)
    source[idx] = scene.tag_source[t]
    object_id = np.full(n, -1, np.int32)
    object_id[idx] = scene.tag_object_id[t]
    shape = (sensor.n_beams, sensor.n_azimuth)
    return RangeImage(
        out_range.reshape(shape),
        intensity.reshape(shape),
        source.reshape(shape),
        object_id.reshape(shape),
        sensor.elevation_deg,
        sensor.ray_azimuth_deg(),
        np.eye(4) if sensor_to_vehicle is None else sensor_to_vehicle,
        time_s,
        sensor_id,
    )


def render_rig(
    scene: Scene,
    rig: Rig,
    vehicle_to_world: np.ndarray,
    rngs: list[np.random.Generator],
    time_s: float = 0.0,
    backend: str = "auto",
) -> list[RangeImage]:
    """One sweep of every sensor of ``rig``; points of each land in the vehicle frame."""
    if len(rngs) != len(rig.sensors):
        raise ValueError("render_rig: one random generator per sensor is needed")
    return [
        render_sweep(scene, sensor, vehicle_to_world @ pose, rng, pose, i, time_s, backend)
        for i, (sensor, pose, rng) in enumerate(zip(rig.sensors, rig.poses, rngs, strict=True))
    ]


def merged_cloud(images: list[RangeImage]) -> PointCloud:
    """The returns of several sweeps as one cloud in the vehicle frame."""
    return PointCloud.merge([image.to_points() for image in images])


def visible_fraction(
    scene: Scene,
    rig: Rig,
    vehicle_to_world: np.ndarray,
    object_ids,
    returns: dict[int, int],
    backend: str = "auto",
) -> np.ndarray:
    """Per object, its returns over the returns it would give with nothing in the way.

    Parameters
    ----------
    scene : Scene
    rig : Rig
    vehicle_to_world : ndarray, shape (4, 4)
    object_ids : sequence of int
    returns : dict of object id -> int
        Returns each object actually gave (all sensors).

    Returns
    -------
    ndarray, shape (n,)
        In [0, 1]; 0 for objects that no ray reaches even unoccluded.
    """
    out = np.zeros(len(object_ids))
    for i, oid in enumerate(object_ids):
        alone = isolate(scene, oid)
        free = sum(
            len(detected_returns(alone, s, vehicle_to_world @ p, backend)[0])
            for s, p in zip(rig.sensors, rig.poses, strict=True)
        )
        out[i] = min(1.0, returns.get(oid, 0) / free) if free else 0.0
    return out

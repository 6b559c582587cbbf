"""Seeing a scene through a sensor: raycast, detection, intensity, range noise.

For every ray the raycaster gives the first surface hit within the sensor's
rated range, the carrying vehicle's own body included; that is the ray's
hard range, where its open part ends for the weather (a ray that the body
blocks has none). A hit other than the
body, within the range limits, returns the mean power ``signal / R**2``
(:mod:`sim.shade`; ``signal`` is reflectivity times the backscatter law).
The sensor's calibration (:class:`sim.lidar_data.SensorCalibration`, one per
sensor) decides the rest, with draws from the sensor's own stream: each
pulse's power fluctuates log-normally about the mean, and the ray returns
when the realised power reaches the detection threshold, so dark, far and
grazing surfaces thin out gradually; the intensity follows the sensor's
response to the mean power, with its measurement noise; the range gets
Gaussian noise of the sensor's accuracy.

The passes over the rays (shading, detection, the range image's arrays, the
merged cloud) are compiled (:mod:`sim.compiled`); each has a numpy twin that
gives the same arrays bit for bit and runs without numba or with the
``numpy`` backend. The random numbers and the transcendental functions come
from numpy either way.
"""

from __future__ import annotations

import numpy as np

from adathresh.types import InputError
from sim import compiled
from sim.lidar import Rig, SensorModel
from sim.lidar_data import PointCloud, RangeImage, Source
from sim.raycast import cast_sweep
from sim.raycast.primitives import NO_HIT
from sim.scene import Scene, isolate
from sim.shade import Hits, shade, shade_numpy


def sweep_hits(
    scene: Scene, sensor: SensorModel, sensor_to_world: np.ndarray, backend: str = "auto"
) -> Hits:
    """Raycast and shade one sweep (no randomness)."""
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
        The sensor's stream: one normal per hit (its pulse's power), then one
        per return for the range noise and, if the sensor has any, one for the
        intensity noise.
    sensor_to_vehicle : ndarray, shape (4, 4), optional
        Stored in the range image so that points land in the vehicle frame
        (default: the identity, points in the sensor frame).
    sensor_id : int
    time_s : float
    backend : str
        Raycasting backend (see :func:`sim.raycast.cast_sweep`).
    """
    cal = sensor.calibration
    fast = backend != "numpy" and compiled.enabled()
    hits = sweep_hits(scene, sensor, sensor_to_world, backend)
    detect = _detected if fast else _detected_numpy
    idx, r, power, margin, t = detect(hits, cal, rng.standard_normal(len(hits.ray), np.float32))
    if cal.range_noise_m:
        r = r + rng.standard_normal(len(r), np.float32) * np.float32(cal.range_noise_m)
    noise = rng.standard_normal(len(r), np.float32) if cal.intensity_sigma else None
    intensity = cal.intensity(power, r, noise)
    # The sensor reports only measured ranges within its limits.
    inside = (r >= cal.min_range_m) & (r <= cal.max_range_m)
    fill = _image_arrays if fast else _image_arrays_numpy
    arrays = fill(
        (sensor.n_beams, sensor.n_azimuth),
        idx,
        inside,
        r,
        intensity,
        margin,
        t,
        scene.tag_source,
        scene.tag_object_id,
    )
    for array in (*arrays, hits.hard_range_m):
        array.setflags(write=False)  # the range image takes them as they are, without a copy
    range_m, intensity, source, object_id, margin = arrays
    return RangeImage(
        range_m,
        intensity,
        source,
        object_id,
        sensor.elevation_deg,
        sensor.ray_azimuth_deg(),
        np.eye(4) if sensor_to_vehicle is None else sensor_to_vehicle,
        time_s,
        sensor_id,
        margin,
        hits.hard_range_m,
        cal,
    )


def _detected_numpy(hits: Hits, cal, normal: np.ndarray):
    """The hits whose pulse is detected, with their float32 range, mean power and margin.

    Parameters
    ----------
    hits : Hits
    cal : SensorCalibration
    normal : ndarray of float32, shape (k,)
        One standard normal per hit (its pulse's power fluctuation).

    Returns
    -------
    ray : ndarray of int64, shape (m,)
    range_m, power, margin : ndarray of float32, shape (m,)
        Range, mean power ``signal / R**2`` and realised margin (>= 1).
    tag : ndarray of int32, shape (m,)
    """
    r = hits.range_m.astype(np.float32)
    power = (hits.signal / (hits.range_m * hits.range_m)).astype(np.float32)
    margin = cal.realised_margin(cal.margin(power), normal)
    detected = np.flatnonzero(margin >= 1.0)
    return hits.ray[detected], r[detected], power[detected], margin[detected], hits.tag[detected]


def _detected_kernel(ray, range_m, signal, tag, gain, threshold, out_ray, out_range, out_power,
                     out_margin, out_tag):  # fmt: skip
    """:func:`_detected_numpy`'s float32 operations hit by hit; returns how many are detected."""
    m = 0
    for j in range(ray.shape[0]):
        r = range_m[j]
        power = np.float32(signal[j] / (r * r))
        margin = np.float32(np.float32(power / threshold) * gain[j])
        if margin >= 1.0:
            out_ray[m], out_range[m], out_power[m] = ray[j], np.float32(r), power
            out_margin[m], out_tag[m] = margin, tag[j]
            m += 1
    return m


_detected_kernel = compiled.jit(_detected_kernel)


def _detected(hits: Hits, cal, normal: np.ndarray):
    """:func:`_detected_numpy` in one compiled pass after numpy's exp (the same floats)."""
    gain = np.exp(np.float32(cal.detection_sigma) * normal)  # as cal.realised_margin
    k = len(hits.ray)
    out = (np.empty(k, np.int64), *(np.empty(k, np.float32) for _ in range(3)),
           np.empty(k, np.int32))  # fmt: skip
    m = _detected_kernel(hits.ray, hits.range_m, hits.signal, hits.tag, gain,
                         np.float32(cal.threshold_power_m2), *out)  # fmt: skip
    return tuple(a[:m] for a in out)


# dtype and no-return value of each return array of a range image
_IMAGE_ARRAYS = ((np.float32, np.inf), (np.float32, 0.0), (np.uint8, 0), (np.int32, -1),
                 (np.float32, 0.0))  # fmt: skip


def _image_arrays_numpy(
    shape, ray, inside, range_m, intensity, margin, tag, tag_source, tag_object_id
):
    """The return arrays of a sweep: range, intensity, source, object id, margin.

    Parameters
    ----------
    shape : tuple of int
        (B, A), the sweep's rays.
    ray : ndarray of int64, shape (m,)
        Flat index of each detected return, ascending.
    inside : ndarray of bool, shape (m,)
        Whether its measured range lies within the sensor's limits (only those are reported).
    range_m, intensity, margin : ndarray of float32, shape (m,)
    tag : ndarray of int32, shape (m,)
        Scene tag of the surface it comes from.
    tag_source, tag_object_id : ndarray, shape (n_tags,)
        The scene's source code (uint8) and object id (int32) per tag.

    Returns
    -------
    tuple of 5 ndarray, shape (B, A)
        float32 range (inf where no return), float32 intensity, uint8 source,
        int32 object id (-1), float32 margin (0).
    """
    keep = np.flatnonzero(inside)
    ray, t = ray[keep], tag[keep]
    values = (range_m[keep], intensity[keep], tag_source[t], tag_object_id[t], margin[keep])
    out = []
    for (dtype, fill), value in zip(_IMAGE_ARRAYS, values, strict=True):
        array = np.full(shape, fill, dtype)
        array.reshape(-1)[ray] = value
        out.append(array)
    return tuple(out)


def _image_arrays_kernel(
    ray, inside, range_m, intensity, margin, tag, tag_source, tag_object_id,
    out_range, out_intensity, out_source, out_object_id, out_margin,
):  # fmt: skip
    """Write the reported returns into the flat (B*A,) arrays (filled with no-return values)."""
    for j in range(ray.shape[0]):
        if inside[j]:
            k = ray[j]
            out_range[k] = range_m[j]
            out_intensity[k] = intensity[j]
            out_source[k] = tag_source[tag[j]]
            out_object_id[k] = tag_object_id[tag[j]]
            out_margin[k] = margin[j]


_image_arrays_kernel = compiled.jit(_image_arrays_kernel)


def _image_arrays(shape, ray, inside, range_m, intensity, margin, tag, tag_source, tag_object_id):
    """:func:`_image_arrays_numpy` with one compiled scatter (the same arrays, bit for bit)."""
    out = tuple(np.full(shape, fill, dtype) for dtype, fill in _IMAGE_ARRAYS)
    _image_arrays_kernel(ray, inside, range_m, intensity, margin, tag, tag_source, tag_object_id,
                         *(array.reshape(-1) for array in out))  # fmt: skip
    return out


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
        raise InputError(
            f"render_rig: {len(rngs)} random generators for {len(rig.sensors)} sensors "
            "(one per sensor is needed)"
        )
    return [
        render_sweep(scene, sensor, vehicle_to_world @ pose, rng, pose, i, time_s, backend)
        for i, (sensor, pose, rng) in enumerate(zip(rig.sensors, rig.poses, rngs, strict=True))
    ]


def merged_cloud(images: list[RangeImage]) -> PointCloud:
    """The returns of several sweeps as one cloud in the vehicle frame.

    The points of :meth:`RangeImage.to_points` of each sweep, in sweep
    order, written by one compiled pass per sweep into the merged arrays
    (the same values bit for bit); the numpy path merges the sweeps' clouds.
    """
    if not (compiled.enabled() and images):
        return PointCloud.merge([image.to_points() for image in images])
    counts = [np.count_nonzero(image.source) for image in images]  # a return has a source
    n = sum(counts)
    xyz, intensity = np.empty((n, 3), np.float32), np.empty(n, np.float32)
    ring, sensor_id, source = (np.empty(n, np.uint8) for _ in range(3))
    object_id = np.empty(n, np.int32)
    start = 0
    for image, count in zip(images, counts, strict=True):
        end = start + count
        _points_kernel(
            image.range_m.reshape(-1),
            image.intensity.reshape(-1),
            image.source.reshape(-1),
            image.object_id.reshape(-1),
            image._vehicle_directions(),
            image.sensor_to_vehicle[:3, 3].copy(),
            image.shape[1],
            xyz[start:end],
            intensity[start:end],
            ring[start:end],
            source[start:end],
            object_id[start:end],
        )
        sensor_id[start:end] = image.sensor_id
        start = end
    arrays = (xyz, intensity, ring, sensor_id, source, object_id)
    for array in arrays:
        array.setflags(write=False)  # the cloud takes them as they are, without a copy
    return PointCloud(*arrays)


def _points_kernel(range_m, intensity, source, object_id, directions, origin, n_azimuth,
                   out_xyz, out_intensity, out_ring, out_source, out_object_id):  # fmt: skip
    """Write the returns of one sweep (flat (B*A,) arrays) as points, in ray order."""
    j = 0
    for k in range(range_m.shape[0]):
        if source[k] != 0:
            r = np.float64(range_m[k])
            for axis in range(3):
                out_xyz[j, axis] = directions[k, axis] * r + origin[axis]
            out_intensity[j] = intensity[k]
            out_ring[j] = k // n_azimuth
            out_source[j] = source[k]
            out_object_id[j] = object_id[k]
            j += 1


_points_kernel = compiled.jit(_points_kernel)


def _within_range(range_m: np.ndarray, sensor: SensorModel) -> np.ndarray:
    """Rays whose first hit lies within the sensor's range limits (a miss has range inf)."""
    return (range_m >= sensor.min_range_m) & (range_m <= sensor.max_range_m)


def _first_hit_objects(scene: Scene, prims, sensor: SensorModel, backend: str) -> np.ndarray:
    """Object id of each ray's first hit that can return (see :class:`Hits`), -1 for the rest.

    ``prims`` are the scene's primitives (or some of them) in the sensor's
    frame; no shading, only the hits and the range limits.
    """
    range_m, tag = cast_sweep(prims, sensor, backend=backend)
    hit = (tag != NO_HIT) & _within_range(range_m, sensor)
    hit[hit] = scene.tag_source[tag[hit]] != int(Source.NONE)
    return np.where(hit, scene.tag_object_id[tag], -1)


def _rays_within_range(prims, sensor: SensorModel, backend: str) -> int:
    """Rays that hit ``prims`` (one object's, in the sensor's frame) within the range limits."""
    range_m, _ = cast_sweep(prims, sensor, backend=backend)
    return int(np.count_nonzero(_within_range(range_m, sensor)))


def visible_fraction(
    scene: Scene,
    rig: Rig,
    vehicle_to_world: np.ndarray,
    object_ids,
    backend: str = "auto",
) -> np.ndarray:
    """Per object, the rays that reach it over the rays that would with nothing in the way.

    Geometry only (detection plays no part): a ray reaches an object when the
    object is its first hit within the sensor's range limits. An object no
    ray reaches gets 0 without the second cast.

    Parameters
    ----------
    scene : Scene
    rig : Rig
    vehicle_to_world : ndarray, shape (4, 4)
    object_ids : sequence of int

    Returns
    -------
    ndarray, shape (n,)
        In [0, 1]; 0 for objects that no ray reaches.
    """
    in_sensor_frame = [
        scene.primitives.transformed(np.linalg.inv(vehicle_to_world @ pose)) for pose in rig.poses
    ]
    first = np.concatenate(
        [
            _first_hit_objects(scene, prims, sensor, backend)
            for sensor, prims in zip(rig.sensors, in_sensor_frame, strict=True)
        ]
    )
    ids, counts = np.unique(first[first >= 0], return_counts=True)
    reached = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    out = np.zeros(len(object_ids))
    for i, oid in enumerate(object_ids):
        if not reached.get(int(oid)):
            continue
        free = sum(
            _rays_within_range(isolate(prims, scene.tag_object_id, oid), sensor, backend)
            for sensor, prims in zip(rig.sensors, in_sensor_frame, strict=True)
        )
        out[i] = min(1.0, reached[int(oid)] / free)
    return out

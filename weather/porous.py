"""Porous volumes (bushes, hedges, spray plumes) and where rays first hit them.

A porous volume is a turbid medium: an ellipsoid or an oriented box filled
with scatterers of extinction coefficient ``k`` (1/m). Along a ray the
scatterers a ray meets form a Poisson process of rate ``k`` inside the
volume, so a ray crossing a path of length ``s`` returns from the volume with
probability ``1 - exp(-k s)`` (Beer-Lambert gap probability) at a first-hit
depth distributed as the exponential truncated to the path. Drawing
``t = t_in + Exp(1) / k`` per (ray, volume) pair and keeping it when it lies
before the exit does exactly that; the first hit over several volumes is the
nearest of these draws, since disjoint segments of a Poisson process are
independent (overlapping volumes add their rates, which the minimum also
reproduces).

Only (ray, volume) pairs that can meet the volume's sensor-frame bounding
box are tested: its vertical extent selects beams, its horizontal bounding
circle an interval of columns (computed from the beam's uniform azimuth
grid), so the cost follows the rays that can hit something rather than
rays x volumes.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from sim.scan import InputError, RangeImage, frozen_array
from weather import draws


@dataclass(frozen=True)
class Volumes:
    """Ellipsoids and oriented boxes in the world frame.

    Attributes
    ----------
    center_m : ndarray, shape (n, 3)
        Centres, metres.
    half_size_m : ndarray, shape (n, 3)
        Semi-axes (ellipsoid) or half extents (box) along the volume's own
        x (heading), y and z axes, metres, all > 0.
    yaw_rad : ndarray, shape (n,)
        Heading of the volume's x axis about world +z.
    is_box : ndarray, shape (n,), bool
        True for a box, False for an ellipsoid.
    """

    center_m: np.ndarray
    half_size_m: np.ndarray
    yaw_rad: np.ndarray
    is_box: np.ndarray

    def __post_init__(self):
        center = frozen_array(self.center_m, "volumes.center_m", np.float64, (None, 3))
        n = len(center)
        half = frozen_array(self.half_size_m, "volumes.half_size_m", np.float64, (n, 3))
        if (half <= 0).any():
            raise InputError("volumes.half_size_m: every half size must be > 0")
        object.__setattr__(self, "center_m", center)
        object.__setattr__(self, "half_size_m", half)
        object.__setattr__(
            self, "yaw_rad", frozen_array(self.yaw_rad, "volumes.yaw_rad", np.float64, (n,))
        )
        object.__setattr__(
            self, "is_box", frozen_array(self.is_box, "volumes.is_box", np.bool_, (n,))
        )

    def __len__(self) -> int:
        return len(self.center_m)


@dataclass(frozen=True)
class FirstHits:
    """Rays that hit a porous volume before their own return.

    Attributes
    ----------
    ray : ndarray, shape (k,), intp
        Flat ray index into the (B, A) image.
    depth_m : ndarray, shape (k,), float32
        Range of the hit along the ray.
    volume : ndarray, shape (k,), intp
        Index of the volume hit.
    """

    ray: np.ndarray
    depth_m: np.ndarray
    volume: np.ndarray


@dataclass(frozen=True)
class _AzimuthGrid:
    """Each beam's azimuths as ``start + j * step`` (mod 360), j = column."""

    start_deg: np.ndarray  # (B,)
    step_deg: np.ndarray  # (B,)

    @classmethod
    def of(cls, azimuth_deg: np.ndarray) -> _AzimuthGrid | None:
        """The grid, or None when some beam's azimuths are not uniformly spaced."""
        cached = _GRID_CACHE.get("grid")
        if cached is not None and cached[0]() is azimuth_deg:
            return cached[1]
        grid = cls._fit(azimuth_deg)
        _GRID_CACHE["grid"] = (weakref.ref(azimuth_deg), grid)
        return grid

    @classmethod
    def _fit(cls, azimuth_deg: np.ndarray) -> _AzimuthGrid | None:
        n_az = azimuth_deg.shape[1]
        if n_az < 2:
            return None
        start = azimuth_deg[:, 0]
        step = (azimuth_deg[:, 1] - start) % 360.0
        if not np.allclose(step * n_az, 360.0, rtol=0, atol=1e-6 * n_az):
            return None
        deviation = np.diff(azimuth_deg, axis=1) - step[:, None]
        odd = np.flatnonzero(np.abs(deviation) > 1e-6)
        # Only the wrap from +180 to -180 (one per beam) may deviate, by -360.
        if np.abs(deviation.ravel()[odd] + 360.0).max(initial=0.0) > 1e-6:
            return None
        return cls(start, step)


# The last grid checked, keyed by its (read-only) azimuth array: vegetation
# and spray look at the same sweep.
_GRID_CACHE: dict = {}


def _local_frames(volumes: Volumes, world_to_sensor: np.ndarray):
    """Centres (n, 3) and local axes (n, 3, 3; rows = axes) in the sensor frame."""
    rot, shift = world_to_sensor[:3, :3], world_to_sensor[:3, 3]
    c, s = np.cos(volumes.yaw_rad), np.sin(volumes.yaw_rad)
    axes_world = np.zeros((len(volumes), 3, 3))
    axes_world[:, 0, 0], axes_world[:, 0, 1] = c, s
    axes_world[:, 1, 0], axes_world[:, 1, 1] = -s, c
    axes_world[:, 2, 2] = 1.0
    return volumes.center_m @ rot.T + shift, axes_world @ rot.T


def _aabb_half(axes: np.ndarray, half: np.ndarray, is_box: np.ndarray) -> np.ndarray:
    """Half extents (n, 3) of each volume's axis-aligned box in the sensor frame."""
    spread = axes * half[:, :, None]  # row j: local axis j scaled by its half size
    return np.where(is_box[:, None], np.abs(spread).sum(axis=1), np.sqrt((spread**2).sum(axis=1)))


def _candidate_pairs(
    image: RangeImage, center: np.ndarray, extent: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(flat ray, volume) pairs whose ray can meet the volume's bounding box.

    Each volume's sensor-frame bounding box gives an elevation interval
    (its vertical extent over its horizontal distances) and an azimuth
    interval (the horizontal bounding circle); a beam inside the elevation
    interval contributes the columns inside the azimuth interval.
    """
    n_beams, n_az = image.shape
    dist = np.hypot(center[:, 0], center[:, 1])
    radius = np.hypot(extent[:, 0], extent[:, 1])
    around = radius >= dist  # the sensor is inside the bounding cylinder
    near_xy = np.where(around, 1e-6, dist - radius)
    far_xy = dist + radius
    z_lo, z_hi = center[:, 2] - extent[:, 2], center[:, 2] + extent[:, 2]
    el_lo = np.degrees(np.arctan2(z_lo, np.where(z_lo >= 0, far_xy, near_xy)))
    el_hi = np.degrees(np.arctan2(z_hi, np.where(z_hi >= 0, near_xy, far_xy)))
    width = np.where(
        around, 180.0, np.degrees(np.arcsin(np.minimum(radius / np.maximum(dist, 1e-9), 1.0)))
    )
    az_c = np.degrees(np.arctan2(center[:, 1], center[:, 0]))

    el = image.elevation_deg[:, None]
    beam, vol = np.nonzero((el >= el_lo - 1e-9) & (el <= el_hi + 1e-9))
    grid = _AzimuthGrid.of(image.azimuth_deg)
    if grid is None:
        # Irregular azimuths: test every column of the candidate beams.
        first = np.zeros(len(beam), dtype=np.intp)
        count = np.full(len(beam), n_az, dtype=np.intp)
    else:
        step = grid.step_deg[beam]
        offset = (az_c[vol] - width[vol] - grid.start_deg[beam]) % 360.0
        first = np.ceil(offset / step - 1e-9).astype(np.intp)
        last = np.floor((offset + 2.0 * width[vol]) / step + 1e-9).astype(np.intp)
        count = np.clip(last - first + 1, 0, n_az)
    total = int(count.sum())
    k = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    column = np.repeat(first, count) + k  # < 2 n_az: wrap once
    column -= n_az * (column >= n_az)
    return np.repeat(beam, count) * n_az + column, np.repeat(vol, count)


def _box_entry_exit(origin, direction, half):
    """Slab intersection of rays with boxes centred at 0 in their frame.

    Parameters
    ----------
    origin, direction, half : tuple of 3 ndarray, shape (k,)
        Per-axis components of the ray origin, direction and half sizes.

    Returns
    -------
    t_in, t_out : ndarray, shape (k,)
        ``t_out <= t_in`` where the ray misses.
    """
    t_in = t_out = None
    for o, d, h in zip(origin, direction, half, strict=True):
        inv = 1.0 / np.where(d == 0, np.float32(1e-30), d)
        t1, t2 = (-h - o) * inv, (h - o) * inv
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t_in = lo if t_in is None else np.maximum(t_in, lo)
        t_out = hi if t_out is None else np.minimum(t_out, hi)
    return t_in, t_out


def _ellipsoid_entry_exit(origin, direction, half):
    """Intersection with ellipsoids (semi-axes ``half``); arguments as :func:`_box_entry_exit`."""
    o = [oi / h for oi, h in zip(origin, half, strict=True)]
    d = [di / h for di, h in zip(direction, half, strict=True)]
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - 1.0
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    miss = disc <= 0
    t_in = np.where(miss, np.float32(np.inf), (-b - root) / a)
    t_out = np.where(miss, np.float32(-np.inf), (-b + root) / a)
    return t_in, t_out


def _crossings(image, index, center, axes, extent, half_size, solve):
    """Entry and exit of candidate rays through the volumes ``index`` of one shape.

    Returns
    -------
    ray, vol, t_in, t_out : ndarray, shape (k,)
        Flat ray index, volume index and ray parameters (metres).
    """
    ray, vol = _candidate_pairs(image, center[index], extent[index])
    vol = index[vol]
    n_az = image.shape[1]
    el = np.radians(image.elevation_deg).astype(np.float32)
    beam = ray // n_az
    az = np.radians(image.azimuth_deg.ravel()[ray]).astype(np.float32)
    cos_el, sin_el = np.cos(el)[beam], np.sin(el)[beam]
    axes32 = axes.astype(np.float32)
    if np.abs(axes[:, 2] - (0.0, 0.0, 1.0)).max(initial=0.0) < 1e-9:
        # Volumes upright in the sensor frame: their frame is a turn about z.
        heading = np.arctan2(axes32[:, 0, 1], axes32[:, 0, 0])[vol]
        local = (cos_el * np.cos(az - heading), cos_el * np.sin(az - heading), sin_el)
    else:
        direction = (cos_el * np.cos(az), cos_el * np.sin(az), sin_el)
        local = tuple(sum(axes32[:, j, k][vol] * direction[k] for k in range(3)) for j in range(3))
    origin_all = np.einsum("vij,vj->vi", axes32, -center.astype(np.float32))
    origin = tuple(origin_all[:, j][vol] for j in range(3))
    half = tuple(half_size[:, j].astype(np.float32)[vol] for j in range(3))
    t_in, t_out = solve(origin, local, half)
    return ray, vol, t_in, t_out


def first_hits(
    image: RangeImage,
    volumes: Volumes,
    world_to_sensor: np.ndarray,
    extinction_per_m: np.ndarray,
    stop_m: np.ndarray,
    rng: np.random.Generator,
) -> FirstHits:
    """Where rays first return from porous volumes, if before ``stop_m``.

    Parameters
    ----------
    image : RangeImage
        Supplies the ray geometry (elevations, azimuths).
    volumes : Volumes
        World-frame volumes.
    world_to_sensor : ndarray, shape (4, 4)
    extinction_per_m : ndarray, shape (n,)
        Extinction coefficient ``k`` of each volume (1/m); 0 never hits.
    stop_m : ndarray, shape (B, A)
        Range where each ray ends (its own return, or the sensor's reach).
    rng : numpy.random.Generator

    Returns
    -------
    FirstHits
        At most one hit per ray, the nearest.
    """
    extinction = np.asarray(extinction_per_m, dtype=np.float64)
    reach = float(np.max(stop_m)) if stop_m.size else 0.0
    center, axes = _local_frames(volumes, world_to_sensor)
    extent = _aabb_half(axes, volumes.half_size_m, volumes.is_box)
    near = (extinction > 0) & (
        np.linalg.norm(center, axis=1) - np.linalg.norm(extent, axis=1) < reach
    )
    parts = [
        _crossings(image, index, center, axes, extent, volumes.half_size_m, solve)
        for box, solve in ((True, _box_entry_exit), (False, _ellipsoid_entry_exit))
        if len(index := np.flatnonzero(near & (volumes.is_box == box)))
    ]
    if not parts:
        return FirstHits(np.zeros(0, np.intp), np.zeros(0, np.float32), np.zeros(0, np.intp))
    ray, vol, t_in, t_out = (np.concatenate(column) for column in zip(*parts, strict=True))
    # One draw per candidate pair, before the pairs are filtered by the rays'
    # own returns: a (ray, volume) pair gets the same draw whatever came before.
    free_path = draws.exponential(rng, len(ray))
    t_in = np.maximum(t_in, np.float32(0.0))
    t_out = np.minimum(t_out, stop_m.ravel()[ray])
    crossing = np.flatnonzero(t_out > t_in)
    ray, vol, t_in, t_out = ray[crossing], vol[crossing], t_in[crossing], t_out[crossing]
    depth = t_in + free_path[crossing] / extinction[vol].astype(np.float32)
    hit = np.flatnonzero(depth < t_out)
    ray, vol, depth = ray[hit], vol[hit], depth[hit]
    # The nearest hit of each ray.
    nearest = np.full(stop_m.size, np.inf, dtype=np.float32)
    np.minimum.at(nearest, ray, depth)
    first = np.flatnonzero(depth == nearest[ray])
    ray, keep = np.unique(ray[first], return_index=True)
    return FirstHits(ray, depth[first][keep], vol[first][keep])

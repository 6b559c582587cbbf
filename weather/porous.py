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

The (ray, volume) pairs are tested by a numba kernel when numba is installed
(:func:`_nearest_hits_kernel`) and otherwise by its numpy twin
(:func:`_nearest_hits_numpy`); both get the same random draws and the same
float32 arithmetic, and the tests compare them.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim import compiled
from sim.lidar_data import InputError, RangeImage, frozen_array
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
    def fit(cls, azimuth_deg: np.ndarray) -> _AzimuthGrid | None:
        """The grid, or None when some beam's azimuths are not uniformly spaced."""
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


@dataclass(frozen=True)
class _RayGeometry:
    """A sensor's rays as the first-hit search needs them.

    Attributes
    ----------
    grid : _AzimuthGrid or None
        The beams' uniform azimuth grids (None: some beam's is not uniform).
    direction : ndarray, shape (3, B * A), float32
        Unit direction of every ray in the sensor frame (rows x, y, z).
    """

    grid: _AzimuthGrid | None
    direction: np.ndarray

    @classmethod
    def of(cls, image: RangeImage) -> _RayGeometry:
        """The geometry of ``image``'s rays, computed once per sensor (see ``_GEOMETRY_CACHE``)."""
        azimuth, elevation = image.azimuth_deg, image.elevation_deg
        cached = _GEOMETRY_CACHE.get(id(azimuth))
        if cached is not None and cached[0]() is azimuth and np.array_equal(cached[1], elevation):
            return cached[2]
        el = np.radians(elevation).astype(np.float32)[:, None]
        az = np.radians(azimuth).astype(np.float32)
        cos_el = np.cos(el)
        direction = np.stack(
            [cos_el * np.cos(az), cos_el * np.sin(az), np.broadcast_to(np.sin(el), az.shape)]
        ).reshape(3, -1)
        geometry = cls(_AzimuthGrid.fit(azimuth), direction)
        if len(_GEOMETRY_CACHE) >= _GEOMETRY_CACHE_SIZE:
            del _GEOMETRY_CACHE[next(iter(_GEOMETRY_CACHE))]
        _GEOMETRY_CACHE[id(azimuth)] = (weakref.ref(azimuth), elevation, geometry)
        return geometry


# Sweeps of one sensor share its (read-only) azimuth array, so the ray
# geometry is computed once per sensor of a rig, not per sweep and effect.
# Keyed by the array's id, checked against a weak reference to it.
_GEOMETRY_CACHE: dict = {}
_GEOMETRY_CACHE_SIZE = 16


class _Frames(NamedTuple):
    """The volumes in their own frames, as seen from the sensor (float32, one row per volume)."""

    axes: np.ndarray  # (n, 3, 3): rows are the volume's axes in the sensor frame
    origin: np.ndarray  # (n, 3): the sensor in the volume's frame
    half: np.ndarray  # (n, 3): half sizes
    is_box: np.ndarray  # (n,) bool
    rate: np.ndarray  # (n,): extinction coefficient (1/m)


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


def _bounding_angles(center: np.ndarray, extent: np.ndarray):
    """Each volume's elevation interval and azimuth interval (degrees) seen from the sensor.

    The elevation interval is the bounding box's vertical extent over its
    horizontal distances; the azimuth interval ``az_c +- width`` that of its
    horizontal bounding circle (``width`` 180 when the sensor is inside it).

    Returns
    -------
    el_lo, el_hi, az_c, width : ndarray, shape (n,)
    """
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
    return el_lo, el_hi, np.degrees(np.arctan2(center[:, 1], center[:, 0])), width


def _candidate_groups_numpy(elevation_deg: np.ndarray, grid, n_az: int, angles):
    """Runs of rays, per (beam, volume), that can meet the volume's bounding box.

    A beam inside a volume's elevation interval contributes the columns
    inside its azimuth interval (every column on an irregular grid).

    Parameters
    ----------
    elevation_deg : ndarray, shape (B,)
    grid : _AzimuthGrid or None
    n_az : int
    angles : tuple of 4 ndarray, shape (V,)
        :func:`_bounding_angles`.

    Returns
    -------
    beam, vol, first, count : ndarray, shape (g,), intp
        Group g holds the rays ``beam * A + (first + k) mod A``, k < count, and
        the volume ``vol``; beam-major order.
    """
    el_lo, el_hi, az_c, width = angles
    el = elevation_deg[:, None]
    beam, vol = np.nonzero((el >= el_lo - 1e-9) & (el <= el_hi + 1e-9))
    if grid is None:
        return beam, vol, np.zeros(len(beam), dtype=np.intp), np.full(len(beam), n_az)
    step = grid.step_deg[beam]
    offset = (az_c[vol] - width[vol] - grid.start_deg[beam]) % 360.0
    first = np.ceil(offset / step - 1e-9).astype(np.intp)
    last = np.floor((offset + 2.0 * width[vol]) / step + 1e-9).astype(np.intp)
    return beam, vol, first, np.minimum(np.maximum(last - first + 1, 0), n_az)


@compiled.jit
def _candidate_groups_kernel(elevation, start, step, n_az, angles, out):
    """:func:`_candidate_groups_numpy` on a uniform grid, as loops (its float64 operations).

    Writes the groups to the rows of ``out`` (4, B * V) and returns how many.
    """
    el_lo, el_hi, az_c, width = angles
    g = 0
    for b in range(elevation.size):
        for v in range(el_lo.size):
            if elevation[b] >= el_lo[v] - 1e-9 and elevation[b] <= el_hi[v] + 1e-9:
                offset = (az_c[v] - width[v] - start[b]) % 360.0
                first = int(np.ceil(offset / step[b] - 1e-9))
                last = int(np.floor((offset + 2.0 * width[v]) / step[b] + 1e-9))
                out[0, g], out[1, g], out[2, g] = b, v, first
                out[3, g] = min(max(last - first + 1, 0), n_az)
                g += 1
    return g


def _candidate_groups(image: RangeImage, grid, center: np.ndarray, extent: np.ndarray):
    """:func:`_candidate_groups_numpy` of the volumes ``center``, ``extent``.

    Compiled where numba is installed and the azimuth grid is uniform.
    """
    angles = _bounding_angles(center, extent)
    if grid is None or not compiled.enabled():
        return _candidate_groups_numpy(image.elevation_deg, grid, image.shape[1], angles)
    out = np.empty((4, image.shape[0] * len(center)), dtype=np.intp)
    g = _candidate_groups_kernel(
        image.elevation_deg, grid.start_deg, grid.step_deg, image.shape[1], angles, out
    )
    return tuple(out[:, :g])


def _expand(beam, vol, first, count, n_az: int) -> tuple[np.ndarray, np.ndarray]:
    """The (flat ray, volume) pairs of the groups of :func:`_candidate_groups`, in order."""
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
    # Multiplying by the reciprocals saves divisions where the kernel hoists them per volume.
    inv = [1.0 / h for h in half]
    o = [oi * i for oi, i in zip(origin, inv, strict=True)]
    d = [di * i for di, i in zip(direction, inv, strict=True)]
    a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2]
    c = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - 1.0
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    miss = disc <= 0
    t_in = np.where(miss, np.float32(np.inf), (-b - root) / a)
    t_out = np.where(miss, np.float32(-np.inf), (-b + root) / a)
    return t_in, t_out


def _nearest_hits_numpy(groups, n_az, direction, frames: _Frames, stop, free_path):
    """Nearest hit per ray over the candidate pairs (numpy twin of :func:`_nearest_hits_kernel`).

    Parameters
    ----------
    groups : tuple of 4 ndarray, shape (g,)
        ``beam, vol, first, count`` of :func:`_candidate_groups`, the groups
        of boxes before those of ellipsoids.
    n_az : int
        Columns of the image.
    direction : ndarray, shape (3, B * A), float32
    frames : _Frames
    stop : ndarray, shape (B * A,), float32
        Range where each ray ends.
    free_path : ndarray, shape (k,), float32
        One standard exponential per candidate pair, in group order.

    Returns
    -------
    ray : ndarray, shape (h,), intp
        Rays that hit, ascending.
    depth : ndarray, shape (h,), float32
    vol : ndarray, shape (h,), intp
        The volume of the nearest hit (the first pair in order on a tie).
    """
    ray, vol = _expand(*groups, n_az)
    d = np.take(direction, ray, axis=1)
    # A group's pairs share its volume: repeat its rows rather than gather per pair.
    per_volume = np.concatenate([frames.axes.reshape(-1, 9), frames.origin, frames.half], axis=1)
    a, origin, half = np.split(np.repeat(per_volume[groups[1]].T, groups[3], axis=1), [9, 12])
    local = np.stack(
        [a[3 * j] * d[0] + a[3 * j + 1] * d[1] + a[3 * j + 2] * d[2] for j in range(3)]
    )
    pairs = (origin, local, half)  # (3, k) each
    # Box groups come first: one solver per contiguous part.
    split = int(groups[3][frames.is_box[groups[1]]].sum())
    boxes = _box_entry_exit(*(tuple(x[:, :split]) for x in pairs))
    ellipsoids = _ellipsoid_entry_exit(*(tuple(x[:, split:]) for x in pairs))
    t_in, t_out = (np.concatenate(parts) for parts in zip(boxes, ellipsoids, strict=True))
    t_in = np.maximum(t_in, np.float32(0.0))
    t_out = np.minimum(t_out, stop[ray])
    crossing = np.flatnonzero(t_out > t_in)
    ray, vol, t_in, t_out = ray[crossing], vol[crossing], t_in[crossing], t_out[crossing]
    depth = t_in + free_path[crossing] / frames.rate[vol]
    hit = np.flatnonzero(depth < t_out)
    ray, vol, depth = ray[hit], vol[hit], depth[hit]
    nearest = np.full(stop.size, np.inf, dtype=np.float32)
    np.minimum.at(nearest, ray, depth)
    first = np.flatnonzero(depth == nearest[ray])
    ray, keep = np.unique(ray[first], return_index=True)
    return ray, depth[first][keep], vol[first][keep]


@compiled.jit
def _box_depths(r0, pair, v, direction, stop, free_path, axes, low, high, rate, depth):
    """First-hit depths (inf: none) of the rays r0, r0 + 1, ... through box ``v``.

    ``low`` and ``high`` are the slab bounds ``-h - o`` and ``h - o``; the rays
    use the draws from ``pair`` on. The operations are those of the numpy twin,
    on scalars and without branches, so that the loop compiles to SIMD code.
    """
    zero, one, tiny = np.float32(0.0), np.float32(1.0), np.float32(1e-30)
    a00, a01, a02 = axes[v, 0, 0], axes[v, 0, 1], axes[v, 0, 2]
    a10, a11, a12 = axes[v, 1, 0], axes[v, 1, 1], axes[v, 1, 2]
    a20, a21, a22 = axes[v, 2, 0], axes[v, 2, 1], axes[v, 2, 2]
    low0, low1, low2 = low[v, 0], low[v, 1], low[v, 2]
    high0, high1, high2 = high[v, 0], high[v, 1], high[v, 2]
    for i in range(depth.size):
        dx, dy, dz = direction[0, r0 + i], direction[1, r0 + i], direction[2, r0 + i]
        d0 = a00 * dx + a01 * dy + a02 * dz
        d1 = a10 * dx + a11 * dy + a12 * dz
        d2 = a20 * dx + a21 * dy + a22 * dz
        inv0 = one / (d0 if d0 != zero else tiny)
        inv1 = one / (d1 if d1 != zero else tiny)
        inv2 = one / (d2 if d2 != zero else tiny)
        p0, q0 = low0 * inv0, high0 * inv0
        p1, q1 = low1 * inv1, high1 * inv1
        p2, q2 = low2 * inv2, high2 * inv2
        t_in = max(max(min(p0, q0), min(p1, q1)), min(p2, q2))
        t_out = min(min(max(p0, q0), max(p1, q1)), max(p2, q2))
        depth[i] = _depth(t_in, t_out, stop[r0 + i], free_path[pair + i], rate[v])


@compiled.jit
def _ellipsoid_depths(r0, pair, v, direction, stop, free_path, axes, inv_half, scaled, rate, depth):
    """:func:`_box_depths` for ellipsoid ``v``; ``scaled`` is the origin times ``inv_half``."""
    zero, one, inf = np.float32(0.0), np.float32(1.0), np.float32(np.inf)
    a00, a01, a02 = axes[v, 0, 0], axes[v, 0, 1], axes[v, 0, 2]
    a10, a11, a12 = axes[v, 1, 0], axes[v, 1, 1], axes[v, 1, 2]
    a20, a21, a22 = axes[v, 2, 0], axes[v, 2, 1], axes[v, 2, 2]
    i0, i1, i2 = inv_half[v, 0], inv_half[v, 1], inv_half[v, 2]
    s0, s1, s2 = scaled[v, 0], scaled[v, 1], scaled[v, 2]
    c = s0 * s0 + s1 * s1 + s2 * s2 - one
    for i in range(depth.size):
        dx, dy, dz = direction[0, r0 + i], direction[1, r0 + i], direction[2, r0 + i]
        d0 = (a00 * dx + a01 * dy + a02 * dz) * i0
        d1 = (a10 * dx + a11 * dy + a12 * dz) * i1
        d2 = (a20 * dx + a21 * dy + a22 * dz) * i2
        a = d0 * d0 + d1 * d1 + d2 * d2
        b = s0 * d0 + s1 * d1 + s2 * d2
        disc = b * b - a * c
        root = np.sqrt(max(disc, zero))
        t_in = (-b - root) / a if disc > zero else inf
        t_out = (-b + root) / a if disc > zero else -inf
        depth[i] = _depth(t_in, t_out, stop[r0 + i], free_path[pair + i], rate[v])


@compiled.jit
def _depth(t_in, t_out, stop, free_path, rate):
    """The drawn first-hit depth if it lies on the path inside the volume, else inf."""
    t_in, t_out = max(t_in, np.float32(0.0)), min(t_out, stop)
    depth = t_in + free_path / rate
    return depth if (t_out > t_in) & (depth < t_out) else np.float32(np.inf)


@compiled.jit
def _keep_nearest(depth, r0, v, nearest, owner):
    """Keep the nearer hits of the rays r0, r0 + 1, ...; returns how many got their first."""
    new = 0
    for i in range(depth.size):
        closer = depth[i] < nearest[r0 + i]  # strict: the first pair in order wins a tie
        new += closer & (owner[r0 + i] < 0)
        nearest[r0 + i] = depth[i] if closer else nearest[r0 + i]
        owner[r0 + i] = v if closer else owner[r0 + i]
    return new


@compiled.jit
def _nearest_hits_kernel(beam, vol, first, count, n_az, direction, frames, stop, free_path):
    """:func:`_nearest_hits_numpy` with the same float32 operations, one run of rays at a time.

    A group's rays are one or two runs of consecutive columns; each run is
    solved by a branch-free (vectorised) loop into ``depth``, then merged.
    """
    axes, origin, half, is_box, rate = frames
    # Per volume, the same operands as per pair in the numpy twin.
    low, high = -half - origin, half - origin
    inv_half = np.float32(1.0) / half
    scaled = origin * inv_half
    nearest = np.full(stop.size, np.inf, dtype=np.float32)
    owner = np.full(stop.size, -1, dtype=np.int32)
    depth = np.empty(n_az, dtype=np.float32)
    n_hits, pair = 0, 0
    for g in range(beam.size):
        v, end = vol[g], first[g] + count[g]
        # Columns first .. end - 1, wrapping once past the last column.
        for c0, c1 in ((first[g], min(end, n_az)), (0, end - n_az)):
            n, r0 = c1 - c0, beam[g] * n_az + c0
            if n <= 0:
                continue
            if is_box[v]:
                _box_depths(
                    r0, pair, v, direction, stop, free_path, axes, low, high, rate, depth[:n]
                )
            else:
                _ellipsoid_depths(
                    r0, pair, v, direction, stop, free_path, axes, inv_half, scaled, rate, depth[:n]
                )
            n_hits += _keep_nearest(depth[:n], r0, v, nearest, owner)
            pair += n
    # The rays hit, ascending (as np.unique gives them); branch-free compaction.
    ray = np.empty(n_hits + 1, dtype=np.intp)
    n_hits = 0
    for r in range(stop.size):
        ray[n_hits] = r
        n_hits += owner[r] >= 0
    ray = ray[:n_hits]
    return ray, nearest[ray], owner[ray].astype(np.intp)


def _nearest_hits(groups, n_az, direction, frames: _Frames, stop, free_path):
    """:func:`_nearest_hits_numpy`, compiled where numba is installed."""
    if not compiled.enabled():
        return _nearest_hits_numpy(groups, n_az, direction, frames, stop, free_path)
    return _nearest_hits_kernel(*groups, n_az, direction, tuple(frames), stop, free_path)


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
        Draws one standard exponential per candidate (ray, volume) pair.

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
    geometry = _RayGeometry.of(image)
    index = np.flatnonzero(near)
    beam, vol, first, count = _candidate_groups(image, geometry.grid, center[index], extent[index])
    vol = index[vol]
    # The groups of boxes, then those of ellipsoids (each beam-major): the
    # order of the pairs and of their draws.
    order = np.argsort(~volumes.is_box[vol], kind="stable")
    groups = beam[order], vol[order], first[order], count[order]
    # One draw per candidate pair, before the pairs are filtered by the rays' own
    # returns: a (ray, volume) pair gets the same draw whatever came before.
    free_path = draws.exponential(rng, int(count.sum()))
    if not len(free_path):
        return FirstHits(np.zeros(0, np.intp), np.zeros(0, np.float32), np.zeros(0, np.intp))
    axes32 = axes.astype(np.float32)
    frames = _Frames(
        axes32,
        np.einsum("vij,vj->vi", axes32, -center.astype(np.float32)),
        volumes.half_size_m.astype(np.float32),
        volumes.is_box,
        extinction.astype(np.float32),
    )
    ray, depth, vol = _nearest_hits(
        groups, image.shape[1], geometry.direction, frames, stop_m.ravel(), free_path
    )
    return FirstHits(ray, depth, vol)

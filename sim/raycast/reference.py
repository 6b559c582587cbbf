"""Exact raycasting in pure numpy: the oracle the fast backends are tested against.

Every ray is tested against every primitive, vectorised over rays x
primitives in chunks that bound the temporary arrays to about
``_CHUNK_ELEMENTS`` elements each. Nothing is culled, so there is nothing to
get wrong but the intersection formulas themselves, and those are written
once per primitive type in the plainest form.

Conventions shared by all backends:

* A hit is the nearest intersection with ``t > T_MIN`` (1e-9 m) along a unit
  direction, so t is the range in metres. Surfaces are two-sided: a ray that
  starts inside a box or cylinder reports where it leaves it.
* Boundaries count as hits: a ray through a box edge or a cylinder rim hits.
* Ties: the smaller t wins; at exactly equal t the primitive that comes first
  in the order ground, boxes (by index), cylinders (by index), meshes (in the
  given order; within a mesh, any triangle, all share its tag) wins.
"""

from __future__ import annotations

import numpy as np

from adathresh.types import InputError, frozen_array
from sim.lidar import SensorModel
from sim.raycast.primitives import NO_HIT, Primitives, TriangleMesh

T_MIN = 1e-9
"""Smallest accepted hit distance in metres (rejects the ray's own origin)."""

_CHUNK_ELEMENTS = 1 << 18


# Divisions by zero and inf * 0 are expected below (rays parallel to a face or a
# cap); the masks discard those entries.
_quiet = np.errstate(divide="ignore", invalid="ignore")


@_quiet
def ground_t(ground_z: float, origin: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Distance to the plane z = ``ground_z``, shape (n,); inf where the ray misses it."""
    t = (ground_z - origin[2]) / dz
    return np.where((dz != 0) & (t > T_MIN), t, np.inf)


@_quiet
def _slab(o: np.ndarray, d: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit parameters of the slab -h <= o + t d <= h (broadcast arrays).

    A ray parallel to the slab is inside it for all t or for none.
    """
    t1 = (-h - o) / d
    t2 = (h - o) / d
    parallel = d == 0
    inside = (-h <= o) & (o <= h)
    lo = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return lo, hi


@_quiet
def box_t(origin, d, center, half, cos_yaw, sin_yaw) -> np.ndarray:
    """Distances from one origin along rays to upright yawed boxes.

    Parameters
    ----------
    origin : ndarray, shape (3,)
    d : ndarray, shape (n, 3)
        Unit ray directions.
    center, half : ndarray, shape (m, 3)
        Box centres and half extents in the box's own axes, metres.
    cos_yaw, sin_yaw : ndarray, shape (m,)

    Returns
    -------
    ndarray, shape (n, m)
        Hit distance in metres, inf on a miss.
    """
    # Origin and directions in each box's frame (rotation by -yaw about z).
    px, py, pz = origin[0] - center[:, 0], origin[1] - center[:, 1], origin[2] - center[:, 2]
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    lo_x, hi_x = _slab(cos_yaw * px + sin_yaw * py, cos_yaw * dx + sin_yaw * dy, half[:, 0])
    lo_y, hi_y = _slab(cos_yaw * py - sin_yaw * px, cos_yaw * dy - sin_yaw * dx, half[:, 1])
    lo_z, hi_z = _slab(pz, dz, half[:, 2])
    t_near = np.maximum(np.maximum(lo_x, lo_y), lo_z)
    t_far = np.minimum(np.minimum(hi_x, hi_y), hi_z)
    hit = (t_near <= t_far) & (t_far > T_MIN)
    return np.where(hit, np.where(t_near > T_MIN, t_near, t_far), np.inf)


@_quiet
def cylinder_t(origin, d, center, z_range, radius) -> np.ndarray:
    """Distances from one origin along rays to vertical capped cylinders.

    Parameters
    ----------
    origin : ndarray, shape (3,)
    d : ndarray, shape (n, 3)
        Unit ray directions.
    center : ndarray, shape (m, 2)
        Axis positions (x, y), metres.
    z_range : ndarray, shape (m, 2)
        Bottom and top heights, metres.
    radius : ndarray, shape (m,)

    Returns
    -------
    ndarray, shape (n, m)
        Hit distance in metres, inf on a miss.
    """
    px, py = origin[0] - center[:, 0], origin[1] - center[:, 1]
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    z0, z1 = z_range[:, 0], z_range[:, 1]
    r2 = radius * radius
    # Side: |p + t d_xy|^2 = r^2 with the half-b quadratic a t^2 + 2 b t + c = 0.
    a = dx * dx + dy * dy
    b = px * dx + py * dy
    c = px * px + py * py - r2
    disc = b * b - a * c
    sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
    roots = ((-b - sq) / a, (-b + sq) / a)
    best = np.full(np.broadcast_shapes(a.shape, c.shape), np.inf)
    for t in roots:
        z = origin[2] + t * dz
        ok = (a > 0) & (disc >= 0) & (t > T_MIN) & (z0 <= z) & (z <= z1)
        best = np.where(ok & (t < best), t, best)
    # Caps: the planes z = z0 and z = z1 inside the disc.
    for zc in (z0, z1):
        t = (zc - origin[2]) / dz
        x, y = px + t * dx, py + t * dy
        ok = (dz != 0) & (t > T_MIN) & (x * x + y * y <= r2)
        best = np.where(ok & (t < best), t, best)
    return best


@_quiet
def triangle_t(origin, d, v0, v1, v2) -> np.ndarray:
    """Möller-Trumbore distances from one origin along rays to triangles.

    Parameters
    ----------
    origin : ndarray, shape (3,)
    d : ndarray, shape (n, 3)
        Unit ray directions.
    v0, v1, v2 : ndarray, shape (m, 3)
        Triangle corners, metres.

    Returns
    -------
    ndarray, shape (n, m)
        Hit distance in metres, inf on a miss (and for rays in a triangle's plane).
    """
    e1, e2 = v1 - v0, v2 - v0
    pvec = np.cross(d[:, None, :], e2[None, :, :])
    det = np.einsum("mk,nmk->nm", e1, pvec)
    tvec = origin - v0
    qvec = np.cross(tvec, e1)
    inv = 1.0 / det
    u = np.einsum("mk,nmk->nm", tvec, pvec) * inv
    v = (d @ qvec.T) * inv
    t = (qvec * e2).sum(axis=1) * inv
    hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > T_MIN)
    return np.where(hit, t, np.inf)


def _groups(prims: Primitives, meshes) -> list[tuple]:
    """(intersect function, per-primitive parameter arrays, tags) in tie-break order."""
    groups = []
    if prims.ground_z is not None:
        groups.append(
            (
                lambda o, d, z: ground_t(z[0], o, d[:, 2])[:, None],
                (np.array([prims.ground_z]),),
                np.array([prims.ground_tag], dtype=np.int32),
            )
        )
    if prims.n_boxes:
        yaw = prims.box_yaw
        params = (prims.box_center, prims.box_half, np.cos(yaw), np.sin(yaw))
        groups.append((box_t, params, prims.box_tag))
    if prims.n_cylinders:
        params = (prims.cyl_center, prims.cyl_z, prims.cyl_radius)
        groups.append((cylinder_t, params, prims.cyl_tag))
    for mesh in meshes:
        tri = mesh.triangles
        tags = np.full(len(tri), mesh.tag, dtype=np.int32)
        groups.append((triangle_t, (tri[:, 0], tri[:, 1], tri[:, 2]), tags))
    return groups


def cast_rays(
    prims: Primitives,
    directions,
    origin=(0.0, 0.0, 0.0),
    meshes: tuple[TriangleMesh, ...] | list[TriangleMesh] = (),
    max_range_m: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray from one origin.

    Parameters
    ----------
    prims : Primitives
        Scene geometry in the frame of ``origin`` and ``directions``.
    directions : array_like, shape (n, 3)
        Unit ray directions.
    origin : array_like, shape (3,)
        Common ray origin, metres.
    meshes : sequence of TriangleMesh
        Extra triangle geometry in the same frame.
    max_range_m : float
        Hits farther than this are reported as misses.

    Returns
    -------
    t : ndarray, shape (n,), float64
        Distance to the nearest hit in metres (the range, for unit directions);
        inf on a miss.
    tag : ndarray, shape (n,), int32
        Tag of the primitive hit, ``NO_HIT`` on a miss. Ties: see the module
        docstring.
    """
    d = frozen_array(directions, "directions", np.float64, (None, 3))
    o = frozen_array(origin, "origin", np.float64, (3,))
    n = len(d)
    best_t = np.full(n, np.inf)
    best_tag = np.full(n, NO_HIT, dtype=np.int32)
    for intersect, params, tags in _groups(prims, meshes):
        prim_step = min(len(tags), _CHUNK_ELEMENTS)
        ray_step = max(1, _CHUNK_ELEMENTS // prim_step)
        for p0 in range(0, len(tags), prim_step):
            sub = tuple(a[p0 : p0 + prim_step] for a in params)
            for r0 in range(0, n, ray_step):
                rays = slice(r0, r0 + ray_step)
                t = intersect(o, d[rays], *sub)
                j = np.argmin(t, axis=1)
                t_min = t[np.arange(len(j)), j]
                # Strict: on an exact tie the earlier primitive keeps the ray.
                better = t_min < best_t[rays]
                best_t[rays] = np.where(better, t_min, best_t[rays])
                best_tag[rays] = np.where(better, tags[p0 + j], best_tag[rays])
    far = best_t > max_range_m
    best_t[far] = np.inf
    best_tag[far] = NO_HIT
    return best_t, best_tag


def sweep_directions(sensor: SensorModel) -> np.ndarray:
    """``sensor.ray_directions()``, shape (B, A, 3), read-only and computed once per sensor.

    Every backend casts exactly these directions, so that they can agree to
    the last bit.
    """
    return sensor.ray_directions()


def cast_sweep(
    prims: Primitives, sensor: SensorModel, meshes: tuple[TriangleMesh, ...] | list = ()
) -> tuple[np.ndarray, np.ndarray]:
    """One full sweep from the sensor origin, every ray against every primitive.

    Parameters
    ----------
    prims : Primitives
        Scene geometry in the sensor frame.
    sensor : SensorModel
    meshes : sequence of TriangleMesh
        Extra triangle geometry in the sensor frame.

    Returns
    -------
    range_m : ndarray, shape (B, A), float64
        Range of the nearest hit within ``sensor.max_range_m``, inf otherwise.
    tag : ndarray, shape (B, A), int32
        Tag hit, ``NO_HIT`` where the range is inf.
    """
    check_sweep_inputs(prims, sensor)
    dirs = sweep_directions(sensor)
    t, tag = cast_rays(prims, dirs.reshape(-1, 3), meshes=meshes, max_range_m=sensor.max_range_m)
    shape = dirs.shape[:2]
    return t.reshape(shape), tag.reshape(shape)


def check_sweep_inputs(prims, sensor) -> None:
    """Raise InputError unless ``prims`` is Primitives and ``sensor`` a SensorModel."""
    if not isinstance(prims, Primitives):
        raise InputError(f"prims: expected Primitives, got {type(prims).__name__}")
    if not isinstance(sensor, SensorModel):
        raise InputError(f"sensor: expected SensorModel, got {type(sensor).__name__}")

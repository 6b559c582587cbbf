"""Outward surface normals at hit points, for the intensity model (reflectivity x cos(incidence)).

A hit's tag names the primitive (or, when several primitives share a tag, the
candidates; the one whose surface passes nearest the point is taken). On a
convex solid the face a surface point lies on is the one whose plane it is
farthest outside of (gap 0, every other gap negative), so each kind below
returns per point the largest gap and that face's normal; the candidate with
the smallest absolute gap wins.
"""

from __future__ import annotations

import numpy as np

from adathresh.types import InputError, frozen_array
from sim.raycast.primitives import NO_HIT, Primitives

_GROUND, _BOX, _CYLINDER = 0, 1, 2


def _ground_gap(prims: Primitives, index: np.ndarray, points: np.ndarray):
    """Height above the ground and its normal +z, for points (k, 3)."""
    normal = np.zeros((len(points), 3))
    normal[:, 2] = 1.0
    return points[:, 2] - prims.ground_z, normal


def _box_gap(prims: Primitives, index: np.ndarray, points: np.ndarray):
    """Largest face gap of points (k, 3) on boxes ``index`` (k,) and that face's normal."""
    yaw = prims.box_yaw[index]
    c, s = np.cos(yaw), np.sin(yaw)
    p = points - prims.box_center[index]
    local = np.column_stack([c * p[:, 0] + s * p[:, 1], c * p[:, 1] - s * p[:, 0], p[:, 2]])
    gaps = np.abs(local) - prims.box_half[index]
    axis = np.argmax(gaps, axis=1)
    rows = np.arange(len(points))
    normal_local = np.zeros_like(local)
    normal_local[rows, axis] = np.where(local[rows, axis] >= 0, 1.0, -1.0)
    # Back to the primitives' frame: rotate by +yaw about z.
    normal = np.column_stack(
        [
            c * normal_local[:, 0] - s * normal_local[:, 1],
            s * normal_local[:, 0] + c * normal_local[:, 1],
            normal_local[:, 2],
        ]
    )
    return gaps[rows, axis], normal


def _cylinder_gap(prims: Primitives, index: np.ndarray, points: np.ndarray):
    """Largest gap (side, bottom cap, top cap) of points (k, 3) on cylinders ``index`` (k,)
    and that surface's normal."""
    radial = points[:, :2] - prims.cyl_center[index]
    rho = np.hypot(radial[:, 0], radial[:, 1])
    z0, z1 = prims.cyl_z[index, 0], prims.cyl_z[index, 1]
    gaps = np.column_stack([rho - prims.cyl_radius[index], z0 - points[:, 2], points[:, 2] - z1])
    which = np.argmax(gaps, axis=1)
    normal = np.zeros((len(points), 3))
    side = which == 0
    # On the axis the radial direction is undefined; such a point is not on the side.
    normal[side, :2] = radial[side] / np.maximum(rho[side], np.finfo(float).tiny)[:, None]
    normal[which == 1, 2] = -1.0
    normal[which == 2, 2] = 1.0
    return gaps[np.arange(len(points)), which], normal


_GAP = {_GROUND: _ground_gap, _BOX: _box_gap, _CYLINDER: _cylinder_gap}


def _catalogue(prims: Primitives) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every primitive as (tag, kind, index within its kind), sorted by tag (stable)."""
    tags = [prims.box_tag, prims.cyl_tag]
    kinds = [np.full(prims.n_boxes, _BOX), np.full(prims.n_cylinders, _CYLINDER)]
    index = [np.arange(prims.n_boxes), np.arange(prims.n_cylinders)]
    if prims.ground_z is not None:
        tags.insert(0, np.array([prims.ground_tag]))
        kinds.insert(0, np.array([_GROUND]))
        index.insert(0, np.array([0]))
    tags, kinds, index = (np.concatenate(a).astype(np.int64) for a in (tags, kinds, index))
    order = np.argsort(tags, kind="stable")
    return tags[order], kinds[order], index[order]


def surface_normals(prims: Primitives, tag, points) -> np.ndarray:
    """Unit outward surface normals at hit points.

    Parameters
    ----------
    prims : Primitives
        The geometry the points were cast against, in the points' frame.
    tag : array_like of int, shape (n,)
        Tag of the primitive each point lies on; ``NO_HIT`` for none.
    points : array_like, shape (n, 3)
        Hit points, metres (ignored, and may be inf or NaN, where ``tag`` is
        ``NO_HIT``: ``directions * range_m`` of a whole sweep is fine).

    Returns
    -------
    ndarray, shape (n, 3), float64
        Ground: +z. Box: the normal of the face the point lies on. Cylinder:
        radial on the side, -z / +z on the bottom / top cap. Zero vector where
        ``tag`` is ``NO_HIT``, so cos(incidence) and the intensity are 0 there.
        On an edge any of the adjacent faces' normals.

    Raises
    ------
    InputError
        On mismatched shapes, a non-finite hit point, or a tag that is neither
        ``NO_HIT`` nor in ``prims``.
    """
    points = frozen_array(points, "points", np.float64, (None, 3), finite=False)
    tag = frozen_array(tag, "tag", np.int64, (len(points),))
    if not np.isfinite(points[tag != NO_HIT]).all():
        raise InputError("points: a hit point (tag != NO_HIT) contains NaN or infinity")
    sorted_tags, kinds, index = _catalogue(prims)
    first = np.searchsorted(sorted_tags, tag, side="left")
    count = np.searchsorted(sorted_tags, tag, side="right") - first
    unknown = (count == 0) & (tag != NO_HIT)
    if unknown.any():
        raise InputError(f"tag: {int(tag[unknown][0])} is not a tag of these primitives")
    normals = np.zeros((len(points), 3))
    best_gap = np.full(len(points), np.inf)
    # One pass per candidate rank: a single pass when tags are unique.
    for rank in range(int(count.max(initial=0))):
        has = count > rank
        slot = first[has] + rank
        for kind, gap_fn in _GAP.items():
            of_kind = kinds[slot] == kind
            rows = np.flatnonzero(has)[of_kind]
            gap, normal = gap_fn(prims, index[slot[of_kind]], points[rows])
            better = np.abs(gap) < best_gap[rows]
            best_gap[rows[better]] = np.abs(gap[better])
            normals[rows[better]] = normal[better]
    return normals

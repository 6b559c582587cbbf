"""From raycast hits to signals: reflectivity times the surface's backscatter law.

For every hit within the sensor's range limits that is not the carrying
vehicle's body, the signal is ``reflectivity * cos(incidence)`` (Lambertian);
the ground's reflectivity depends on where the ray lands
(:meth:`sim.scene.Scene.ground_reflectivity`), its normal is +z and its
rough texture returns ``cos(incidence) ** ground_incidence_exponent``; a
box's normal is that of the face hit, a cylinder's radial or that of a cap.
Whether a hit is detected, and its intensity, are the sensor's
(:class:`sim.lidar_data.SensorCalibration`, applied in :mod:`sim.render`).

:func:`shade` is compiled (:mod:`sim.compiled`); :func:`shade_numpy` is its
pure-numpy twin, which the tests compare it with and which runs without numba.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sim import compiled
from sim.lidar_data import Source
from sim.raycast import surface_normals
from sim.raycast.primitives import NO_HIT, Primitives
from sim.scene import GROUND_TAG, MARKING_WIDTH_M, STRIPE_LENGTH_M, STRIPE_PERIOD_M, Scene

_GROUND, _BOX, _CYLINDER = 0, 1, 2
_LINE_KIND = {"none": 0, "striped": 1, "continuous": 2}


class Hits(NamedTuple):
    """What one sweep's rays meet: the deterministic part of :func:`sim.render.render_sweep`.

    Attributes
    ----------
    hard_range_m : ndarray of float32, shape (B, A)
        Range of each ray's first hit within the rated range, inf where there
        is none, 0 where it is the carrying vehicle's own body (such a ray has
        no open part: it returns nothing in any weather).
    ray : ndarray of int64, shape (k,)
        Flat index of each ray whose first hit can return (not the carrying
        vehicle, within the range limits), in ray order.
    range_m, signal : ndarray of float64, shape (k,)
        Its true range (m) and reflectivity x backscatter.
    tag : ndarray of int32, shape (k,)
    """

    hard_range_m: np.ndarray
    ray: np.ndarray
    range_m: np.ndarray
    signal: np.ndarray
    tag: np.ndarray


def shade_numpy(
    scene: Scene,
    prims: Primitives,
    range_m,
    tag,
    directions,
    sensor_to_world,
    min_range_m: float,
    max_range_m: float,
):
    """Signals of the hits of one sweep (numpy).

    Parameters
    ----------
    scene : Scene
        Tag tables and ground reflectivity.
    prims : Primitives
        The scene's primitives in the sensor frame (as cast).
    range_m, tag : ndarray, shape (B, A)
        The raycaster's output.
    directions : ndarray, shape (B, A, 3)
    sensor_to_world : ndarray, shape (4, 4)
    min_range_m, max_range_m : float

    Returns
    -------
    Hits
    """
    own_body = (tag != NO_HIT) & (scene.tag_source[tag] == int(Source.NONE))
    hard = np.where(own_body, 0.0, range_m).astype(np.float32)
    idx = np.flatnonzero(np.isfinite(range_m))
    r, t = range_m.ravel()[idx], tag.ravel()[idx]
    # The carrying vehicle's body (source NONE) occludes without returning.
    valid = (scene.tag_source[t] != int(Source.NONE)) & (r >= min_range_m) & (r <= max_range_m)
    idx, r, t = idx[valid], r[valid], t[valid]
    d = directions.reshape(-1, 3)[idx]
    points = d * r[:, None]
    on_ground = t == GROUND_TAG
    # The ground's normal is +z; its rough texture returns cos(incidence)**exponent.
    cos_inc = np.where(
        on_ground, np.abs(d[:, 2]) ** scene.config.ground_incidence_exponent, np.abs(d[:, 2])
    )
    rho = scene.tag_reflectivity[t]
    if on_ground.any():
        world_xy = points[on_ground] @ sensor_to_world[:2, :3].T + sensor_to_world[:2, 3]
        rho[on_ground] = scene.ground_reflectivity(world_xy[:, 0], world_xy[:, 1])
    other = ~on_ground
    if other.any():
        normals = surface_normals(prims, t[other], points[other])
        cos_inc[other] = np.abs(np.einsum("ij,ij->i", normals, d[other]))
    return Hits(hard, idx, r, rho * cos_inc, t)


def _tag_tables(scene: Scene, prims: Primitives):
    """Per tag: primitive kind (-1 none) and index within its kind."""
    n = len(scene.tag_source)
    kind = np.full(n, -1, np.int8)
    index = np.zeros(n, np.int64)
    if prims.ground_z is not None:
        kind[prims.ground_tag] = _GROUND
    kind[prims.box_tag] = _BOX
    index[prims.box_tag] = np.arange(prims.n_boxes)
    kind[prims.cyl_tag] = _CYLINDER
    index[prims.cyl_tag] = np.arange(prims.n_cylinders)
    return kind, index


def _road_arrays(scene: Scene):
    road, cfg = scene.road, scene.config
    boundary_kind = np.array([_LINE_KIND[k] for k in road.boundary_line_types], np.int8)
    return (
        np.asarray(road.boundary_y_m, np.float64),
        boundary_kind,
        np.array(
            [
                road.y_min_m,
                road.y_max_m,
                road.start_x_m,
                cfg.asphalt_reflectivity,
                cfg.marking_reflectivity,
                cfg.shoulder_reflectivity,
                STRIPE_PERIOD_M,
                STRIPE_LENGTH_M,
                MARKING_WIDTH_M / 2,
                cfg.ground_incidence_exponent,
            ]
        ),
    )


def _shade_kernel(
    range_m,
    tag,
    dirs,
    tag_source,
    tag_refl,
    tag_kind,
    tag_index,
    box_center,
    box_half,
    box_cos,
    box_sin,
    cyl_center,
    cyl_z,
    cyl_radius,
    s2w,
    boundary_y,
    boundary_kind,
    road,
    limits,
    hard,
    ray,
    hit_range,
    signal,
    hit_tag,
):
    """Fill ``hard`` (B*A,) and the first k entries of the hit arrays (B*A,); returns k."""
    min_range, max_range = limits[0], limits[1]
    y_min, y_max, start_x = road[0], road[1], road[2]
    asphalt, marking, shoulder = road[3], road[4], road[5]
    period, stripe, half_width, exponent = road[6], road[7], road[8], road[9]
    n_beams, n_azimuth = range_m.shape
    n_hits = 0
    for b in range(n_beams):
        for a in range(n_azimuth):
            k = b * n_azimuth + a
            r = range_m[b, a]
            t = tag[b, a]
            if t != NO_HIT and tag_source[t] == 0:  # the carrying vehicle's body
                hard[k] = 0.0
                continue
            hard[k] = r
            if t == NO_HIT or not (r <= max_range) or r < min_range:  # also rejects inf
                continue
            dx, dy, dz = dirs[b, a, 0], dirs[b, a, 1], dirs[b, a, 2]
            px, py, pz = dx * r, dy * r, dz * r
            kind = tag_kind[t]
            rho = tag_refl[t]
            if kind == _GROUND:
                # x ** 0 is 1 and x ** 1 is x exactly: skip the pow for the usual exponents
                if exponent == 0.0:
                    cos_inc = 1.0
                elif exponent == 1.0:
                    cos_inc = abs(dz)
                else:
                    cos_inc = abs(dz) ** exponent
                wx = s2w[0, 0] * px + s2w[0, 1] * py + s2w[0, 2] * pz + s2w[0, 3]
                wy = s2w[1, 0] * px + s2w[1, 1] * py + s2w[1, 2] * pz + s2w[1, 3]
                rho = asphalt if y_min <= wy <= y_max else shoulder
                on_stripe = (wx - start_x) % period < stripe
                for j in range(boundary_y.shape[0]):
                    line = boundary_kind[j]
                    if line != 0 and abs(wy - boundary_y[j]) <= half_width:
                        if line == 2 or on_stripe:
                            rho = marking
            elif kind == _BOX:
                i = tag_index[t]
                c, s = box_cos[i], box_sin[i]
                qx, qy, qz = px - box_center[i, 0], py - box_center[i, 1], pz - box_center[i, 2]
                lx, ly = c * qx + s * qy, c * qy - s * qx
                gx = abs(lx) - box_half[i, 0]
                gy = abs(ly) - box_half[i, 1]
                gz = abs(qz) - box_half[i, 2]
                if gx >= gy and gx >= gz:
                    cos_inc = abs(c * dx + s * dy)
                elif gy >= gz:
                    cos_inc = abs(-s * dx + c * dy)
                else:
                    cos_inc = abs(dz)
            else:
                i = tag_index[t]
                qx, qy = px - cyl_center[i, 0], py - cyl_center[i, 1]
                rho_xy = math.sqrt(qx * qx + qy * qy)
                g_side = rho_xy - cyl_radius[i]
                g_bottom, g_top = cyl_z[i, 0] - pz, pz - cyl_z[i, 1]
                if g_side >= g_bottom and g_side >= g_top and rho_xy > 0.0:
                    cos_inc = abs(qx * dx + qy * dy) / rho_xy
                else:
                    cos_inc = abs(dz)
            ray[n_hits] = k
            hit_range[n_hits] = r
            signal[n_hits] = rho * cos_inc
            hit_tag[n_hits] = t
            n_hits += 1
    return n_hits


def _cos_sin_kernel(angle, cos, sin):
    """``cos``, ``sin`` of each angle (math's, as the shading kernel used them per hit)."""
    for i in range(angle.shape[0]):
        cos[i] = math.cos(angle[i])
        sin[i] = math.sin(angle[i])


_shade_kernel = compiled.jit(_shade_kernel)
_cos_sin_kernel = compiled.jit(_cos_sin_kernel)


def shade(
    scene: Scene,
    prims: Primitives,
    range_m,
    tag,
    directions,
    sensor_to_world,
    min_range_m: float,
    max_range_m: float,
):
    """:func:`shade_numpy`, compiled (falls back to the numpy twin without numba)."""
    if not compiled.enabled():
        return shade_numpy(
            scene, prims, range_m, tag, directions, sensor_to_world, min_range_m, max_range_m
        )
    kind, index = _tag_tables(scene, prims)
    boundary_y, boundary_kind, road = _road_arrays(scene)
    box_cos, box_sin = np.empty(prims.n_boxes), np.empty(prims.n_boxes)
    _cos_sin_kernel(prims.box_yaw, box_cos, box_sin)
    n = range_m.size
    hard = np.empty(range_m.shape, np.float32)
    ray, hit_range, signal = np.empty(n, np.int64), np.empty(n), np.empty(n)
    hit_tag = np.empty(n, np.int32)
    k = _shade_kernel(
        range_m,
        tag,
        directions,
        scene.tag_source,
        scene.tag_reflectivity,
        kind,
        index,
        prims.box_center,
        prims.box_half,
        box_cos,
        box_sin,
        prims.cyl_center,
        prims.cyl_z,
        prims.cyl_radius,
        np.ascontiguousarray(sensor_to_world),
        boundary_y,
        boundary_kind,
        road,
        np.array([min_range_m, max_range_m]),
        hard.reshape(-1),
        ray,
        hit_range,
        signal,
        hit_tag,
    )
    return Hits(hard, ray[:k], hit_range[:k], signal[:k], hit_tag[:k])

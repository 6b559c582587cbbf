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

Only (ray, volume) pairs inside each volume's bounding cone are tested: for
each beam the cone covers a contiguous azimuth interval, found by binary
search in the beam's sorted azimuths, so the cost follows the number of rays
that can hit something rather than rays x volumes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.scan import InputError, RangeImage, frozen_array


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

    @property
    def bounding_radius_m(self) -> np.ndarray:
        """Radius of a sphere around each volume's centre that contains it, shape (n,)."""
        return np.where(
            self.is_box, np.linalg.norm(self.half_size_m, axis=1), self.half_size_m.max(axis=1)
        )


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


def beam_sorted_azimuth(azimuth_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each beam's azimuths in increasing order, as one globally sorted key array.

    Parameters
    ----------
    azimuth_deg : ndarray, shape (B, A)

    Returns
    -------
    keys : ndarray, shape (B * A,)
        Azimuth wrapped to [-180, 180) plus 360 * beam: increasing overall.
    flat_ray : ndarray, shape (B * A,), intp
        Flat ray index of each key.
    """
    n_beams, n_az = azimuth_deg.shape
    wrapped = (azimuth_deg + 180.0) % 360.0 - 180.0
    # A spinning sensor's columns are already in cyclic order: rotate each
    # beam to start at its smallest azimuth instead of sorting.
    start = np.argmin(wrapped, axis=1)
    cols = (np.arange(n_az)[None, :] + start[:, None]) % n_az
    ordered = np.take_along_axis(wrapped, cols, axis=1)
    if (np.diff(ordered, axis=1) < 0).any():
        cols = np.argsort(wrapped, axis=1, kind="stable")
        ordered = np.take_along_axis(wrapped, cols, axis=1)
    beam = np.arange(n_beams)[:, None]
    return (ordered + 360.0 * beam).ravel(), (cols + n_az * beam).ravel()


def _local_frames(volumes: Volumes, world_to_sensor: np.ndarray):
    """Centres (n, 3) and local axes (n, 3, 3; rows = axes) in the sensor frame."""
    rot, shift = world_to_sensor[:3, :3], world_to_sensor[:3, 3]
    c, s = np.cos(volumes.yaw_rad), np.sin(volumes.yaw_rad)
    zero, one = np.zeros_like(c), np.ones_like(c)
    axes_world = np.stack(
        [np.stack([c, s, zero], -1), np.stack([-s, c, zero], -1), np.stack([zero, zero, one], -1)],
        axis=1,
    )
    return volumes.center_m @ rot.T + shift, axes_world @ rot.T


def _candidate_pairs(
    image: RangeImage, center: np.ndarray, radius: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(flat ray, volume) pairs whose ray lies in the volume's bounding cone."""
    dist = np.linalg.norm(center, axis=1)
    inside = radius >= dist
    half = np.where(inside, np.pi, np.arcsin(np.minimum(radius / np.maximum(dist, 1e-9), 1.0)))
    el_c = np.arcsin(np.clip(center[:, 2] / np.maximum(dist, 1e-9), -1.0, 1.0))
    az_c = np.degrees(np.arctan2(center[:, 1], center[:, 0]))
    el_b = np.radians(image.elevation_deg)

    # Beams whose elevation lies within each cone.
    beam, vol = np.nonzero(np.abs(el_b[:, None] - el_c[None, :]) <= half[None, :])
    e, ec, h = el_b[beam], el_c[vol], half[vol]
    # Azimuth half-width of the cone at this beam's elevation (spherical cap).
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (np.cos(h) - np.sin(e) * np.sin(ec)) / (np.cos(e) * np.cos(ec))
    width = np.where(inside[vol] | (x <= -1.0), 180.0, np.degrees(np.arccos(np.clip(x, -1, 1))))
    lo = (az_c[vol] - width + 180.0) % 360.0 - 180.0
    hi = lo + 2.0 * width
    # Split intervals that wrap past +180 deg into two.
    wraps = hi > 180.0
    seg_beam = np.concatenate([beam, beam[wraps]])
    seg_vol = np.concatenate([vol, vol[wraps]])
    seg_lo = np.concatenate([lo, np.full(wraps.sum(), -180.0)])
    seg_hi = np.concatenate([np.minimum(hi, 180.0), hi[wraps] - 360.0])

    keys, flat_ray = beam_sorted_azimuth(image.azimuth_deg)
    offset = 360.0 * seg_beam
    start = np.searchsorted(keys, seg_lo + offset, side="left")
    stop = np.searchsorted(keys, seg_hi + offset, side="right")
    stop = np.maximum(stop, start)
    # A full-circle interval of one beam must not run into the next beam.
    stop = np.minimum(stop, (seg_beam + 1) * image.shape[1])
    lengths = stop - start
    pos = np.arange(lengths.sum()) + np.repeat(start - (np.cumsum(lengths) - lengths), lengths)
    return flat_ray[pos], np.repeat(seg_vol, lengths)


def _entry_exit(origin: np.ndarray, direction: np.ndarray, half: np.ndarray, is_box: np.ndarray):
    """Ray parameters where each ray enters and leaves its volume (local frame).

    Parameters
    ----------
    origin, direction, half : ndarray, shape (k, 3)
        Ray origin and direction in the volume's frame, and its half sizes.
    is_box : ndarray, shape (k,), bool

    Returns
    -------
    t_in, t_out : ndarray, shape (k,)
        ``t_out <= t_in`` where the ray misses.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        # Box: slab intersection.
        t1 = (-half - origin) / direction
        t2 = (half - origin) / direction
        box_in = np.nanmax(np.minimum(t1, t2), axis=1)
        box_out = np.nanmin(np.maximum(t1, t2), axis=1)
        # Ellipsoid: unit sphere after scaling by the semi-axes.
        o, d = origin / half, direction / half
        a = np.einsum("ij,ij->i", d, d)
        b = np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - 1.0
        root = np.sqrt(np.maximum(b * b - a * c, 0.0))
        miss = b * b - a * c <= 0.0
        ell_in = np.where(miss, np.inf, (-b - root) / a)
        ell_out = np.where(miss, -np.inf, (-b + root) / a)
    return np.where(is_box, box_in, ell_in), np.where(is_box, box_out, ell_out)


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
    radius = volumes.bounding_radius_m
    near = (extinction > 0) & (np.linalg.norm(center, axis=1) - radius < reach)
    empty = FirstHits(np.zeros(0, np.intp), np.zeros(0, np.float32), np.zeros(0, np.intp))
    if not near.any():
        return empty
    index = np.flatnonzero(near)
    ray, vol = _candidate_pairs(image, center[index], radius[index])
    vol = index[vol]
    if not len(ray):
        return empty

    n_az = image.shape[1]
    el = np.radians(image.elevation_deg)[ray // n_az]
    az = np.radians(image.azimuth_deg.ravel()[ray])
    direction = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1)
    local_axes = axes[vol]
    origin = np.einsum("kij,kj->ki", local_axes, -center[vol])
    local_dir = np.einsum("kij,kj->ki", local_axes, direction)
    t_in, t_out = _entry_exit(origin, local_dir, volumes.half_size_m[vol], volumes.is_box[vol])
    t_in = np.maximum(t_in, 0.0)
    t_out = np.minimum(t_out, stop_m.ravel()[ray])
    crossing = t_out > t_in
    ray, vol, t_in, t_out = ray[crossing], vol[crossing], t_in[crossing], t_out[crossing]
    depth = t_in + rng.standard_exponential(len(ray)) / extinction[vol]
    hit = depth < t_out
    ray, vol, depth = ray[hit], vol[hit], depth[hit]
    order = np.lexsort((depth, ray))
    ray, vol, depth = ray[order], vol[order], depth[order]
    first = np.ones(len(ray), dtype=bool)
    first[1:] = ray[1:] != ray[:-1]
    return FirstHits(ray[first], depth[first].astype(np.float32), vol[first])

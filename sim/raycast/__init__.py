"""Raycasting one LiDAR sweep against the scene.

Backends, chosen by name in :func:`cast_sweep`:

* ``numba`` (:mod:`sim.raycast.culled`): analytic primitives, angular culling
  plus exact tests, compiled; the default. Falls back to ``numpy`` with a
  warning when numba is not installed.
* ``numpy`` (:mod:`sim.raycast.reference`): every ray against every
  primitive and mesh triangle; exact and slow, the oracle of the tests.
* ``embree`` (:mod:`sim.raycast.embree`): everything as triangles in Intel
  Embree; for arbitrary meshes (cylinders become 64-gon prisms).

All take the geometry in the sensor frame (:meth:`Primitives.transformed`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from adathresh.types import InputError
from sim.lidar import SensorModel
from sim.raycast import culled, embree, reference
from sim.raycast.normals import surface_normals
from sim.raycast.primitives import NO_HIT, Primitives, TriangleMesh
from sim.raycast.reference import cast_rays

BACKENDS = ("auto", "numba", "numpy", "embree")

__all__ = [
    "BACKENDS",
    "NO_HIT",
    "Primitives",
    "TriangleMesh",
    "cast_rays",
    "cast_sweep",
    "surface_normals",
]


def cast_sweep(
    prims: Primitives,
    sensor: SensorModel,
    backend: str = "auto",
    meshes: Sequence[TriangleMesh] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """One full sweep of ``sensor`` from its origin.

    Parameters
    ----------
    prims : Primitives
        Scene geometry in the sensor frame.
    sensor : SensorModel
    backend : {"auto", "numba", "numpy", "embree"}
        ``auto`` is ``numba`` without meshes and ``embree`` with them.
    meshes : sequence of TriangleMesh
        Extra triangle geometry in the sensor frame (``numpy`` and ``embree`` only).

    Returns
    -------
    range_m : ndarray, shape (B, A), float64
        Range of the nearest hit within ``sensor.max_range_m``, inf otherwise.
    tag : ndarray, shape (B, A), int32
        Tag hit, ``NO_HIT`` where the range is inf.

    Raises
    ------
    InputError
        On an unknown backend, or meshes given to ``numba``.
    """
    if backend not in BACKENDS:
        raise InputError(f"backend: unknown {backend!r}; valid: {', '.join(BACKENDS)}")
    meshes = list(meshes)
    if backend == "auto":
        backend = "embree" if meshes else "numba"
    if backend == "embree":
        return embree.cast_sweep(prims, sensor, meshes)
    if backend == "numpy":
        return reference.cast_sweep(prims, sensor, meshes)
    if meshes:
        raise InputError("meshes: the numba backend casts primitives only; use 'embree' or 'numpy'")
    return culled.cast_sweep(prims, sensor)

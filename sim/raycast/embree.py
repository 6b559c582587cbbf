"""Mesh raycasting with Intel Embree (through ``embreex``), for arbitrary triangle meshes.

The analytic primitives are triangulated (boxes exactly; cylinders as
inscribed n-gon prisms, whose faces lie up to the sagitta r (1 - cos(pi/n))
inside the true surface; the ground as one triangle) and merged with any
extra meshes into one Embree scene per frame, so a hit's triangle index maps
to its tag through one lookup array.

Embree stores geometry and rays in float32. Build the scene from sensor-frame
geometry (coordinates of at most a few hundred metres): a float32 step there
is tens of micrometres, while world coordinates kilometres from the origin
would cost millimetres.

Surfaces that coincide exactly (an exact tie in t) are resolved by Embree in
no documented order, unlike the reference's first-in-order rule.

``embreex`` is imported when first used; without it the functions raise
:class:`adathresh.types.MissingDependency` naming the extra to install.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from adathresh.types import InputError, MissingDependency
from sim.lidar import SensorModel
from sim.raycast.primitives import NO_HIT, Primitives, TriangleMesh
from sim.raycast.reference import check_sweep_inputs, sweep_directions

DEFAULT_CYLINDER_SEGMENTS = 64
DEFAULT_GROUND_RADIUS_M = 1000.0


def _embreex():
    """The embreex modules (scene, mesh construction), imported on first use."""
    try:
        from embreex import mesh_construction, rtcore_scene
    except ImportError as exc:
        raise MissingDependency(
            "the Embree raycasting backend needs embreex: pip install 'adathresh[fast]'"
        ) from exc
    return rtcore_scene, mesh_construction


def _outward(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``faces`` reordered counter-clockwise seen from outside a convex shape around 0.

    Parameters
    ----------
    vertices : ndarray, shape (v, 3)
        Vertices of a convex solid that contains the origin.
    faces : ndarray, shape (f, 3)

    Returns
    -------
    ndarray, shape (f, 3)
    """
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("fk,fk->f", normal, tri.mean(axis=1)) < 0
    return np.where(inward[:, None], faces[:, [0, 2, 1]], faces)


@functools.cache
def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """The cube [-1, 1]^3: vertices (8, 3), index 4 ix + 2 iy + iz for sign bits, and
    12 outward triangles."""
    bits = (np.arange(8)[:, None] >> np.array([2, 1, 0])) & 1
    vertices = 2.0 * bits - 1.0
    faces = []
    for axis in range(3):
        for side in (0, 1):
            # The face's four corners, ordered around it: the other two bits as
            # a Gray code (00, 01, 11, 10).
            quad = [i for i in range(8) if bits[i, axis] == side]
            a, b, d, c = sorted(quad)
            faces += [(a, b, c), (a, c, d)]
    return vertices, _outward(vertices, np.array(faces))


@functools.cache
def _unit_cylinder(segments: int) -> tuple[np.ndarray, np.ndarray]:
    """A regular ``segments``-gon prism inscribed in the unit cylinder, z in [-1, 1]:
    vertices (2 n + 2, 3) (bottom ring, top ring, bottom and top centres) and
    4 n outward triangles."""
    theta = 2.0 * np.pi * np.arange(segments) / segments
    ring = np.column_stack([np.cos(theta), np.sin(theta)])
    vertices = np.vstack(
        [
            np.column_stack([ring, -np.ones(segments)]),
            np.column_stack([ring, np.ones(segments)]),
            [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]],
        ]
    )
    j = np.arange(segments)
    nxt = (j + 1) % segments
    bottom, top = 2 * segments, 2 * segments + 1
    faces = np.vstack(
        [
            np.column_stack([j, nxt, segments + nxt]),
            np.column_stack([j, segments + nxt, segments + j]),
            np.column_stack([np.full(segments, bottom), nxt, j]),
            np.column_stack([np.full(segments, top), segments + j, segments + nxt]),
        ]
    )
    return vertices, _outward(vertices, faces)


def _soup(
    prims: Primitives, cylinder_segments: int, ground_radius_m: float
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """All primitives as triangles, vectorised over primitives.

    Returns
    -------
    vertices : list of ndarray, shape (p, v_p, 3)
        Per primitive kind (ground, boxes, cylinders), each primitive's vertices.
    faces : list of ndarray, shape (f_p, 3)
        Per kind, the triangles of one primitive (indices into its own vertices).
    tags : list of ndarray, shape (p,)
        Per kind, the primitives' tags.
    """
    if cylinder_segments < 3:
        raise InputError(f"cylinder_segments: must be >= 3, got {cylinder_segments}")
    if not np.isfinite(ground_radius_m) or ground_radius_m <= 0:
        raise InputError(f"ground_radius_m: must be a finite number > 0, got {ground_radius_m}")
    vertices, faces, tags = [], [], []
    if prims.ground_z is not None:
        # One triangle whose inscribed circle has radius ground_radius_m: unlike a
        # quad it has no interior edge, which would run right under the sensor.
        angle = np.radians([90.0, 210.0, 330.0])
        corners = np.column_stack(
            [2 * ground_radius_m * np.cos(angle), 2 * ground_radius_m * np.sin(angle)]
        )
        vertices.append(np.column_stack([corners, np.full(3, prims.ground_z)])[None])
        faces.append(np.array([[0, 1, 2]]))
        tags.append(np.array([prims.ground_tag]))
    if prims.n_boxes:
        unit, box_faces = _unit_box()
        local = unit[None] * prims.box_half[:, None, :]
        c, s = np.cos(prims.box_yaw)[:, None], np.sin(prims.box_yaw)[:, None]
        x = c * local[..., 0] - s * local[..., 1]
        y = s * local[..., 0] + c * local[..., 1]
        vertices.append(np.stack([x, y, local[..., 2]], axis=-1) + prims.box_center[:, None])
        faces.append(box_faces)
        tags.append(prims.box_tag)
    if prims.n_cylinders:
        unit, cyl_faces = _unit_cylinder(int(cylinder_segments))
        r = prims.cyl_radius[:, None]
        mid = prims.cyl_z.mean(axis=1)[:, None]
        half_height = (prims.cyl_z[:, 1] - prims.cyl_z[:, 0])[:, None] / 2
        x = prims.cyl_center[:, 0:1] + r * unit[:, 0]
        y = prims.cyl_center[:, 1:2] + r * unit[:, 1]
        vertices.append(np.stack([x, y, mid + half_height * unit[:, 2]], axis=-1))
        faces.append(cyl_faces)
        tags.append(prims.cyl_tag)
    return vertices, faces, tags


def triangulate(
    prims: Primitives,
    cylinder_segments: int = DEFAULT_CYLINDER_SEGMENTS,
    ground_radius_m: float = DEFAULT_GROUND_RADIUS_M,
) -> list[TriangleMesh]:
    """The primitives as triangle meshes, one per primitive with its tag.

    Parameters
    ----------
    prims : Primitives
    cylinder_segments : int
        Sides of the regular polygon inscribed in each cylinder's cross-section.
    ground_radius_m : float
        The ground becomes one triangle covering the disc of this radius around
        the frame's vertical axis (use at least the sensor's maximum range).

    Returns
    -------
    list of TriangleMesh
        Ground (2D triangle, normal +z), boxes (12 triangles), cylinders
        (4 n triangles), in that order, all counter-clockwise seen from outside.
    """
    vertices, faces, tags = _soup(prims, cylinder_segments, ground_radius_m)
    return [
        TriangleMesh(v, f, tag)
        for kind_vertices, f, kind_tags in zip(vertices, faces, tags, strict=True)
        for v, tag in zip(kind_vertices, kind_tags, strict=True)
    ]


class EmbreeScene:
    """An Embree scene over triangle meshes, built once per frame, cast many times.

    Parameters
    ----------
    meshes : sequence of TriangleMesh
        Geometry in the frame the rays will be cast in (keep it local to the
        sensor: Embree works in float32).
    """

    def __init__(self, meshes: Sequence[TriangleMesh]):
        meshes = list(meshes)
        self._build(
            [m.vertices for m in meshes],
            [m.faces for m in meshes],
            [np.full(len(m.faces), m.tag) for m in meshes],
        )

    @classmethod
    def from_primitives(
        cls,
        prims: Primitives,
        meshes: Sequence[TriangleMesh] = (),
        cylinder_segments: int = DEFAULT_CYLINDER_SEGMENTS,
        ground_radius_m: float = DEFAULT_GROUND_RADIUS_M,
    ) -> EmbreeScene:
        """A scene of the triangulated primitives (see :func:`triangulate`) plus ``meshes``.

        Equivalent to ``EmbreeScene(triangulate(prims, ...) + list(meshes))`` without
        making one mesh object per primitive.
        """
        kind_vertices, kind_faces, kind_tags = _soup(prims, cylinder_segments, ground_radius_m)
        vertices, faces, tags = [], [], []
        for v, f, t in zip(kind_vertices, kind_faces, kind_tags, strict=True):
            # All primitives of a kind share one face list: flatten them into one mesh
            # whose faces are offset per primitive.
            n_vertices = v.shape[1]
            offsets = n_vertices * np.arange(len(v))[:, None, None]
            vertices.append(v.reshape(-1, 3))
            faces.append((f[None] + offsets).reshape(-1, 3))
            tags.append(np.repeat(t, len(f)))
        for m in meshes:
            vertices.append(m.vertices)
            faces.append(m.faces)
            tags.append(np.full(len(m.faces), m.tag))
        scene = cls.__new__(cls)
        scene._build(vertices, faces, tags)
        return scene

    def _build(self, vertices, faces, face_tags) -> None:
        """Build from per-mesh vertices (v_i, 3), faces (f_i, 3) and per-face tags (f_i,)."""
        rtcore_scene, mesh_construction = _embreex()
        self._scene = rtcore_scene.EmbreeScene()
        self._face_tag = np.concatenate([np.zeros(0, np.int32), *face_tags]).astype(np.int32)
        if not len(self._face_tag):
            return
        sizes = [len(v) for v in vertices]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        all_faces = np.concatenate([f + o for f, o in zip(faces, offsets, strict=True)])
        all_vertices = np.ascontiguousarray(np.concatenate(vertices), dtype=np.float32)
        mesh_construction.TriangleMesh(
            self._scene, all_vertices, np.ascontiguousarray(all_faces, dtype=np.int32)
        )

    @property
    def n_triangles(self) -> int:
        return len(self._face_tag)

    def cast(
        self, directions, origin=(0.0, 0.0, 0.0), max_range_m: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit of each ray from one origin.

        Parameters
        ----------
        directions : array_like, shape (n, 3)
            Unit ray directions.
        origin : array_like, shape (3,)
            Common ray origin, metres.
        max_range_m : float
            Hits farther than this are reported as misses.

        Returns
        -------
        t : ndarray, shape (n,), float64
            Distance to the nearest hit in metres (float32 precision), inf on a miss.
        tag : ndarray, shape (n,), int32
            Tag of the mesh hit, ``NO_HIT`` on a miss.
        """
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if d.ndim != 2 or d.shape[1] != 3:
            raise InputError(f"directions: expected shape (n, 3), got {d.shape}")
        n = len(d)
        t = np.full(n, np.inf)
        tag = np.full(n, NO_HIT, dtype=np.int32)
        if not self.n_triangles or not n:
            return t, tag
        origins = np.empty((n, 3), dtype=np.float32)
        origins[:] = np.asarray(origin, dtype=np.float32)
        dists = None if np.isinf(max_range_m) else np.full(n, max_range_m, dtype=np.float32)
        hits = self._scene.run(origins, d, dists=dists, output=1)
        hit = hits["primID"] >= 0
        t[hit] = hits["tfar"][hit]
        tag[hit] = self._face_tag[hits["primID"][hit]]
        return t, tag


def cast_sweep(
    prims: Primitives,
    sensor: SensorModel,
    meshes: Sequence[TriangleMesh] = (),
    cylinder_segments: int = DEFAULT_CYLINDER_SEGMENTS,
) -> tuple[np.ndarray, np.ndarray]:
    """One full sweep from the sensor origin over triangulated primitives and meshes.

    Parameters
    ----------
    prims : Primitives
        Scene geometry in the sensor frame.
    sensor : SensorModel
    meshes : sequence of TriangleMesh
        Extra geometry in the sensor frame.
    cylinder_segments : int
        Polygon sides per cylinder (range error up to the sagitta r (1 - cos(pi/n))
        on a cylinder's face, more at grazing incidence).

    Returns
    -------
    range_m : ndarray, shape (B, A), float64
        Range of the nearest hit within ``sensor.max_range_m``, inf otherwise.
    tag : ndarray, shape (B, A), int32
        Tag hit, ``NO_HIT`` where the range is inf.
    """
    check_sweep_inputs(prims, sensor)
    # The ground triangle must reach every ground point within range.
    scene = EmbreeScene.from_primitives(
        prims, meshes, cylinder_segments, ground_radius_m=1.01 * sensor.max_range_m
    )
    dirs = sweep_directions(sensor)
    t, tag = scene.cast(dirs.reshape(-1, 3), max_range_m=sensor.max_range_m)
    return t.reshape(dirs.shape[:2]), tag.reshape(dirs.shape[:2])

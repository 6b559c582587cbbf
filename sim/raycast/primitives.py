"""Analytic scene geometry for raycasting: a ground plane, yaw-oriented boxes, vertical cylinders.

All primitives live in one z-up frame (usually a sensor's frame, see
:meth:`Primitives.transformed`). Every primitive carries an integer ``tag``
(the index the raycaster reports for a hit), so the scene can map a hit back
to the object, its source class and its reflectivity.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from adathresh.types import InputError, frozen_array

NO_HIT = -1
"""Tag reported for a ray that hits nothing."""


@dataclass(frozen=True)
class Primitives:
    """Scene geometry as arrays.

    Attributes
    ----------
    ground_z : float or None
        Height of the horizontal ground plane z = ground_z (None: no ground).
    ground_tag : int
        Tag of the ground plane.
    box_center : ndarray, shape (n, 3)
        Box centres.
    box_half : ndarray, shape (n, 3)
        Half extents along the box's own x (length), y (width), z (height), > 0.
    box_yaw : ndarray, shape (n,)
        Rotation about z, radians (boxes stay upright).
    box_tag : ndarray of int32, shape (n,)
    cyl_center : ndarray, shape (m, 2)
        Axis position (x, y) of vertical cylinders.
    cyl_z : ndarray, shape (m, 2)
        Bottom and top heights, bottom < top.
    cyl_radius : ndarray, shape (m,), > 0
    cyl_tag : ndarray of int32, shape (m,)
    """

    ground_z: float | None
    ground_tag: int
    box_center: np.ndarray
    box_half: np.ndarray
    box_yaw: np.ndarray
    box_tag: np.ndarray
    cyl_center: np.ndarray
    cyl_z: np.ndarray
    cyl_radius: np.ndarray
    cyl_tag: np.ndarray

    def __post_init__(self):
        center = frozen_array(self.box_center, "box_center", np.float64, (None, 3))
        n = len(center)
        half = frozen_array(self.box_half, "box_half", np.float64, (n, 3))
        if np.any(half <= 0):
            raise InputError("box_half: half extents must be > 0")
        cyl = frozen_array(self.cyl_center, "cyl_center", np.float64, (None, 2))
        m = len(cyl)
        cz = frozen_array(self.cyl_z, "cyl_z", np.float64, (m, 2))
        if np.any(cz[:, 1] <= cz[:, 0]):
            raise InputError("cyl_z: bottom must be below top")
        radius = frozen_array(self.cyl_radius, "cyl_radius", np.float64, (m,))
        if np.any(radius <= 0):
            raise InputError("cyl_radius: must be > 0")
        for name, value in (
            ("box_center", center),
            ("box_half", half),
            ("cyl_center", cyl),
            ("cyl_z", cz),
            ("cyl_radius", radius),
        ):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "box_yaw", frozen_array(self.box_yaw, "box_yaw", np.float64, (n,)))
        object.__setattr__(self, "box_tag", frozen_array(self.box_tag, "box_tag", np.int32, (n,)))
        object.__setattr__(self, "cyl_tag", frozen_array(self.cyl_tag, "cyl_tag", np.int32, (m,)))
        if self.ground_z is not None:
            object.__setattr__(self, "ground_z", float(self.ground_z))
        object.__setattr__(self, "ground_tag", int(self.ground_tag))

    @classmethod
    def build(cls, ground_z=None, ground_tag=0, boxes=(), cylinders=()) -> Primitives:
        """From lists: ``boxes`` of (center, half, yaw, tag), ``cylinders`` of
        (center_xy, (z0, z1), radius, tag)."""
        boxes, cylinders = list(boxes), list(cylinders)
        return cls(
            ground_z,
            ground_tag,
            np.array([b[0] for b in boxes], dtype=float).reshape(-1, 3),
            np.array([b[1] for b in boxes], dtype=float).reshape(-1, 3),
            np.array([b[2] for b in boxes], dtype=float),
            np.array([b[3] for b in boxes], dtype=np.int32),
            np.array([c[0] for c in cylinders], dtype=float).reshape(-1, 2),
            np.array([c[1] for c in cylinders], dtype=float).reshape(-1, 2),
            np.array([c[2] for c in cylinders], dtype=float),
            np.array([c[3] for c in cylinders], dtype=np.int32),
        )

    @property
    def n_boxes(self) -> int:
        return len(self.box_center)

    @property
    def n_cylinders(self) -> int:
        return len(self.cyl_center)

    def transformed(self, world_to_frame: np.ndarray) -> Primitives:
        """The same geometry in another frame, given a level (yaw-only) rigid 4x4 transform.

        Runs once per sensor and frame, so the result is not validated again:
        a finite rigid motion of validated geometry is valid (half extents,
        heights and radii do not change).
        """
        t = np.asarray(world_to_frame, dtype=np.float64)
        if (
            t.shape != (4, 4)
            or not np.isfinite(t).all()
            or max(abs(t[2, 0]), abs(t[2, 1]), abs(t[0, 2]), abs(t[1, 2])) > 1e-8
            or abs(t[2, 2] - 1.0) > 1e-5
        ):
            raise InputError("world_to_frame: must be a rotation about z plus a translation")
        yaw = np.arctan2(t[1, 0], t[0, 0])
        rot, shift = t[:3, :3], t[:3, 3]
        cyl3 = np.column_stack([self.cyl_center, np.zeros(self.n_cylinders)])
        moved = {
            "ground_z": None if self.ground_z is None else self.ground_z + float(shift[2]),
            "box_center": self.box_center @ rot.T + shift,
            "box_yaw": self.box_yaw + yaw,
            "cyl_center": (cyl3 @ rot.T + shift)[:, :2],
            "cyl_z": self.cyl_z + shift[2],
        }
        out = object.__new__(Primitives)
        for f in fields(self):
            value = moved.get(f.name, getattr(self, f.name))
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
            object.__setattr__(out, f.name, value)
        return out


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle mesh with one tag, in the same z-up frame as the primitives.

    Attributes
    ----------
    vertices : ndarray, shape (v, 3), float64
        Vertex positions in metres.
    faces : ndarray, shape (f, 3), int64
        Vertex indices of each triangle, counter-clockwise seen from outside.
    tag : int
        Tag reported for a ray that hits any of its triangles.
    """

    vertices: np.ndarray
    faces: np.ndarray
    tag: int

    def __post_init__(self):
        vertices = frozen_array(self.vertices, "vertices", np.float64, (None, 3))
        faces = frozen_array(self.faces, "faces", np.int64, (None, 3))
        if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise InputError(f"faces: vertex index out of range 0..{len(vertices) - 1}")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "tag", int(self.tag))

    @property
    def triangles(self) -> np.ndarray:
        """Corner positions of every triangle, shape (f, 3, 3)."""
        return self.vertices[self.faces]

    @classmethod
    def from_trimesh(cls, mesh, tag: int) -> TriangleMesh:
        """From a ``trimesh.Trimesh`` (or anything with ``vertices`` and ``faces``)."""
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces), tag)

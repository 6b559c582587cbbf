"""Rebuilding labelled KITTI frames as synthetic scenes, and comparing point densities.

Each labelled object becomes a box of its labelled size and pose (persons an
upright cylinder inscribed in their box, since a person fills little of it),
standing on a ground plane at the sensor height below the LiDAR; the scene is
then raycast with a chosen sensor. Comparing points inside each labelled box
in the real and the simulated scan shows how far the simulated density is
from reality, per object and range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adathresh.kitti.io import Calibration, KittiObjects, objects_to_boxes
from adathresh.types import Boxes3D
from sim.lidar import level_pose
from sim.lidar_data import Source
from sim.raycast.primitives import Primitives
from sim.scene import (
    BODY_SHAPES,
    GROUND_TAG,
    Scene,
    SceneConfig,
    body_parts,
    paint_reflectivity,
)
from sim.traffic import RoadGeometry

KITTI_SENSOR_HEIGHT_M = 1.73
"""Mounting height of KITTI's Velodyne (the dataset's setup; 1.75 m fitted on shared frames)."""

COUNTED_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram")
PERSON_TYPES = ("Pedestrian", "Person_sitting", "Cyclist")
PERSON_WIDTH_M = 0.31
"""Diameter of the upright cylinder that stands in for a person (a cyclist: the rider).

A standing adult's projected area is about 0.3 of the body surface area
(Fanger's projected-area factor; about 1.8 m^2 by DuBois), some 0.55 m^2,
or 0.31 m on average over 1.75 m of height: narrower than the labelled box,
which spans the swinging arms and legs."""

CLOTHING_REFLECTIVITY = (0.2, 0.6)
"""Range of the uniform draw of a person's reflectivity at 905 nm (textile dyes are
mostly transparent in the near infrared; an assumption, not a measurement)."""

REPLAY_SHAPES = {"Car": "car", "Van": "van", "Truck": "heavy", "Tram": "heavy"}
"""Body shape (:data:`sim.scene.BODY_SHAPES`) of each replayed vehicle type."""

_OPEN_GROUND = RoadGeometry(
    np.zeros(1), 400.0, np.array([200.0, -200.0]), ("none", "none"), -1000.0, 2000.0
)
"""An unmarked asphalt ground around the sensor (labels say nothing about the road)."""


COUNT_MARGIN_M = 0.1
"""Tolerance of :func:`points_in_boxes` around a box's sides and above its bottom face."""


def points_in_boxes(points, boxes: Boxes3D, margin_m: float = COUNT_MARGIN_M) -> np.ndarray:
    """Number of points on each box's object, shape (len(boxes),).

    A point counts when it lies within ``margin_m`` of the box's footprint,
    under its top, and more than ``margin_m`` above its bottom face. A
    simulated object's returns lie on its box's faces, where range noise puts
    half of them just outside; a real object's lie inside its label, drawn
    around them. The margin treats both alike, and raising the bottom keeps
    the ground returns around the object (which lie on the bottom face's
    plane) out of either count.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Points in the boxes' frame.
    boxes : Boxes3D
    margin_m : float
    """
    pts = np.asarray(points, dtype=np.float64)
    counts = np.zeros(len(boxes), dtype=np.int64)
    for i in range(len(boxes)):
        rel = pts - boxes.centers[i]
        c, s = np.cos(boxes.yaw[i]), np.sin(boxes.yaw[i])
        half = boxes.sizes[i] / 2
        inside = (
            (np.abs(c * rel[:, 0] + s * rel[:, 1]) <= half[0] + margin_m)
            & (np.abs(-s * rel[:, 0] + c * rel[:, 1]) <= half[1] + margin_m)
            & (rel[:, 2] > margin_m - half[2])
            & (rel[:, 2] <= half[2])
        )
        counts[i] = np.count_nonzero(inside)
    return counts


@dataclass(frozen=True)
class ReplayScene:
    """A labelled frame as a scene, with the sensor pose and the objects' boxes."""

    scene: Scene
    sensor_to_world: np.ndarray
    boxes: Boxes3D  # in the LiDAR frame, one per replayed object
    indices: np.ndarray  # index of each replayed object in the label file


def replay_scene(
    objects: KittiObjects,
    calib: Calibration,
    rng: np.random.Generator,
    sensor_height_m: float = KITTI_SENSOR_HEIGHT_M,
) -> ReplayScene:
    """The scene of one labelled frame (world = LiDAR frame lifted by the sensor height).

    ``rng`` draws each vehicle's paint (:func:`sim.scene.paint_reflectivity`)
    and each person's clothing (labels carry no colour).
    """
    keep = np.flatnonzero(np.isin(objects.type, COUNTED_TYPES))
    boxes = objects_to_boxes(objects.subset(keep), calib)
    lift = np.array([0.0, 0.0, sensor_height_m])
    person = np.isin(boxes.labels, PERSON_TYPES)
    rho = np.where(
        person,
        rng.uniform(*CLOTHING_REFLECTIVITY, len(boxes)),
        paint_reflectivity(rng, len(boxes)),
    )
    box_list, cylinders, ids, sources, tag_rho = [], [], [-1], [Source.GROUND], [0.0]

    def tag_of(i):
        ids.append(int(keep[i]))
        sources.append(Source.VEHICLE)
        tag_rho.append(rho[i])
        return len(ids) - 1

    for i in range(len(boxes)):
        center = boxes.centers[i] + lift
        length, width, height = boxes.sizes[i]
        bottom = center[2] - height / 2
        if person[i]:
            axis = (center[:2], (bottom, bottom + height), PERSON_WIDTH_M / 2)
            cylinders.append((*axis, tag_of(i)))
            continue
        shape = BODY_SHAPES[REPLAY_SHAPES.get(str(boxes.labels[i]), "box")]
        for (x, y, z), half, yaw in body_parts(center[:2], boxes.sizes[i], boxes.yaw[i], shape):
            box_list.append(((x, y, z + bottom), half, yaw, tag_of(i)))
    prims = Primitives.build(0.0, GROUND_TAG, box_list, cylinders)
    scene = Scene(
        prims,
        np.array(ids, np.int32),
        np.array(sources, np.uint8),
        np.array(tag_rho, np.float64),
        _OPEN_GROUND,
        SceneConfig(),
    )
    return ReplayScene(scene, level_pose(0.0, 0.0, sensor_height_m, 0.0), boxes, keep)


def density_rows(
    frame_id: str, objects: KittiObjects, calib: Calibration, real_xyz, sim_xyz
) -> list[dict]:
    """Per counted object: its type, range and points inside its box, real and simulated."""
    keep = np.flatnonzero(np.isin(objects.type, COUNTED_TYPES))
    boxes = objects_to_boxes(objects.subset(keep), calib)
    real = points_in_boxes(real_xyz, boxes)
    sim = points_in_boxes(sim_xyz, boxes)
    rng = np.hypot(boxes.centers[:, 0], boxes.centers[:, 1])
    return [
        {
            "frame": frame_id,
            "type": str(boxes.labels[i]),
            "range_m": round(float(rng[i]), 2),
            "real": int(real[i]),
            "sim": int(sim[i]),
        }
        for i in range(len(boxes))
    ]

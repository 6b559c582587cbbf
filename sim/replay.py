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
from sim.raycast.primitives import Primitives
from sim.scan import Source
from sim.scene import GROUND_TAG, Scene, SceneConfig
from sim.traffic import RoadGeometry

KITTI_SENSOR_HEIGHT_M = 1.73
"""Mounting height of KITTI's Velodyne (the dataset's setup; 1.75 m fitted on shared frames)."""

COUNTED_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram")
PERSON_TYPES = ("Pedestrian", "Person_sitting")
OBJECT_REFLECTIVITY = 0.4
"""Reflectivity given to every replayed object (labels carry no colour)."""

_OPEN_GROUND = RoadGeometry(
    np.zeros(1), 400.0, np.array([200.0, -200.0]), ("none", "none"), -1000.0, 2000.0
)
"""An unmarked asphalt ground around the sensor (labels say nothing about the road)."""


def points_in_boxes(points, boxes: Boxes3D) -> np.ndarray:
    """Number of points inside each box, shape (len(boxes),).

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Points in the boxes' frame.
    boxes : Boxes3D
    """
    pts = np.asarray(points, dtype=np.float64)
    counts = np.zeros(len(boxes), dtype=np.int64)
    for i in range(len(boxes)):
        rel = pts - boxes.centers[i]
        c, s = np.cos(boxes.yaw[i]), np.sin(boxes.yaw[i])
        local = np.column_stack(
            [c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]]
        )
        counts[i] = np.count_nonzero(np.all(np.abs(local) <= boxes.sizes[i] / 2, axis=1))
    return counts


@dataclass(frozen=True)
class ReplayScene:
    """A labelled frame as a scene, with the sensor pose and the objects' boxes."""

    scene: Scene
    sensor_to_world: np.ndarray
    boxes: Boxes3D  # in the LiDAR frame, one per replayed object
    indices: np.ndarray  # index of each replayed object in the label file


def replay_scene(
    objects: KittiObjects, calib: Calibration, sensor_height_m: float = KITTI_SENSOR_HEIGHT_M
) -> ReplayScene:
    """The scene of one labelled frame (world = LiDAR frame lifted by the sensor height)."""
    keep = np.flatnonzero(np.isin(objects.type, COUNTED_TYPES))
    boxes = objects_to_boxes(objects.subset(keep), calib)
    lift = np.array([0.0, 0.0, sensor_height_m])
    box_list, cylinders, ids, sources = [], [], [-1], [Source.GROUND]
    for i in range(len(boxes)):
        tag = len(ids)
        center = boxes.centers[i] + lift
        if boxes.labels[i] in PERSON_TYPES:
            radius = 0.5 * min(boxes.sizes[i, 0], boxes.sizes[i, 1])
            half_h = boxes.sizes[i, 2] / 2
            cylinders.append((center[:2], (center[2] - half_h, center[2] + half_h), radius, tag))
        else:
            box_list.append((center, boxes.sizes[i] / 2, boxes.yaw[i], tag))
        ids.append(int(keep[i]))
        sources.append(Source.VEHICLE)
    prims = Primitives.build(0.0, GROUND_TAG, box_list, cylinders)
    rho = np.r_[0.0, np.full(len(boxes), OBJECT_REFLECTIVITY)]
    scene = Scene(
        prims,
        np.array(ids, np.int32),
        np.array(sources, np.uint8),
        rho,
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

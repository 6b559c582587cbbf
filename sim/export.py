"""Writing simulated frames as a KITTI object dataset, with per-point ground truth.

Layout of a dataset root::

    velodyne/NNNNNN.bin   float32 x y z reflectance, in the export frame
    label_2/NNNNNN.txt    KITTI labels (rectified camera frame of a virtual KITTI camera)
    calib/NNNNNN.txt      P2, R0_rect, Tr_velo_to_cam (KITTI 2011_09_26 calibration)
    points/NNNNNN.npz     xyz_m, intensity, ring, sensor_id, source, object_id
    sources.json          source code -> name

The export frame plays the role of KITTI's Velodyne frame: for a single
roof sensor it is that sensor's frame; for a rig it is a virtual sensor at
the mean horizontal position of the sensors and the height of the highest
one, facing forward (so detectors trained on KITTI see the ground at about
minus the mounting height, as they expect).

Labels follow KITTI's rules: objects in the front camera's field of view
(``fov="front"``; ``fov="360"`` labels every object, those outside the image
with an empty 2D box and truncation 1), 2D boxes from projecting the 3D box
with P2, truncation from the part of the projected box outside the image,
occlusion from the fraction of the object's unoccluded rays that reach it
(>= 0.8: 0, >= 0.4: 1, otherwise 2), and objects no ray reaches as DontCare.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adathresh.kitti.camera import image_boxes, observation_angle
from adathresh.kitti.io import (
    KITTI_CALIB_2011_09_26,
    Calibration,
    KittiObjects,
    boxes_to_camera,
    format_labels,
    write_velodyne,
)
from adathresh.types import Boxes3D, InputError
from sim.lidar_data import PointCloud, sources_json

KITTI_CLASS = {
    "car": "Car",
    "van": "Van",
    "truck": "Truck",
    "bus": "Bus",
    "pedestrian": "Pedestrian",
    "cyclist": "Cyclist",
}
"""Simulated class -> KITTI type (KITTI has no bus class; 'Bus' is skipped by the devkit)."""

OCCLUSION_VISIBLE = (0.8, 0.4)
"""Visible-ray fractions at or above which occlusion is 0, then 1 (else 2)."""


@dataclass(frozen=True)
class ExportConfig:
    """How frames are labelled."""

    fov: str = "front"
    calib: Calibration = KITTI_CALIB_2011_09_26

    def __post_init__(self):
        if self.fov not in ("front", "360"):
            raise InputError(f"fov: must be 'front' or '360', got {self.fov!r}")


def occlusion_level(visible_fraction) -> np.ndarray:
    """KITTI occlusion level (0, 1, 2) from the visible-ray fraction, shape (n,)."""
    f = np.asarray(visible_fraction, dtype=np.float64)
    return np.where(f >= OCCLUSION_VISIBLE[0], 0, np.where(f >= OCCLUSION_VISIBLE[1], 1, 2))


def frame_labels(
    boxes: Boxes3D, hits, visible_fraction, config: ExportConfig = ExportConfig()
) -> KittiObjects:
    """KITTI labels for the objects of one frame.

    Parameters
    ----------
    boxes : Boxes3D
        Objects in the export frame, labels already KITTI types.
    hits : array_like of int, shape (n,)
        Returns on each object.
    visible_fraction : array_like, shape (n,)
        Returns / rays that would reach the object were nothing in the way.
    config : ExportConfig
    """
    hits = np.asarray(hits)
    dims, loc, ry = boxes_to_camera(boxes, config.calib)
    bbox, trunc = image_boxes(dims, loc, ry, config.calib.P2)
    in_view = (trunc < 1.0) & (bbox[:, 3] - bbox[:, 1] > 0)
    keep = in_view if config.fov == "front" else np.ones(len(boxes), bool)
    seen = hits > 0
    types = np.where(seen, boxes.labels, "DontCare")
    # KITTI writes DontCare with placeholder 3D fields.
    objects = KittiObjects(
        types,
        np.where(seen, np.round(trunc, 2), -1.0),
        np.where(seen, occlusion_level(visible_fraction), -1),
        np.where(seen, observation_angle(loc, ry), -10.0),
        np.where(in_view[:, None], bbox, 0.0),
        np.where(seen[:, None], dims, -1.0),
        np.where(seen[:, None], loc, -1000.0),
        np.where(seen, ry, -10.0),
    )
    return objects.subset(keep)


def write_points(path: Path, cloud: PointCloud) -> None:
    """The cloud's columns with their ground truth as an ``.npz`` (``points/NNNNNN.npz``).

    Uncompressed: zlib took 40 of a car frame's 74 ms of export to halve the
    file (340 instead of 687 kB for 30,000 points).
    """
    np.savez(path, **cloud.columns())


def write_frame(
    root: str | os.PathLike,
    frame_id: str,
    cloud: PointCloud,
    labels: KittiObjects | str,
    calib: Calibration | str = KITTI_CALIB_2011_09_26,
) -> None:
    """Write one frame; ``cloud`` must already be in the export frame.

    ``labels`` and ``calib`` may be given as file text, written verbatim.
    """
    root = Path(root)
    for sub in ("velodyne", "label_2", "calib", "points"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    scan = np.column_stack([cloud.xyz_m, cloud.intensity]).astype(np.float32)
    write_velodyne(root / "velodyne" / f"{frame_id}.bin", scan)
    label_text = labels if isinstance(labels, str) else format_labels(labels)
    (root / "label_2" / f"{frame_id}.txt").write_text(label_text)
    calib_text = calib if isinstance(calib, str) else calib.to_text()
    (root / "calib" / f"{frame_id}.txt").write_text(calib_text)
    write_points(root / "points" / f"{frame_id}.npz", cloud)
    sources = root / "sources.json"
    if not sources.exists():
        sources.write_text(sources_json())


def detection_labels(
    boxes: Boxes3D, config: ExportConfig = ExportConfig()
) -> tuple[KittiObjects, np.ndarray]:
    """KITTI result lines (16 fields, with scores) for detections of one frame.

    Detections outside the front camera's image are left out with
    ``fov="front"``, as KITTI's labels leave out such objects; truncation and
    occlusion are -1 (not estimated), as in KITTI result files.

    Parameters
    ----------
    boxes : Boxes3D
        Detections in the export frame, labels KITTI types, with scores.
    config : ExportConfig

    Returns
    -------
    objects : KittiObjects
        The detections written.
    written : ndarray of bool, shape (n,)
        Which of ``boxes`` they are.
    """
    if boxes.scores is None:
        raise InputError("detection_labels: boxes need scores")
    dims, loc, ry = boxes_to_camera(boxes, config.calib)
    bbox, trunc = image_boxes(dims, loc, ry, config.calib.P2)
    in_view = (trunc < 1.0) & (bbox[:, 3] - bbox[:, 1] > 0)
    objects = KittiObjects(
        boxes.labels,
        np.full(len(boxes), -1.0),
        np.full(len(boxes), -1),
        observation_angle(loc, ry),
        np.where(in_view[:, None], bbox, 0.0),
        dims,
        loc,
        ry,
        boxes.scores,
    )
    written = np.ones(len(boxes), bool) if config.fov == "360" else in_view
    return objects.subset(written), written

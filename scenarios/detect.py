"""Running the mock detector over an exported dataset: ``adathresh detect``.

The detector reads only what a real network would: ``velodyne/*.bin``
(x, y, z, reflectance in the export frame) and the rig's sensor poses. Its
output is one KITTI result file per frame (16 fields, with scores) that
``eval``, ``fit``, ``apply`` and ``curve`` read unchanged, and one side file,
``features.jsonl``, with each detection's features. When the dataset has
per-point ground truth (``points/*.npz``), the side file also gets, for
evaluation only, the ground-truth sources of each detection's points: they
are looked up *after* detection, through the detection's member points, and
never reach the detector.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from adathresh.atomic import write_tree_atomic
from adathresh.kitti.io import format_labels, frame_ids, read_velodyne
from adathresh.types import InputError
from sim.detector import FEATURES, DensityDetector, DetectorConfig
from sim.export import ExportConfig, detection_labels
from sim.lidar import rig_preset
from sim.lidar_data import SOURCE_NAMES, SensorPoints
from sim.streams import stream


def rig_sensor_poses(rig_name: str) -> np.ndarray:
    """Poses of a rig's sensors in its export (virtual Velodyne) frame, shape (k, 4, 4)."""
    rig = rig_preset(rig_name)
    to_export = np.linalg.inv(rig.export_to_vehicle)
    return np.stack([to_export @ pose for pose in rig.poses])


def point_column(points_file: Path, n_points: int, name: str) -> np.ndarray | None:
    """One per-point column of a frame's ``points/*.npz`` (``source``: ground truth, for
    evaluation only; ``sensor_id``: which of the rig's sensors saw the point, sensor data
    a ``.bin`` does not carry), or None without a points file."""
    if not points_file.is_file():
        return None
    with np.load(points_file) as data:
        column = data[name]
    if len(column) != n_points:
        raise InputError(
            f"{points_file}: {len(column)} points, but the scan has {n_points}: not the same frame"
        )
    return column


def scan_points(scan: np.ndarray, poses: np.ndarray, points_file: Path) -> SensorPoints:
    """A ``.bin`` scan as the detector takes it, with each point's sensor from the frame's
    points file when there is one (a rig's overlapping sensors count once each in a
    candidate's completeness: :func:`sim.detector.sensors_seeing`)."""
    points = SensorPoints.from_scan(scan, poses)
    sensor = point_column(points_file, len(scan), "sensor_id")
    if sensor is None:
        return points
    return SensorPoints(points.xyz_m, points.intensity, points.ring, sensor, points.sensor_to_frame)


def source_counts(source: np.ndarray, point_detection: np.ndarray, owner: np.ndarray) -> list[dict]:
    """Per detection, its points' count per ground-truth source name (a duplicate's are its
    owner's: :attr:`sim.detector.Detections.owner`)."""
    m = len(owner)
    member = point_detection >= 0
    table = np.zeros((m, len(SOURCE_NAMES)), np.int64)
    np.add.at(table, (point_detection[member], source[member]), 1)
    return [{SOURCE_NAMES[k]: int(v) for k, v in enumerate(row) if v} for row in table[owner]]


def detect_dataset(
    data_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: DetectorConfig,
    rig: str = "car_1x32",
    seed: int = 0,
    fov: str = "front",
    force: bool = False,
    progress=None,
    command_line: list[str] | None = None,
) -> dict:
    """Detect objects in every frame of a dataset and write the results (all or nothing,
    with a ``manifest.json`` of the detector configuration, rig, seed and view).

    Parameters
    ----------
    data_dir : path
        A dataset root with ``velodyne/`` (as ``adathresh scan`` writes it).
    out_dir : path
        Gets one ``NNNNNN.txt`` per frame and ``features.jsonl``.
    config : DetectorConfig
    rig : str
        The rig that recorded the data (its sensor poses; a rig preset name).
    seed : int
        Seed of the detector's noise; frame ``i`` draws from the stream
        ``("detector", i)`` of it.
    fov : {"front", "360"}
        Report detections in the front camera's view only (as the labels) or all.
    force : bool
        Replace a non-empty ``out_dir``.
    progress : callable, optional
        Wraps the frame iterator (a progress bar).

    Returns
    -------
    dict
        ``frames``, ``detections``, ``by_class`` (counts).
    """
    data_dir = Path(data_dir)
    velodyne = data_dir / "velodyne"
    if not velodyne.is_dir():
        raise InputError(f"{data_dir}: no velodyne/ directory (expected a dataset from 'scan')")
    ids = frame_ids(velodyne, ".bin")
    if not ids:
        raise InputError(f"{velodyne}: contains no scans (*.bin)")
    detector = DensityDetector(config)
    export = ExportConfig(fov=fov)
    poses = rig_sensor_poses(rig)
    summary = {"frames": 0, "detections": 0, "by_class": {}}

    def write(tmp: Path):
        from scenarios.manifest import config_to_dict, make_manifest, write_manifest

        parameters = {"data": str(data_dir), "config": config_to_dict(config), "rig": rig,
                      "fov": fov}  # fmt: skip
        write_manifest(tmp, make_manifest("detect", parameters, {"detector": seed}, command_line))
        with open(tmp / "features.jsonl", "w") as side:
            for index, fid in enumerate(progress(ids) if progress else ids):
                scan = read_velodyne(velodyne / f"{fid}.bin")
                points_file = data_dir / "points" / f"{fid}.npz"
                points = scan_points(scan, poses, points_file)
                dets = detector.detect(points, stream(seed, "detector", index))
                labels, written = detection_labels(dets.boxes, export)
                (tmp / f"{fid}.txt").write_text(format_labels(labels))
                sources = point_column(points_file, len(scan), "source")
                _write_features(side, fid, dets, written, sources)
                summary["frames"] += 1
                summary["detections"] += len(labels)
                for name in labels.type:
                    summary["by_class"][str(name)] = summary["by_class"].get(str(name), 0) + 1

    write_tree_atomic(Path(out_dir), write, force)
    return summary


def _write_features(side, fid: str, dets, written: np.ndarray, sources) -> None:
    """One JSON line per detection, also those outside the camera view (``line`` null)."""
    counts = None if sources is None else source_counts(sources, dets.point_detection, dets.owner)
    line = np.cumsum(written) - 1
    for i in range(len(dets)):
        row = {
            "frame": fid,
            "line": int(line[i]) if written[i] else None,
            "type": str(dets.boxes.labels[i]),
            "score": round(float(dets.boxes.scores[i]), 6),
            "center_m": [round(float(v), 4) for v in dets.boxes.centers[i]],
            "near_face_m": [round(float(v), 4) for v in dets.near_face_m[i]],
            **{
                name: round(float(v), 6) for name, v in zip(FEATURES, dets.features[i], strict=True)
            },
        }
        if counts is not None:
            row["sources"] = counts[i]
        side.write(json.dumps(row) + "\n")

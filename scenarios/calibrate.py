"""``adathresh calibrate``: simulate clear highway frames and fit the detector's scores.

The sample: ``frames`` frames of the ``highway-traffic`` situation on four
lanes with busy traffic, for each seed; every candidate the detector
classifies as a Car, with its distance from the sensor and whether its box
matches a labelled car at the evaluation's criterion (3D IoU >= 0.7).
:func:`sim.calibrate.fit_scores` then fits the score parameters. The result
is written as a detector configuration plus a provenance file (command,
seeds, target, fitted curve, per-bin true-positive statistics).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from adathresh.atomic import write_json_atomic
from adathresh.matching import iou_matrix
from adathresh.thresholds import QuadraticThreshold
from adathresh.types import Boxes3D, InputError
from scenarios.pipeline import EpisodeSpec, Pipeline
from sim.calibrate import CalibrationResult, CalibrationSample, fit_scores
from sim.detector import DensityDetector, DetectorConfig
from sim.lidar import rig_preset
from sim.scan import Source
from sim.streams import stream
from sim.traffic import BUSY_HIGHWAY

#: Traffic of the calibration runs: busy four-lane highway.
CALIBRATION_TRAFFIC = BUSY_HIGHWAY

#: 3D IoU at which a Car candidate counts as a true positive (KITTI's Car criterion).
TRUE_POSITIVE_IOU = 0.7


def collect_sample(
    rig: str,
    seeds,
    frames: int,
    config: DetectorConfig,
    weather: str = "clear",
    progress=None,
) -> CalibrationSample:
    """Car candidates of simulated frames with their distance and true-positive flag."""
    detector = DensityDetector(config)
    origin = rig_preset(rig).export_to_vehicle[:2, 3]
    features, distance, tp, ignored = [], [], [], []
    n_gt = 0
    runs = [
        Pipeline(
            EpisodeSpec(
                rig=rig,
                weather=weather,
                seed=s,
                duration_s=frames / 10,
                traffic=replace(CALIBRATION_TRAFFIC, duration_s=frames / 10),
            ),
            closed_loop=False,
        )
        for s in seeds
    ]
    total = sum(run.spec.frames for run in runs)

    def frames_of_all_runs():
        for run in runs:
            for frame in run.frames():
                yield frame, run.poses

    items = frames_of_all_runs()
    for frame, poses in progress(items, total=total) if progress else items:
        cand = detector.candidates(frame.cloud.observed(poses))
        car = cand.boxes.labels == "Car"
        if not car.any():
            continue
        boxes = cand.boxes.subset(car)
        labelled = _labelled(frame)
        gt = labelled.subset(labelled.labels == "Car")
        vans = labelled.subset(labelled.labels == "Van")
        n_gt += len(gt)
        features.append(cand.features[car])
        distance.append(np.hypot(*(boxes.centers[:, :2] - origin).T))
        tp.append(_best_matches(boxes, gt))
        ignored.append(_best_matches(boxes, vans))
    if not features:
        raise InputError("calibrate: the simulated frames gave no Car candidates")
    return CalibrationSample(
        np.concatenate(features),
        np.concatenate(distance),
        np.concatenate(tp),
        np.concatenate(ignored) & ~np.concatenate(tp),
        n_gt,
        total,
    )


def _labelled(frame) -> Boxes3D:
    """The frame's vehicles that the export labels (at least one return: not DontCare)."""
    returns = np.unique(frame.cloud.object_id[frame.cloud.source == int(Source.VEHICLE)])
    return frame.objects.subset(np.isin(frame.object_ids, returns))


def _best_matches(boxes: Boxes3D, gt: Boxes3D) -> np.ndarray:
    """Boxes that are some ground-truth box's best match at the Car criterion (one each)."""
    out = np.zeros(len(boxes), bool)
    if len(gt) and len(boxes):
        iou = iou_matrix(gt, boxes, "3d")
        best = iou.argmax(axis=1)
        out[best[iou[np.arange(len(gt)), best] >= TRUE_POSITIVE_IOU]] = True
    return out


def calibrate(
    rig: str,
    seeds,
    frames: int,
    target: QuadraticThreshold,
    base: DetectorConfig,
    seed: int = 0,
    progress=None,
    balance: str = "table1",
    iterations: int = 4000,
) -> tuple[DetectorConfig, CalibrationResult, CalibrationSample]:
    """Collect a sample and fit the score parameters; returns the calibrated configuration."""
    sample = collect_sample(rig, seeds, frames, base, progress=progress)
    rng = stream(seed, "calibration")
    result = fit_scores(sample, base.score, target, rng, balance=balance, iterations=iterations)
    return base.replace(score=result.score), result, sample


def write_calibration(
    path: str | os.PathLike,
    config: DetectorConfig,
    result: CalibrationResult,
    provenance: dict,
) -> Path:
    """Write the configuration and, beside it, ``<stem>.calibration.json`` with provenance."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a directory; give the configuration file's path")
    write_json_atomic(path, config.to_dict())
    side = path.with_name(f"{path.stem}.calibration.json")
    write_json_atomic(side, {**provenance, "result": result.to_dict()})
    return side

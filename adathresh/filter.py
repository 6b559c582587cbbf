"""The adaptive threshold filter: keep a detection when score >= thr(d)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from adathresh.thresholds import ThresholdModel
from adathresh.types import Boxes3D, InputError

DistanceMode = Literal["horizontal", "range"]


def box_distance_m(
    centers, reference=(0.0, 0.0, 0.0), mode: DistanceMode = "horizontal"
) -> np.ndarray:
    """Distance from the ego reference point to each box centre.

    Parameters
    ----------
    centers : array_like, shape (n, 3)
        Box centres in a z-up frame, metres.
    reference : array_like, shape (3,)
        The ego reference point in the same frame (the sensor origin for
        KITTI data, the vehicle reference point in simulation).
    mode : {"horizontal", "range"}
        ``horizontal`` ignores height (the paper's d); ``range`` is the 3D
        Euclidean distance.

    Returns
    -------
    ndarray, shape (n,)
        Distances in metres.
    """
    offset = np.asarray(centers, dtype=np.float64) - np.asarray(reference, dtype=np.float64)
    if offset.ndim != 2 or offset.shape[1] != 3:
        raise InputError(f"centers: expected shape (n, 3), got {np.shape(centers)}")
    if mode == "horizontal":
        return np.hypot(offset[:, 0], offset[:, 1])
    if mode == "range":
        return np.linalg.norm(offset, axis=1)
    raise InputError(f"mode: must be 'horizontal' or 'range', got {mode!r}")


def keep_mask(model: ThresholdModel, scores, distance_m, labels=None) -> np.ndarray:
    """Boolean mask of the detections that pass the filter.

    Parameters
    ----------
    model : ThresholdModel
        The threshold model.
    scores : array_like, shape (n,)
        Confidence scores in [0, 1].
    distance_m : array_like, shape (n,)
        Distances in metres (see :func:`box_distance_m`).
    labels : array_like of str, shape (n,), optional
        Class names, used by per-class models.

    Returns
    -------
    ndarray of bool, shape (n,)
        True where ``score >= model(distance)``.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape != np.shape(distance_m):
        raise InputError(
            f"scores: shape {scores.shape} does not match distance_m {np.shape(distance_m)}"
        )
    return scores >= model(distance_m, labels)


def filter_boxes(
    detections: Boxes3D,
    model: ThresholdModel,
    reference=(0.0, 0.0, 0.0),
    mode: DistanceMode = "horizontal",
) -> Boxes3D:
    """The detections that pass ``model``, as a new box set."""
    if detections.scores is None:
        raise InputError("detections: have no scores (ground truth cannot be filtered)")
    d = box_distance_m(detections.centers, reference, mode)
    return detections.subset(keep_mask(model, detections.scores, d, detections.labels))

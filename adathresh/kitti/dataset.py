"""Whole KITTI directories: loading with validation, filtering, and evaluation.

Distances are measured from the LiDAR origin in the LiDAR frame when a
calibration directory is given, otherwise in the camera frame's horizontal
plane, sqrt(x**2 + z**2) of the box centre; :func:`distance_frame` says which.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adathresh.atomic import write_tree_atomic
from adathresh.filter import DistanceMode, box_distance_m, keep_mask
from adathresh.kitti.eval import counts_by_difficulty, evaluate_ap
from adathresh.kitti.io import (
    KITTI_TYPES,
    Calibration,
    KittiObjects,
    frame_ids,
    objects_to_boxes,
    read_calib,
    read_labels,
)
from adathresh.metrics import DEFAULT_BINS_M, KITTI_MIN_IOU, match_dataset, rate_report
from adathresh.thresholds import ThresholdModel
from adathresh.types import InputError

Progress = Callable[[Iterable], Iterable]
"""Wraps an iterable to report progress (e.g. a progress bar); identity by default."""

DEFAULT_CLASSES = ("Car", "Pedestrian", "Cyclist")


def _identity(items: Iterable) -> Iterable:
    return items


def distance_frame(calib_dir, mode: DistanceMode = "horizontal") -> str:
    """Human-readable description of how distances are measured."""
    if calib_dir is None:
        if mode == "range":
            return "camera frame, 3D range: sqrt(x^2 + y^2 + z^2) of the box centre"
        return "camera frame, horizontal: sqrt(x^2 + z^2) of the box centre"
    what = "3D range" if mode == "range" else "horizontal distance"
    return f"LiDAR frame, {what} from the sensor (calibration from {calib_dir})"


def distance_record(calib_dir, mode: DistanceMode = "horizontal") -> dict:
    """How distances were measured, for a parameter file's provenance."""
    return {"frame": "camera" if calib_dir is None else "lidar", "mode": mode}


def _recorded_distances(provenance: dict) -> dict | None:
    if isinstance(provenance.get("distances"), dict):
        return provenance["distances"]
    text = provenance.get("distance_frame")  # files written before "distances" existed
    if isinstance(text, str) and text.split(" ", 1)[0] in ("LiDAR", "camera"):
        return {"frame": "lidar" if text.startswith("LiDAR") else "camera", "mode": None}
    return None


def check_distances(provenance: dict, calib_dir, mode: DistanceMode, source: str) -> None:
    """Refuse to use a fitted model with distances measured otherwise than in its fit.

    A curve fitted on LiDAR-frame distances and applied to camera-frame ones
    (or the reverse) is shifted by the camera's offset from the LiDAR, which
    silently changes what it keeps.

    Raises
    ------
    InputError
        Naming the file, how it was fitted and the option that fixes it.
    """
    recorded = _recorded_distances(provenance)
    if recorded is None:
        return
    if recorded.get("frame") == "lidar" and calib_dir is None:
        raise InputError(
            f"{source}: fitted on distances in the LiDAR frame (fit --calib); "
            "pass --calib DIR here too"
        )
    if recorded.get("frame") == "camera" and calib_dir is not None:
        raise InputError(
            f"{source}: fitted on distances in the camera frame (fit without --calib); "
            "drop --calib here, or fit again with it"
        )
    if recorded.get("mode") not in (None, mode):
        raise InputError(
            f"{source}: fitted on {recorded['mode']} distances; pass --distance {recorded['mode']}"
        )


def load_frames(
    directory,
    with_score: bool | None,
    ids: Sequence[str] | None = None,
    progress: Progress = _identity,
) -> dict[str, KittiObjects]:
    """Read the label files of a directory (or the given frame ids of it)."""
    directory = Path(directory)
    ids = frame_ids(directory) if ids is None else list(ids)
    if not ids:
        raise InputError(f"{directory}: contains no label files (*.txt)")
    return {fid: read_labels(directory / f"{fid}.txt", with_score) for fid in progress(ids)}


def unknown_types(frames: dict[str, KittiObjects]) -> dict[str, int]:
    """Object types not in :data:`~adathresh.kitti.io.KITTI_TYPES` (a typo such as
    ``Kar``), with how many objects carry each."""
    counts: dict[str, int] = {}
    for objects in frames.values():
        for name in objects.type[~np.isin(objects.type, KITTI_TYPES)].tolist():
            counts[name] = counts.get(name, 0) + 1
    return dict(sorted(counts.items()))


def load_calibrations(calib_dir, ids: Sequence[str]) -> dict[str, Calibration] | None:
    """Read ``calib_dir/<id>.txt`` for every frame (None when ``calib_dir`` is None)."""
    if calib_dir is None:
        return None
    calib_dir = Path(calib_dir)
    if not calib_dir.is_dir():
        raise InputError(f"{calib_dir}: not a directory")
    missing = [fid for fid in ids if not (calib_dir / f"{fid}.txt").is_file()]
    if missing:
        raise InputError(
            f"{calib_dir}: no calibration for frame(s) {', '.join(missing[:5])}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        )
    return {fid: read_calib(calib_dir / f"{fid}.txt") for fid in ids}


@dataclass(frozen=True)
class DetectionSet:
    """The detection files of a directory, with optional calibrations."""

    ids: list[str]
    det: dict[str, KittiObjects]
    calibs: dict[str, Calibration] | None
    calib_dir: str | None = None

    def calib(self, fid: str) -> Calibration | None:
        return None if self.calibs is None else self.calibs[fid]

    def scores_and_distances(
        self, classes: Sequence[str], mode: DistanceMode = "horizontal"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Scores and distances (metres) of all detections of ``classes``, each shape (n,)."""
        scores, dists = [], []
        for fid in self.ids:
            obj = self.det[fid]
            obj = obj.subset(np.isin(obj.type, list(classes)))
            scores.append(obj.score)
            dists.append(object_distances(obj, self.calib(fid), mode))
        if not sum(len(s) for s in scores):
            raise InputError(f"no detections of class {', '.join(classes)}")
        return np.concatenate(scores), np.concatenate(dists)


def load_detections(det_dir, calib_dir=None, progress: Progress = _identity) -> DetectionSet:
    """Read every detection file of ``det_dir`` (and the matching calibrations)."""
    ids = frame_ids(det_dir)
    frames = load_frames(det_dir, True, ids, progress)
    calibs = load_calibrations(calib_dir, ids)
    return DetectionSet(ids, frames, calibs, None if calib_dir is None else str(calib_dir))


def matching_ids(gt_dir, det_dir) -> list[str]:
    """The frame ids of two label directories, which must be the same."""
    gt_ids, det_ids = frame_ids(gt_dir), frame_ids(det_dir)
    if not gt_ids:
        raise InputError(f"{gt_dir}: contains no label files (*.txt)")
    if not det_ids:
        raise InputError(f"{det_dir}: contains no label files (*.txt)")
    if gt_ids != det_ids:
        only_gt = sorted(set(gt_ids) - set(det_ids))
        only_det = sorted(set(det_ids) - set(gt_ids))
        parts = []
        if only_gt:
            parts.append(f"{len(only_gt)} only in {gt_dir} (e.g. {', '.join(only_gt[:3])})")
        if only_det:
            parts.append(f"{len(only_det)} only in {det_dir} (e.g. {', '.join(only_det[:3])})")
        raise InputError(
            "frame ids differ between ground truth and detections: " + "; ".join(parts)
        )
    return gt_ids


def object_distances(
    objects: KittiObjects, calib: Calibration | None = None, mode: DistanceMode = "horizontal"
) -> np.ndarray:
    """Distance of each object's box centre, metres, shape (n,); NaN for DontCare."""
    real = objects.type != "DontCare"
    d = np.full(len(objects), np.nan)
    d[real] = box_distance_m(objects_to_boxes(objects.subset(real), calib).centers, mode=mode)
    return d


def filter_objects(
    objects: KittiObjects,
    model: ThresholdModel,
    calib: Calibration | None = None,
    mode: DistanceMode = "horizontal",
) -> KittiObjects:
    """The detections of one frame that pass ``model`` (DontCare entries are dropped)."""
    if objects.score is None:
        raise InputError("detections have no score column (16 fields expected)")
    real = objects.type != "DontCare"
    objects = objects.subset(real)
    d = object_distances(objects, calib, mode)
    return objects.subset(keep_mask(model, objects.score, d, objects.type))


def apply_directory(
    dets: DetectionSet,
    model: ThresholdModel,
    out_dir,
    force: bool = False,
    mode: DistanceMode = "horizontal",
    also_write: Callable[[Path], None] | None = None,
) -> dict:
    """Filter every detection file of a loaded directory (:func:`load_detections`) into ``out_dir``.

    Kept lines are copied byte for byte. Everything is read and checked before
    anything is written, and the output directory appears complete or not at
    all; ``also_write(tmp)`` adds files to it before it appears (the command
    line's ``manifest.json``).

    Returns
    -------
    dict
        ``n_frames``, ``n_in``, ``n_kept`` and ``distance_frame``.
    """
    kept = {fid: filter_objects(obj, model, dets.calib(fid), mode) for fid, obj in dets.det.items()}

    def write(tmp: Path):
        for fid, obj in kept.items():
            (tmp / f"{fid}.txt").write_text("".join(line + "\n" for line in obj.lines))
        if also_write is not None:
            also_write(tmp)

    write_tree_atomic(Path(out_dir), write, force)
    return {
        "n_frames": len(dets.ids),
        "n_in": sum(len(f) for f in dets.det.values()),
        "n_kept": sum(len(k) for k in kept.values()),
        "distance_frame": distance_frame(dets.calib_dir, mode),
    }


@dataclass(frozen=True)
class LabelledSet:
    """Ground truth and detections of the same frames, with optional calibrations."""

    ids: list[str]
    gt: dict[str, KittiObjects]
    det: dict[str, KittiObjects]
    calibs: dict[str, Calibration] | None
    calib_dir: str | None

    def calib(self, fid: str) -> Calibration | None:
        return None if self.calibs is None else self.calibs[fid]

    def filtered(self, model: ThresholdModel, mode: DistanceMode = "horizontal") -> LabelledSet:
        """The same set with only the detections that pass ``model``."""
        det = {f: filter_objects(o, model, self.calib(f), mode) for f, o in self.det.items()}
        return LabelledSet(self.ids, self.gt, det, self.calibs, self.calib_dir)

    def box_pairs(self, classes: Sequence[str]) -> list[tuple]:
        """Per frame, (ground truth, detections) of ``classes`` as Boxes3D."""
        wanted = list(classes)
        out = []
        for fid in self.ids:
            g, d = self.gt[fid], self.det[fid]
            out.append(
                (
                    objects_to_boxes(g.subset(np.isin(g.type, wanted)), self.calib(fid)),
                    objects_to_boxes(d.subset(np.isin(d.type, wanted)), self.calib(fid)),
                )
            )
        return out


def load_labelled_set(gt_dir, det_dir, calib_dir=None, progress: Progress = _identity):
    """Read a ground-truth and a detection directory of the same frames."""
    ids = matching_ids(gt_dir, det_dir)
    gt = load_frames(gt_dir, False, ids, progress)
    det = load_frames(det_dir, True, ids, progress)
    calibs = load_calibrations(calib_dir, ids)
    return LabelledSet(ids, gt, det, calibs, None if calib_dir is None else str(calib_dir))


def matching_description(match: str, iou: float | None, classes: Sequence[str]) -> dict:
    """How rates were matched, for reports."""
    if match == "center":
        return {"mode": "center", "iou": None, "max_center_m": 2.0}
    iou_text = (
        f"{iou:g}"
        if iou is not None
        else ", ".join(f"{c} {KITTI_MIN_IOU.get(c, 0.7):g}" for c in classes)
    )
    return {"mode": match, "iou": iou_text, "max_center_m": None}


def match_table(
    data: LabelledSet,
    classes: Sequence[str] = DEFAULT_CLASSES,
    match: str = "3d",
    iou: float | None = None,
    mode: DistanceMode = "horizontal",
    exclusive: bool = True,
):
    """The :class:`~adathresh.metrics.MatchTable` of a labelled set's evaluated classes."""
    return match_dataset(
        data.box_pairs(classes),
        mode=match,
        iou=iou,  # type: ignore[arg-type]
        distance_mode=mode,
        exclusive=exclusive,
    )


def devkit_rates(gt_frames, det_frames, classes: Sequence[str]) -> dict:
    """Recall and precision of the detections as given, as KITTI's devkit counts them.

    Per class and difficulty, 3D boxes at the class's official minimum overlap
    (:func:`adathresh.kitti.eval.counts_at_thresholds` with every detection
    kept): the counts behind the devkit's precision-recall curves, and so the
    recall and precision a paper reports next to its KITTI AP. Ground truth
    outside the difficulty (too small, occluded or truncated; a Van for Car)
    neither counts nor is blamed, unlike :func:`evaluate`'s ``overall``,
    which counts every labelled object.

    Returns
    -------
    dict
        ``{class: {difficulty: {"recall", "precision", "tp", "fp", "fn", "n_gt"}}}``;
        a rate is None where it has no denominator.
    """
    counts = counts_by_difficulty(gt_frames, det_frames, classes, "3d")
    return {
        cls: {
            difficulty: {
                "recall": c["tp"] / (c["tp"] + c["fn"]) if c["tp"] + c["fn"] else None,
                "precision": c["tp"] / (c["tp"] + c["fp"]) if c["tp"] + c["fp"] else None,
                **c,
            }
            for difficulty, c in by_difficulty.items()
        }
        for cls, by_difficulty in counts.items()
    }


def evaluate(
    data: LabelledSet,
    classes: Sequence[str] = DEFAULT_CLASSES,
    match: str = "3d",
    iou: float | None = None,
    bins_m: Sequence[float] = DEFAULT_BINS_M,
    mode: DistanceMode = "horizontal",
) -> dict:
    """KITTI AP and the paper's rates of a labelled set.

    Returns
    -------
    dict
        ``classes`` (AP per class, see :func:`adathresh.kitti.eval.evaluate_ap`),
        ``overall`` and ``by_distance`` (rates of the evaluated classes,
        DontCare excluded), ``by_class``, ``matching``, ``distance_frame`` and
        ``n_frames`` and ``not_evaluated`` (requested classes without ground
        truth, left out of the AP).

    Raises
    ------
    InputError
        When none of ``classes`` has ground truth: there is nothing to evaluate.
    """
    gt_types = {t for f in data.ids for t in data.gt[f].type.tolist()}
    if not set(classes) & gt_types:
        raise InputError(
            f"nothing to evaluate: the ground truth has no object of class {', '.join(classes)} "
            f"(it has {', '.join(sorted(gt_types - {'DontCare'})) or 'none'})"
        )
    gt_frames, det_frames = [data.gt[f] for f in data.ids], [data.det[f] for f in data.ids]
    ap = evaluate_ap(gt_frames, det_frames, classes)
    matching = matching_description(match, iou, classes)
    report = rate_report(
        match_table(data, classes, match, iou, mode), bins_m=bins_m, matching=matching
    ).to_dict()
    return {
        "classes": ap,
        "devkit_rates": devkit_rates(gt_frames, det_frames, [c for c in classes if c in gt_types]),
        "overall": report["overall"],
        "by_distance": report["by_distance"],
        "by_class": {c: r for c, r in report["by_class"].items() if c in set(classes)},
        "matching": matching,
        "distance_frame": distance_frame(data.calib_dir, mode),
        "n_frames": len(data.ids),
        "not_evaluated": [c for c in classes if c not in gt_types],
    }

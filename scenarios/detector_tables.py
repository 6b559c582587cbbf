"""The mock detector's acceptance tables: Table 1 per rig on held-out data, clutter per
scenario, and the six real KITTI frames.

    python -m scenarios.detector_tables -o docs/detector.json   # or: make docs-detector

Each goes the way a user goes, through the exported files: ``scan`` a dataset,
``detect`` on its ``velodyne/``, evaluate with ``adathresh eval``'s code.

* **Table 1** (the paper's, on our detector), per rig: KITTI's recording car
  (``car_1x64``, the paper's setting), the car rig and the bus rig, in the
  calibration's traffic (dense, city speed) on seeds the calibration did
  not use (:data:`HOLDOUT_SEEDS`, many short runs), Car, for single
  thresholds 0.3 / 0.5 / 0.7 and the paper preset: recall and precision as
  KITTI's devkit counts them at moderate difficulty (the paper's), the
  same with every labelled car counting, and KITTI 3D AP (moderate, R40).
* **Clutter**: per scenario, false positives per frame at single 0.5 and
  under the paper preset, split by the ground-truth source of the false
  detections' points (from ``features.jsonl``, looked up after detection),
  with their scores and distances, and the factor over clear weather.
* **Real KITTI**: the detector on ``shared/data/kitti_real`` (six HDL-64E
  training frames, when present): the devkit's rates at 0.3 and 0.5, and
  per labelled car the best box's class and overlaps.

The README quotes the record this writes (``docs/detector.json``) through
:mod:`scenarios.docs`; recomputing it takes minutes, so the test suite
checks the README against the record, and the record against the code only
in ``--full``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from adathresh.atomic import write_json_atomic
from adathresh.kitti.dataset import evaluate, load_labelled_set
from adathresh.kitti.io import objects_to_boxes, read_calib, read_labels, read_velodyne
from adathresh.matching import iou_matrix
from adathresh.thresholds import PAPER, ConstantThreshold
from scenarios.calibrate import CALIBRATION_TRAFFIC
from scenarios.detect import detect_dataset, rig_sensor_poses
from scenarios.formatting import significant
from scenarios.scan import ScanSpec, scan_dataset
from sim.detector import DensityDetector, default_config
from sim.lidar_data import SensorPoints
from sim.traffic import BUSY_HIGHWAY

HOLDOUT_SEEDS = tuple(range(100, 112))
"""Seeds of the Table 1 runs (the shipped calibration used 0-19)."""

TABLE1_FRAMES = 25
"""Frames per Table 1 run: many short runs see many distinct cars."""

TABLE1_RIGS = {"car_1x64": "KITTI's car (HDL-64E)", "car_1x32": "car (HDL-32E)",
               "bus_6x32": "bus (6 VLP-32C)"}  # fmt: skip

BUSY = BUSY_HIGHWAY
SINGLE_THRESHOLDS = (0.3, 0.5, 0.7)
"""The paper's single thresholds (Table 1's rows and its per-distance pattern)."""

FILTERS = {
    **{f"single {t:g}": ConstantThreshold(t) for t in SINGLE_THRESHOLDS},
    "paper": PAPER,
}
CLUTTER = {
    "clear highway": ("highway-traffic", "clear"),
    "dense roadside vegetation, empty road": ("empty-road", "vegetation-dense"),
    "fog 50 m": ("highway-traffic", "fog-50m"),
    "rain 25 mm/h": ("highway-traffic", "rain-25mmh"),
    "storm": ("highway-traffic", "storm"),
}


def _dataset(root: Path, scenario: str, weather: str, seed: int, frames: int, rig="car_1x32",
             traffic=BUSY) -> Path:  # fmt: skip
    data = root / f"{rig}-{scenario}-{weather}-{seed}-{frames}"
    if (data / "det").is_dir():
        return data
    spec = ScanSpec(
        scenario=scenario, rig=rig, frames=frames, seed=seed, weather=weather, traffic=traffic
    )
    scan_dataset(spec, data / "data", fov="front")
    detect_dataset(data / "data", data / "det", default_config(rig), rig=rig, seed=seed)
    return data


def _table1_dataset(root: Path, rig: str, seed: int, frames: int) -> Path:
    """One held-out run of ``rig`` in the calibration's traffic, clear air (scanned and
    detected once per ``root``)."""
    return _dataset(root, "highway-traffic", "clear", seed, frames, rig, CALIBRATION_TRAFFIC)


def table1(root: Path, rig: str, seeds=HOLDOUT_SEEDS, frames: int = TABLE1_FRAMES) -> list[dict]:
    """Per filter on held-out frames of ``rig``: recall and precision as the devkit counts
    them at moderate, with every labelled car counting, and 3D AP (moderate, R40)."""
    sets = [_table1_dataset(root, rig, s, frames) for s in seeds]
    labelled = [load_labelled_set(d / "data" / "label_2", d / "det") for d in sets]
    rows = []
    for name, model in FILTERS.items():
        totals = dict.fromkeys(("tp", "fp", "fn", "tp_gt", "n_gt", "n_det"), 0)
        ap = []
        for data in labelled:
            result = evaluate(data.filtered(model), ["Car"])
            devkit = result["devkit_rates"]["Car"]["moderate"]
            for key in ("tp", "fp", "fn"):
                totals[key] += devkit[key]
            for key in ("tp_gt", "n_gt", "n_det"):
                totals[key] += result["overall"][key]
            ap.append(result["classes"]["Car"]["3d"]["R40"]["moderate"])
        rows.append(
            {
                "filter": name,
                "recall": _ratio(totals["tp"], totals["tp"] + totals["fn"]),
                "precision": _ratio(totals["tp"], totals["tp"] + totals["fp"]),
                "recall_all_labelled": _ratio(totals["tp_gt"], totals["n_gt"]),
                "precision_all_labelled": _ratio(totals["tp_gt"], totals["n_det"]),
                "ap_3d_moderate_r40": float(np.mean(ap)),
                **totals,
            }
        )
    return rows


PATTERN_EDGES_M = tuple(range(0, 80, 10))
"""Distance bins of the per-distance pattern (the paper's 10 m bins)."""


def distance_pattern(
    root: Path, rig: str, seeds=HOLDOUT_SEEDS, frames: int = TABLE1_FRAMES
) -> list[dict]:
    """The paper's per-distance pattern on the Table 1 frames of ``rig``: per 10 m bin,
    the labelled cars and the Car detections scoring at least 0.3, 0.5 and 0.7 (every
    box, duplicates and clutter included, as the paper counts them: detections against
    ground truth, not matches), by horizontal distance from the sensor."""
    edges = np.asarray(PATTERN_EDGES_M, dtype=float)
    gt = np.zeros(len(edges) - 1, int)
    det = np.zeros((len(SINGLE_THRESHOLDS), len(edges) - 1), int)
    for s in seeds:
        data = _table1_dataset(root, rig, s, frames)
        scan = data / "data"
        labelled = load_labelled_set(scan / "label_2", data / "det", scan / "calib")
        for truth, boxes in labelled.box_pairs(["Car"]):
            gt += np.histogram(np.hypot(*truth.centers[:, :2].T), edges)[0]
            d = np.hypot(*boxes.centers[:, :2].T)
            for k, t in enumerate(SINGLE_THRESHOLDS):
                det[k] += np.histogram(d[boxes.scores >= t], edges)[0]
    return [
        {
            "from_m": int(edges[i]),
            "to_m": int(edges[i + 1]),
            "ground_truth": int(gt[i]),
            "detections": {f"{t:g}": int(det[k, i]) for k, t in enumerate(SINGLE_THRESHOLDS)},
        }
        for i in range(len(edges) - 1)
    ]


def _ratio(a: int, b: int) -> float | None:
    return a / b if b else None


def real_kitti(root: Path, rig: str = "car_1x64") -> dict | None:
    """The detector on real KITTI frames (``root`` with velodyne/, label_2/, calib/): the
    devkit's moderate rates at 0.3 and 0.5, and per labelled car what the best box is."""
    if not (root / "velodyne").is_dir():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        det_dir = Path(tmp) / "det"
        detect_dataset(root, det_dir, default_config(rig), rig=rig)
        data = load_labelled_set(root / "label_2", det_dir, root / "calib")
        rates = {
            name: evaluate(data.filtered(FILTERS[name]), ["Car"])["devkit_rates"]["Car"]
            for name in ("single 0.3", "single 0.5")
        }
    detector, poses = DensityDetector(default_config(rig)), rig_sensor_poses(rig)
    cars = []
    for fid in sorted(p.stem for p in (root / "velodyne").iterdir()):
        calib = read_calib(root / "calib" / f"{fid}.txt")
        labels = read_labels(root / "label_2" / f"{fid}.txt", with_score=False)
        labels = labels.subset(labels.type == "Car")
        if not len(labels):
            continue
        truth = objects_to_boxes(labels, calib)
        points = SensorPoints.from_scan(read_velodyne(root / "velodyne" / f"{fid}.bin"), poses)
        boxes = detector.candidates(points).boxes
        bev = iou_matrix(truth, boxes, "bev") if len(boxes) else np.zeros((len(truth), 1))
        full = iou_matrix(truth, boxes, "3d") if len(boxes) else np.zeros((len(truth), 1))
        for i in range(len(truth)):
            j = int(np.argmax(bev[i]))
            cars.append(
                {
                    "frame": fid,
                    "distance_m": float(np.hypot(*truth.centers[i, :2])),
                    "size_m": [round(float(v), 2) for v in truth.sizes[i]],
                    "height_px": float(labels.bbox[i, 3] - labels.bbox[i, 1]),
                    "occluded": int(labels.occluded[i]),
                    "best_box": str(boxes.labels[j]) if len(boxes) else None,
                    "best_box_size_m": [round(float(v), 2) for v in boxes.sizes[j]]
                    if len(boxes)
                    else None,
                    "bev_iou": float(bev[i, j]),
                    "iou_3d": float(full[i, j]),
                }
            )
    return {"rig": rig, "rates": rates, "cars": cars}


def _false_positives(data: Path, model) -> list[dict]:
    """Kept detections whose points are mostly not a vehicle's, with score and distance."""
    out = []
    for line in (data / "det" / "features.jsonl").open():
        row = json.loads(line)
        sources = row.get("sources") or {}
        if not sources or max(sources, key=sources.get) == "VEHICLE":
            continue
        d = float(np.hypot(*row["center_m"][:2]))
        if row["score"] >= float(model(np.array([d]))[0]):
            out.append({"source": max(sources, key=sources.get), "score": row["score"], "d": d})
    return out


def clutter(root: Path, frames: int, rig: str = "car_1x32") -> list[dict]:
    """False positives per frame by source at single 0.5 and the paper preset, per scenario,
    on ``rig``."""
    rows = []
    for name, (scenario, weather) in CLUTTER.items():
        data = _dataset(root, scenario, weather, HOLDOUT_SEEDS[0], frames, rig)
        row = {"scenario": name, "weather": weather, "frames": frames}
        for label, model in (("single 0.5", FILTERS["single 0.5"]), ("paper", PAPER)):
            fps = _false_positives(data, model)
            by_source: dict[str, int] = {}
            for fp in fps:
                by_source[fp["source"]] = by_source.get(fp["source"], 0) + 1
            row[label] = {
                "fp_per_frame": len(fps) / frames,
                "by_source": dict(sorted(by_source.items())),
                "score_median": float(np.median([f["score"] for f in fps])) if fps else None,
                "distance_median_m": float(np.median([f["d"] for f in fps])) if fps else None,
            }
        rows.append(row)
    clear = rows[0]["single 0.5"]["fp_per_frame"]
    for row in rows:
        fp = row["single 0.5"]["fp_per_frame"]
        row["factor_over_clear"] = fp / clear if clear else None
    return rows


def measure(kitti_real: Path | None = None) -> dict:
    """Every table, in a temporary directory."""
    from scenarios.manifest import code_version

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        return {
            "code_version": code_version(),
            "frames_per_run": TABLE1_FRAMES,
            "holdout_seeds": list(HOLDOUT_SEEDS),
            "traffic": "dense, city speed (the calibration's)",
            "table1": {rig: table1(root, rig) for rig in TABLE1_RIGS},
            "distance_pattern": {rig: distance_pattern(root, rig) for rig in TABLE1_RIGS},
            "clutter": {rig: clutter(root, CLUTTER_FRAMES, rig) for rig in CLUTTER_RIGS},
            "kitti_real": real_kitti(kitti_real) if kitti_real else None,
        }


CLUTTER_FRAMES = 100
"""Frames of each clutter run (one seed of busy highway per scenario and rig)."""

CLUTTER_RIGS = ("car_1x32", "bus_6x32")
"""The fleet's rigs the clutter table is measured on."""


def _cell(value, digits=3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def format_table1(record: dict) -> str:
    """Table 1 per rig: the devkit's moderate recall / precision, and the paper's."""
    from sim.score_fit import PAPER_TABLE1

    rigs = list(record["table1"])
    lines = [
        "| filter | " + " | ".join(TABLE1_RIGS.get(r, r) for r in rigs) + " | the paper's |",
        "|---|" + "---|" * (len(rigs) + 1),
    ]
    for k, name in enumerate(FILTERS):
        cells = []
        for rig in rigs:
            row = record["table1"][rig][k]
            cells.append(f"{_cell(row['recall'])} / {_cell(row['precision'])}")
        paper = PAPER_TABLE1["paper" if name == "paper" else float(name.split()[1])]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {paper[0]:.3f} / {paper[1]:.3f} |")
    return "\n".join(lines) + "\n"


def format_pattern(record: dict) -> str:
    """Per 10 m bin and rig: labelled cars, then Car detections at 0.3 / 0.5 / 0.7."""
    rigs = list(record.get("distance_pattern", {}))
    if not rigs:
        return "No per-distance pattern recorded yet: run `make docs-detector`.\n"
    head = " | ".join(f"{TABLE1_RIGS.get(r, r)}: cars; at 0.3 / 0.5 / 0.7" for r in rigs)
    lines = [f"| d [m] | {head} |", "|---|" + "---|" * len(rigs)]
    for i, row in enumerate(record["distance_pattern"][rigs[0]]):
        cells = []
        for rig in rigs:
            r = record["distance_pattern"][rig][i]
            counts = " / ".join(str(v) for v in r["detections"].values())
            cells.append(f"{r['ground_truth']}; {counts}")
        lines.append(f"| {row['from_m']}-{row['to_m']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_kitti_real(record: dict) -> str:
    """The real frames: rates, then one line per labelled car."""
    real = record.get("kitti_real")
    if not real:
        return "No real KITTI frames were at hand when this was recorded.\n"
    rates = real["rates"]
    head = ", ".join(
        f"{name}: recall {_cell(r['moderate']['recall'])}, precision "
        f"{_cell(r['moderate']['precision'])} ({r['moderate']['tp']} TP, "
        f"{r['moderate']['fp']} FP, {r['moderate']['fn']} missed)"
        for name, r in rates.items()
    )
    lines = [
        f"Six real KITTI frames, devkit at moderate, {head}.",
        "",
        "| frame | car at | size [m] | image height | best box | its size | BEV / 3D IoU |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in real["cars"]:
        size = " x ".join(f"{v:g}" for v in c["size_m"])
        box = " x ".join(f"{v:g}" for v in c["best_box_size_m"] or [])
        lines.append(
            f"| {c['frame']} | {c['distance_m']:.1f} m | {size} | {c['height_px']:.0f} px | "
            f"{c['best_box'] or '-'} | {box or '-'} | {c['bev_iou']:.2f} / {c['iou_3d']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def format_clutter(record: dict) -> str:
    """Per rig and scenario: false positives per frame at 0.5 and under the paper preset."""
    lines = [
        "| rig | scenario | FP/frame at 0.5 | x clear | sources at 0.5 | median score, distance |"
        " FP/frame, paper filter |",
        "|---|---|---|---|---|---|---|",
    ]
    for rig, rows in record["clutter"].items():
        for r in rows:
            s, p = r["single 0.5"], r["paper"]
            sources = ", ".join(f"{k} {v}" for k, v in s["by_source"].items()) or "-"
            where = (
                f"{s['score_median']:.2f}, {s['distance_median_m']:.0f} m"
                if s["score_median"] is not None
                else "-"
            )
            factor = _cell(r["factor_over_clear"], 1)
            if r["factor_over_clear"] is None and s["fp_per_frame"] > 0:
                factor = "inf (none in clear air)"
            lines.append(
                f"| {TABLE1_RIGS.get(rig, rig)} | {r['scenario']} | {s['fp_per_frame']:.3f} | "
                f"{factor} | {sources} | {where} | {p['fp_per_frame']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="docs/detector.json")
    parser.add_argument(
        "--kitti-real",
        type=Path,
        default=Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_real",
        help="real KITTI frames (velodyne/, label_2/, calib/; default: %(default)s)",
    )
    args = parser.parse_args(argv)
    record = measure(args.kitti_real if (args.kitti_real / "velodyne").is_dir() else None)
    write_json_atomic(args.output, significant(record))
    sys.stdout.write(
        format_table1(record) + "\n" + format_pattern(record) + "\n" + format_clutter(record)
        + "\n" + format_kitti_real(record)
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The mock detector's acceptance tables: Table 1 on held-out data, and clutter per scenario.

    python -m scenarios.detector_tables -o docs/detector.json   # or: make docs-detector

Both go the way a user goes, through the exported files: ``scan`` a dataset,
``detect`` on its ``velodyne/``, evaluate with ``adathresh eval``'s code.

* **Table 1** (the paper's, on our detector): clear busy-highway frames of
  seeds the calibration did not use (:data:`HOLDOUT_SEEDS`; the shipped
  calibration used 0-4), Car, 3D IoU 0.7, for single thresholds 0.3 / 0.5 /
  0.7 and the paper preset: recall, precision, trade-off |R - P| and KITTI
  3D AP (moderate, R40).
* **Clutter**: per scenario, false positives per frame at single 0.5 and
  under the paper preset, split by the ground-truth source of the false
  detections' points (from ``features.jsonl``, looked up after detection),
  with their scores and distances, and the factor over clear weather.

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

from adathresh.kitti.dataset import evaluate, load_labelled_set
from adathresh.thresholds import PAPER, ConstantThreshold
from scenarios.detect import detect_dataset
from scenarios.scan import ScanSpec, scan_dataset
from sim.detector import default_config
from sim.traffic import BUSY_HIGHWAY

HOLDOUT_SEEDS = (100, 101, 102)
BUSY = BUSY_HIGHWAY
FILTERS = {
    "single 0.3": ConstantThreshold(0.3),
    "single 0.5": ConstantThreshold(0.5),
    "single 0.7": ConstantThreshold(0.7),
    "paper": PAPER,
}
CLUTTER = {
    "clear highway": ("highway-traffic", "clear"),
    "dense roadside vegetation, empty road": ("empty-road", "vegetation-dense"),
    "fog 50 m": ("highway-traffic", "fog-50m"),
    "rain 25 mm/h": ("highway-traffic", "rain-25mmh"),
    "storm": ("highway-traffic", "storm"),
}


def _dataset(root: Path, scenario: str, weather: str, seed: int, frames: int) -> Path:
    data = root / f"{scenario}-{weather}-{seed}"
    if (data / "det").is_dir():  # made already (Table 1's first run is clutter's clear baseline)
        return data
    spec = ScanSpec(scenario=scenario, frames=frames, seed=seed, weather=weather, traffic=BUSY)
    scan_dataset(spec, data / "data", fov="front")
    detect_dataset(data / "data", data / "det", default_config("car_1x32"), seed=seed, fov="front")
    return data


def table1(root: Path, frames: int) -> list[dict]:
    """Recall, precision, trade-off and 3D AP (moderate, R40) per filter on held-out frames."""
    sets = [_dataset(root, "highway-traffic", "clear", s, frames) for s in HOLDOUT_SEEDS]
    rows = []
    for name, model in FILTERS.items():
        tp = n_gt = n_det = 0
        ap = []
        for data in sets:
            labelled = load_labelled_set(data / "data" / "label_2", data / "det").filtered(model)
            result = evaluate(labelled, ["Car"])
            o = result["overall"]
            tp, n_gt, n_det = tp + o["tp_gt"], n_gt + o["n_gt"], n_det + o["n_det"]
            ap.append(result["classes"]["Car"]["3d"]["R40"]["moderate"])
        recall = tp / n_gt if n_gt else None
        precision = tp / n_det if n_det else None
        rows.append(
            {
                "filter": name,
                "recall": recall,
                "precision": precision,
                "tradeoff": abs(recall - precision) if recall is not None and precision else None,
                "ap_3d_moderate_r40": float(np.mean(ap)),
                "n_gt": n_gt,
                "n_det": n_det,
            }
        )
    return rows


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


def clutter(root: Path, frames: int) -> list[dict]:
    """False positives per frame by source at single 0.5 and the paper preset, per scenario."""
    rows = []
    for name, (scenario, weather) in CLUTTER.items():
        data = _dataset(root, scenario, weather, HOLDOUT_SEEDS[0], frames)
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


def measure(frames: int = 100) -> dict:
    """Both tables, in a temporary directory."""
    from scenarios.manifest import code_version

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        return {
            "code_version": code_version(),
            "frames_per_run": frames,
            "holdout_seeds": list(HOLDOUT_SEEDS),
            "table1": table1(root, frames),
            "clutter": clutter(root, frames),
        }


def _cell(value, digits=3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def format_table1(record: dict) -> str:
    lines = [
        "| filter | Recall | Precision | Trade-off | 3D AP (moderate, R40) |",
        "|---|---|---|---|---|",
    ]
    for r in record["table1"]:
        lines.append(
            f"| {r['filter']} | {_cell(r['recall'])} | {_cell(r['precision'])} | "
            f"{_cell(r['tradeoff'])} | {_cell(r['ap_3d_moderate_r40'], 2)} |"
        )
    return "\n".join(lines) + "\n"


def format_clutter(record: dict) -> str:
    lines = [
        "| scenario | FP/frame at 0.5 | x clear | sources at 0.5 | median score, distance |"
        " FP/frame, paper filter |",
        "|---|---|---|---|---|---|",
    ]
    for r in record["clutter"]:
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
            f"| {r['scenario']} | {s['fp_per_frame']:.3f} | {factor} | "
            f"{sources} | {where} | {p['fp_per_frame']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames per run (default 100)")
    parser.add_argument("-o", "--output", default="docs/detector.json")
    args = parser.parse_args(argv)
    record = measure(args.frames)
    Path(args.output).write_text(json.dumps(record, indent=2) + "\n")
    sys.stdout.write(format_table1(record) + "\n" + format_clutter(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())

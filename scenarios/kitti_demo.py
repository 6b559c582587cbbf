"""The built-in default job (until the closed loop lands): the paper's Table 1 on synthetic data.

Generates a labelled KITTI-format detection set (:mod:`adathresh.synthetic`),
fits the adaptive threshold with the paper's procedure and with a
ground-truth objective, evaluates single thresholds 0.3 / 0.5 / 0.7 against
the adaptive ones, and writes the comparison, the parameter files and the
threshold plot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adathresh.atomic import write_json_atomic, write_tree_atomic
from adathresh.fit import Objective, PreselectRule, bin_statistics, fit_paper, fit_to_ground_truth
from adathresh.kitti.dataset import (
    evaluate,
    load_detections,
    load_labelled_set,
    match_table,
)
from adathresh.params import save_model
from adathresh.plots import plot_threshold_curves
from adathresh.synthetic import SyntheticConfig, generate, write_dataset
from adathresh.thresholds import PAPER, ConstantThreshold
from scenarios.formatting import decimal, table

CLASSES = ("Car",)


def run_demo(
    out_dir,
    n_frames: int = 300,
    seed: int = 0,
    progress=None,
    force: bool = False,
    command_line: list[str] | None = None,
) -> dict:
    """Run the demo into ``out_dir`` (all or nothing, with its ``manifest.json``) and return
    the table, rows and files."""
    from scenarios.manifest import make_manifest, write_manifest

    out = Path(out_dir)
    rng_data, rng_fit = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    result: dict = {}

    def write(tmp: Path) -> None:
        result.update(_demo(tmp, n_frames, seed, rng_data, rng_fit, progress))
        manifest = make_manifest("kitti-demo", {"frames": n_frames}, {"demo": seed}, command_line)
        write_manifest(tmp, manifest)

    write_tree_atomic(out, write, force)
    files = {name: out / rel for name, rel in result.pop("files").items()}
    return {**result, "files": files}


def _demo(root: Path, n_frames: int, seed: int, rng_data, rng_fit, progress) -> dict:
    """The demo's work, written under ``root``; file paths are returned relative to it."""
    gt, det = generate(SyntheticConfig(n_frames=n_frames), rng_data)
    data_dir = write_dataset(root / "data", gt, det)
    paths = {k: data_dir / k for k in ("label_2", "det", "calib")}

    dets = load_detections(paths["det"], paths["calib"])
    scores, dists = dets.scores_and_distances(CLASSES)
    paper_fit = fit_paper(scores, dists)
    data = load_labelled_set(paths["label_2"], paths["det"], paths["calib"])
    gt_fit = fit_to_ground_truth(
        match_table(data, CLASSES, exclusive=False), Objective("tradeoff"), rng=rng_fit
    )
    save_model(root / "params_paper_fit.json", paper_fit.model, {"fit": paper_fit.to_dict()})
    save_model(root / "params_gt_fit.json", gt_fit.model, {"fit": gt_fit.to_dict()})
    files = {
        "dataset": "data",
        "paper-procedure parameters": "params_paper_fit.json",
        "ground-truth-fit parameters": "params_gt_fit.json",
    }
    settings = [
        ("single 0.3", ConstantThreshold(0.3)),
        ("single 0.5", ConstantThreshold(0.5)),
        ("single 0.7", ConstantThreshold(0.7)),
        ("adaptive, paper preset", PAPER),
        ("adaptive, paper procedure fit", paper_fit.model),
        ("adaptive, ground-truth fit (trade-off)", gt_fit.model),
    ]
    rows, records = [], []
    for name, model in (progress or (lambda x: x))(settings):
        result = evaluate(data.filtered(model), CLASSES)
        o, ap = result["overall"], result["classes"]["Car"]["3d"]
        records.append(
            {
                "setting": name,
                **o,
                "ap_3d_moderate_R11": ap["R11"]["moderate"],
                "ap_3d_moderate_R40": ap["R40"]["moderate"],
            }
        )
        rows.append(
            [
                name,
                decimal(o["recall"]),
                decimal(o["precision"]),
                decimal(o["tradeoff"]),
                decimal(ap["R11"]["moderate"], 2),
                decimal(ap["R40"]["moderate"], 2),
            ]
        )
    text = table(
        ["Car, synthetic", "Recall", "Precision", "Trade-off", "3D AP mod. R11", "3D AP mod. R40"],
        rows,
    )
    keep = PreselectRule().mask(scores, dists)
    plot_threshold_curves(
        {
            "single 0.5": ConstantThreshold(0.5),
            "paper preset": PAPER,
            "paper procedure fit": paper_fit.model,
            "ground-truth fit": gt_fit.model,
        },
        root / "curve.png",
        bin_statistics(scores[keep], dists[keep]),
        (dists, scores),
        title=f"Synthetic Car detections ({n_frames} frames, seed {seed})",
        distances="LiDAR frame, horizontal distance from the sensor",
    )
    files["threshold plot"] = "curve.png"
    write_json_atomic(root / "results.json", {"seed": seed, "n_frames": n_frames, "rows": records})
    files["results"] = "results.json"
    note = (
        "Synthetic detections (adathresh.synthetic); rates matched by 3D IoU >= 0.7, "
        "distances in the LiDAR frame. Paper, PointPillars on KITTI: 0.5 -> R 0.807 / "
        "P 0.847, adaptive -> R 0.786 / P 0.813."
    )
    return {"table": text, "rows": records, "files": files, "note": note}

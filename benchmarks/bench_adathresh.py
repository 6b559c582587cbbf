"""adathresh: filtering 10 million detections, and a 4,000-frame KITTI evaluation."""

from __future__ import annotations

import time

import numpy as np

from adathresh.filter import keep_mask
from adathresh.kitti.eval import evaluate_ap
from adathresh.synthetic import SyntheticConfig, generate
from adathresh.thresholds import PAPER, PerClassThreshold
from benchmarks.harness import best_time_s, result


def bench_filter(n: int = 10_000_000) -> list[dict]:
    rng = np.random.default_rng(0)
    scores, d = rng.random(n), rng.uniform(0, 80, n)
    labels = rng.choice(np.array(["Car", "Pedestrian", "Cyclist"]), n)
    plain = best_time_s(lambda: scores >= 0.5, repeat=3)
    paper = best_time_s(lambda: keep_mask(PAPER, scores, d), repeat=3)
    per_class = PerClassThreshold({"Pedestrian": PAPER}, PAPER)
    classes = best_time_s(lambda: keep_mask(per_class, scores, d, labels), repeat=3)
    return [
        result("filter_paper_10M", paper, "single threshold comparison, 10M", plain, n=n),
        result("filter_per_class_10M", classes, "single threshold comparison, 10M", plain, n=n),
    ]


def bench_kitti_eval(n_frames: int = 4000) -> list[dict]:
    config = SyntheticConfig(
        n_frames=n_frames, cars_per_frame=7.0, pedestrians_per_frame=1.5, clutter_per_frame=2.5
    )
    gt, det = generate(config, np.random.default_rng(1))
    n_boxes = sum(len(g) for g in gt) + sum(len(d) for d in det)
    start = time.perf_counter()
    evaluate_ap(gt[:400], det[:400])
    small = time.perf_counter() - start
    start = time.perf_counter()
    evaluate_ap(gt, det)
    full = time.perf_counter() - start
    return [
        result(
            "kitti_eval_4000_frames",
            full,
            "same evaluation on 400 frames",
            small,
            n_frames=n_frames,
            boxes_per_frame=n_boxes / n_frames,
        )
    ]


def run() -> list[dict]:
    return bench_filter() + bench_kitti_eval()

"""``adathresh scan``'s export of one frame, against the export path it replaced.

The reference is the export as it was until 2026-12-22 (commit 00a17d2),
kept here: occlusion labels from a full shading pass of every labelled
object cast alone (:func:`reference_visible_fraction`), and the points'
ground truth written with zlib (:func:`reference_write_points`). Both paths
write the same labels; the reference's ``points/*.npz`` is half the size.

* ``scan_export_{rig}``: :func:`scenarios.scan.export_sweep` of a busy
  highway frame (median over frames 10-29 of one scan, written to a
  temporary folder), against the reference path on the same frames.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np

from benchmarks.bench_raycast import one_cpu
from benchmarks.harness import result
from scenarios.pipeline import Pipeline, SensedFrame
from scenarios.scan import ScanSpec, export_sweep
from sim.export import ExportConfig
from sim.lidar import Rig
from sim.lidar_data import PointCloud
from sim.render import sweep_hits
from sim.scene import Scene, isolate
from sim.traffic import BUSY_HIGHWAY


def reference_visible_fraction(
    scene: Scene, rig: Rig, vehicle_to_world: np.ndarray, object_ids, backend: str = "auto"
) -> np.ndarray:
    """:func:`sim.render.visible_fraction` as it was: shaded sweeps, every object cast alone."""
    poses = [vehicle_to_world @ p for p in rig.poses]

    def first_objects(s: Scene, sensor, pose) -> np.ndarray:
        return s.tag_object_id[sweep_hits(s, sensor, pose, backend).tag]

    first = np.concatenate(
        [first_objects(scene, s, p) for s, p in zip(rig.sensors, poses, strict=True)]
    )
    reached = dict(zip(*np.unique(first, return_counts=True), strict=True))
    out = np.zeros(len(object_ids))
    for i, oid in enumerate(object_ids):
        alone = replace(scene, primitives=isolate(scene.primitives, scene.tag_object_id, oid))
        free = sum(
            int(np.count_nonzero(first_objects(alone, s, p) == oid))
            for s, p in zip(rig.sensors, poses, strict=True)
        )
        out[i] = min(1.0, reached.get(oid, 0) / free) if free else 0.0
    return out


def reference_write_points(path: Path, cloud: PointCloud) -> None:
    """:func:`sim.export.write_points` as it was: compressed."""
    np.savez_compressed(path, **cloud.columns())


def _median_export_s(sweeps: list[SensedFrame], rig: Rig, root: Path) -> float:
    export = ExportConfig()
    export_sweep(root, sweeps[0], rig, export)  # warm up
    times = []
    for sweep in sweeps:
        start = time.perf_counter()
        export_sweep(root, sweep, rig, export)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_export(rig_name: str) -> dict:
    spec = ScanSpec(scenario="highway-traffic", rig=rig_name, frames=30, traffic=BUSY_HIGHWAY)
    pipeline = Pipeline(spec.episode(), closed_loop=False)
    sweeps = list(pipeline.sweeps())[10:]
    with one_cpu(), tempfile.TemporaryDirectory() as tmp:
        new = _median_export_s(sweeps, pipeline.rig, Path(tmp) / "new")
        with (
            mock.patch("scenarios.scan.visible_fraction", reference_visible_fraction),
            mock.patch("sim.export.write_points", reference_write_points),
        ):
            old = _median_export_s(sweeps, pipeline.rig, Path(tmp) / "old")
    return result(
        f"scan_export_{rig_name}",
        new,
        "the export path until 2026-12-22 (shaded occlusion casts, compressed points)",
        old,
        objects=float(np.mean([len(s.object_ids) for s in sweeps])),
        points=float(np.mean([len(s.cloud) for s in sweeps])),
    )


def run() -> list[dict]:
    return [bench_export("car_1x32"), bench_export("bus_6x32")]

"""Fidelity against real data: replay labelled KITTI frames in simulation, compare densities."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from adathresh.atomic import write_tree_atomic
from adathresh.kitti.io import frame_ids, read_calib, read_labels, read_velodyne
from adathresh.types import InputError
from scenarios.formatting import table
from scenarios.manifest import make_manifest, write_manifest
from sim.export import write_frame
from sim.kitti_scenes import density_rows, replay_scene
from sim.lidar import sensor_preset
from sim.render import render_sweep


def replay_dataset(
    kitti_root: str | os.PathLike,
    sensor_name: str,
    out_dir: str | os.PathLike,
    seed: int = 0,
    force: bool = False,
    progress=None,
    command_line: list[str] | None = None,
) -> dict:
    """Raycast every labelled frame of ``kitti_root`` (label_2/ and calib/) into ``out_dir``.

    Frames keep their ids; labels and calibration are copied verbatim. The
    output's ``manifest.json`` records the source directory, the frames, the
    sensor and the seed.
    """
    root = Path(kitti_root)
    sensor = sensor_preset(sensor_name)
    ids = frame_ids(root / "label_2") if (root / "label_2").is_dir() else []
    if not ids:
        raise InputError(f"{root}/label_2: contains no label files (*.txt)")
    missing = [f for f in ids if not (root / "calib" / f"{f}.txt").is_file()]
    if missing:
        raise InputError(f"{root}/calib: no calibration for frame(s) {', '.join(missing[:5])}")
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(ids))]
    summary = {"frames": 0, "points": 0}
    manifest = make_manifest(
        "replay-kitti",
        {"kitti": str(root.resolve()), "sensor": sensor_name, "frames": ids},
        {"seed": int(seed)},
        command_line,
    )

    def write(tmp: Path):
        write_manifest(tmp, manifest)
        for fid, rng in (progress or (lambda x: x))(list(zip(ids, rngs, strict=True))):
            label_path, calib_path = root / "label_2" / f"{fid}.txt", root / "calib" / f"{fid}.txt"
            objects, calib = read_labels(label_path, with_score=False), read_calib(calib_path)
            paint_rng, sensor_rng = rng.spawn(2)
            replay = replay_scene(objects, calib, paint_rng)
            image = render_sweep(replay.scene, sensor, replay.sensor_to_world, sensor_rng)
            cloud = image.to_points()
            write_frame(tmp, fid, cloud, label_path.read_text(), calib_path.read_text())
            summary["frames"] += 1
            summary["points"] += len(cloud)

    write_tree_atomic(Path(out_dir), write, force)
    return summary


def density_table(kitti_root: str | os.PathLike, sim_root: str | os.PathLike) -> list[dict]:
    """Points inside each labelled box, real vs simulated, for the frames both have.

    ``sim_root`` must be a replay of ``kitti_root`` (its labels are copies of
    the real ones, frame by frame); anything else is an error, not a table
    of zeros. Each row holds ``frame``, ``type``, ``range_m``, ``real``,
    ``sim`` and ``ratio`` (sim / real, None without real points).
    """
    kitti, sim = Path(kitti_root), Path(sim_root)
    ids = [
        f
        for f in frame_ids(sim / "velodyne", ".bin")
        if (kitti / "velodyne" / f"{f}.bin").is_file()
    ]
    if not ids:
        raise InputError(f"{kitti}/velodyne and {sim}/velodyne have no frame in common")
    rows = []
    for fid in ids:
        label_path = kitti / "label_2" / f"{fid}.txt"
        replayed = sim / "label_2" / f"{fid}.txt"
        if not replayed.is_file() or replayed.read_bytes() != label_path.read_bytes():
            raise InputError(
                f"{sim}: not a replay of {kitti} (frame {fid}: its label_2 file differs from "
                f"{label_path}); make one with `adathresh replay-kitti --kitti {kitti}`"
            )
        objects = read_labels(label_path, with_score=False)
        calib = read_calib(kitti / "calib" / f"{fid}.txt")
        real = read_velodyne(kitti / "velodyne" / f"{fid}.bin")[:, :3]
        simulated = read_velodyne(sim / "velodyne" / f"{fid}.bin")[:, :3]
        rows += density_rows(fid, objects, calib, real, simulated)
    for r in rows:
        r["ratio"] = round(r["sim"] / r["real"], 4) if r["real"] else None
    return sorted(rows, key=lambda r: (r["type"], r["range_m"]))


def format_density(rows: list[dict]) -> str:
    """The density comparison as a table, with the sim/real ratio."""
    body = [
        [
            r["frame"],
            r["type"],
            f"{r['range_m']:.1f}",
            r["real"],
            r["sim"],
            "-" if r["ratio"] is None else f"{r['ratio']:.2f}",
        ]
        for r in rows
    ]
    return table(["frame", "type", "range [m]", "real", "sim", "sim/real"], body, "llrrrr")

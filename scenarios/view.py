"""Bird's-eye views of exported frames: points coloured by source, ground-truth boxes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from adathresh.kitti.io import objects_to_boxes, read_calib, read_labels
from adathresh.matching import bev_corners
from adathresh.plots import pyplot, save_figure
from adathresh.types import InputError
from sim.scan import SOURCE_NAMES

SOURCE_COLORS = {
    "NONE": "0.7",
    "GROUND": "0.55",
    "VEHICLE": "tab:blue",
    "VEGETATION": "tab:green",
    "STRUCTURE": "tab:brown",
    "FOG": "tab:purple",
    "RAIN": "tab:cyan",
    "SNOW": "tab:pink",
    "NOISE": "tab:red",
}


def load_frame_points(root: Path, frame_id: str) -> dict:
    """The arrays of ``points/<frame_id>.npz``."""
    path = root / "points" / f"{frame_id}.npz"
    if not path.is_file():
        raise InputError(f"{path}: no such frame (run `adathresh scan` first)")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def plot_bev(ax, points: dict, boxes=None, extent_m: float = 60.0, title: str = ""):
    """Draw points (by source) and box footprints on a matplotlib axis."""
    for code in np.unique(points["source"]):
        name = SOURCE_NAMES[int(code)]
        sel = points["source"] == code
        xy = points["xyz_m"][sel]
        ax.scatter(
            xy[:, 0],
            xy[:, 1],
            s=0.5 if name == "GROUND" else 1.5,
            color=SOURCE_COLORS[name],
            label=f"{name} ({sel.sum()})",
            linewidths=0,
        )
    if boxes is not None and len(boxes):
        corners = bev_corners(boxes.centers[:, :2], boxes.sizes[:, :2], boxes.yaw)
        for c, label in zip(corners, boxes.labels, strict=True):
            loop = np.vstack([c, c[:1]])
            ax.plot(loop[:, 0], loop[:, 1], color="k", lw=0.8)
            ax.text(
                c[:, 0].mean(), c[:, 1].max() + 0.5, label, fontsize=6, ha="center", clip_on=True
            )
    ax.set_xlim(-extent_m, extent_m)
    ax.set_ylim(-extent_m, extent_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=6, markerscale=6)


def view_frame(
    root: str | os.PathLike, frame_id: str, output: str | os.PathLike, extent_m: float = 60.0
) -> Path:
    """Write a bird's-eye PNG of one exported frame."""
    root = Path(root)
    points = load_frame_points(root, frame_id)
    labels = read_labels(root / "label_2" / f"{frame_id}.txt", with_score=False)
    labels = labels.subset(labels.type != "DontCare")
    boxes = objects_to_boxes(labels, read_calib(root / "calib" / f"{frame_id}.txt"))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 8))
    plot_bev(ax, points, boxes, extent_m, f"{root.name} frame {frame_id}")
    return save_figure(fig, output)

"""Bird's-eye views of exported frames: points coloured by source, ground-truth boxes, the ego.

The view is centred on the export frame's origin (the virtual sensor, see
:mod:`sim.export`) and by default wide enough to show every labelled object
of the frame with a margin (:func:`view_extent_m`). Ground returns are drawn
small and pale underneath, everything else larger on top, so that the few
returns on a far vehicle stay visible among tens of thousands of ground
points. When the dataset's ``manifest.json`` names its rig, the ego
vehicle's body is drawn where it is, otherwise a marker at the origin.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from adathresh.kitti.io import objects_to_boxes, read_calib, read_labels
from adathresh.matching import bev_corners
from adathresh.plots import pyplot, save_figure
from adathresh.types import Boxes3D, InputError
from sim.lidar_data import SOURCE_NAMES

SOURCE_COLORS = {
    "NONE": "0.7",
    "GROUND": "0.75",
    "VEHICLE": "tab:blue",
    "VEGETATION": "tab:green",
    "STRUCTURE": "tab:brown",
    "FOG": "tab:purple",
    "RAIN": "tab:cyan",
    "SNOW": "tab:pink",
    "NOISE": "tab:red",
}

MIN_EXTENT_M = 20.0
MARGIN_M = 5.0


def load_frame_points(root: Path, frame_id: str) -> dict:
    """The arrays of ``points/<frame_id>.npz``."""
    path = root / "points" / f"{frame_id}.npz"
    if not path.is_file():
        raise InputError(f"{path}: no such frame (run `adathresh scan` first)")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def reach_m(boxes: Boxes3D) -> np.ndarray:
    """Per box, the half width of the smallest centred square view holding it, shape (n,)."""
    if not len(boxes):
        return np.zeros(0)
    corners = bev_corners(boxes.centers[:, :2], boxes.sizes[:, :2], boxes.yaw)
    return np.abs(corners).max(axis=(1, 2))


def view_extent_m(boxes: Boxes3D, minimum_m: float = MIN_EXTENT_M) -> float:
    """Half width of a square view that holds every box footprint with a margin.

    The farthest corner's larger coordinate plus :data:`MARGIN_M`, rounded up
    to 10 m, and at least ``minimum_m``.
    """
    reach = float(reach_m(boxes).max(initial=0.0))
    return max(minimum_m, 10.0 * math.ceil((reach + MARGIN_M) / 10.0))


def ego_footprint(rig_name: str) -> np.ndarray:
    """The ego body's corners in the export frame, shape (4, 2), metres."""
    from sim.lidar import rig_preset

    rig = rig_preset(rig_name)
    # The vehicle frame's origin is the reference point, reference_x_m from the body centre.
    centre = np.array([-rig.reference_x_m, 0.0, 0.0, 1.0])
    centre = np.linalg.inv(rig.export_to_vehicle) @ centre
    size = np.array([[rig.vehicle_length_m, rig.vehicle_width_m]])
    return bev_corners(centre[None, :2], size, np.zeros(1))[0]


def plot_bev(
    ax, points: dict, boxes=None, extent_m: float = 60.0, title: str = "", ego=None
) -> None:
    """Draw points (by source), box footprints and the ego on a matplotlib axis.

    ``ego`` is the body's footprint (4, 2) in the frame of the points, or
    None for a marker at the origin.
    """
    order = sorted(np.unique(points["source"]), key=lambda c: SOURCE_NAMES[int(c)] != "GROUND")
    for code in order:
        name = SOURCE_NAMES[int(code)]
        sel = points["source"] == code
        xy = points["xyz_m"][sel]
        ground = name == "GROUND"
        ax.scatter(
            xy[:, 0],
            xy[:, 1],
            s=0.3 if ground else 4.0,
            color=SOURCE_COLORS[name],
            label=f"{name} ({sel.sum()})",
            linewidths=0,
            zorder=1 if ground else 3,
        )
    if boxes is not None and len(boxes):
        corners = bev_corners(boxes.centers[:, :2], boxes.sizes[:, :2], boxes.yaw)
        for c, label in zip(corners, boxes.labels, strict=True):
            loop = np.vstack([c, c[:1]])
            ax.plot(loop[:, 0], loop[:, 1], color="k", lw=0.8, zorder=4)
            ax.text(
                c[:, 0].mean(), c[:, 1].max() + 0.5, label, fontsize=6, ha="center", clip_on=True
            )
    if ego is None:
        ax.plot(0, 0, marker="^", color="k", markersize=6, zorder=5, label="sensor")
    else:
        loop = np.vstack([ego, ego[:1]])
        ax.fill(loop[:, 0], loop[:, 1], color="tab:orange", alpha=0.6, zorder=5, label="ego")
    ax.set_xlim(-extent_m, extent_m)
    ax.set_ylim(-extent_m, extent_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=6, markerscale=3)


def _rig_of(root: Path) -> str | None:
    """The rig named by the dataset's scan manifest, if it has one."""
    from scenarios.manifest import MANIFEST_NAME, read_manifest

    if not (root / MANIFEST_NAME).is_file():
        return None
    manifest = read_manifest(root)
    if manifest["what"] != "scan":
        return None
    return manifest["parameters"]["spec"]["rig"]


def view_frame(
    root: str | os.PathLike,
    frame_id: str,
    output: str | os.PathLike,
    extent_m: float | None = None,
) -> tuple[Path, float, int]:
    """Write a bird's-eye PNG of one exported frame.

    Returns
    -------
    (Path, float, int)
        The image, the half width of the view in metres (``extent_m``, or by
        default :func:`view_extent_m` of the frame's labelled objects), and
        how many labelled objects lie partly or wholly outside the view.
    """
    root = Path(root)
    if extent_m is not None and not (math.isfinite(extent_m) and extent_m > 0):
        raise InputError(f"extent_m: must be a distance > 0, got {extent_m}")
    points = load_frame_points(root, frame_id)
    labels = read_labels(root / "label_2" / f"{frame_id}.txt", with_score=False)
    labels = labels.subset(labels.type != "DontCare")
    boxes = objects_to_boxes(labels, read_calib(root / "calib" / f"{frame_id}.txt"))
    extent = view_extent_m(boxes) if extent_m is None else float(extent_m)
    rig = _rig_of(root)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 8))
    title = f"{root.name} frame {frame_id}" + (f" ({rig})" if rig else "")
    plot_bev(ax, points, boxes, extent, title, None if rig is None else ego_footprint(rig))
    outside = int(np.count_nonzero(reach_m(boxes) > extent))
    return save_figure(fig, output), extent, outside

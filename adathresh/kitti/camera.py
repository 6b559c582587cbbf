"""The KITTI camera view of 3D boxes: corners, projection, 2D boxes, observation angle."""

from __future__ import annotations

import numpy as np

KITTI_IMAGE_SIZE = (1242, 375)
"""Width and height in pixels of KITTI's left colour image (most drives)."""

# Corner offsets in the object frame (x along length, y down, z along width),
# bottom face first; the location is the bottom centre.
_CORNERS = np.array(
    [
        [0.5, 0, 0.5],
        [0.5, 0, -0.5],
        [-0.5, 0, -0.5],
        [-0.5, 0, 0.5],
        [0.5, -1, 0.5],
        [0.5, -1, -0.5],
        [-0.5, -1, -0.5],
        [-0.5, -1, 0.5],
    ]
)


def box_corners_rect(dimensions, location, rotation_y) -> np.ndarray:
    """The eight corners of KITTI boxes in the rectified camera frame.

    Parameters
    ----------
    dimensions : array_like, shape (n, 3)
        Height, width, length in metres.
    location : array_like, shape (n, 3)
        Bottom centres, metres.
    rotation_y : array_like, shape (n,)
        Yaw about the camera y axis, radians.

    Returns
    -------
    ndarray, shape (n, 8, 3)
    """
    h, w, length = np.asarray(dimensions, dtype=np.float64).T
    scale = np.stack([length, h, w], axis=1)[:, None, :]
    local = _CORNERS[None] * scale
    c, s = np.cos(rotation_y)[:, None], np.sin(rotation_y)[:, None]
    x = c * local[..., 0] + s * local[..., 2]
    z = -s * local[..., 0] + c * local[..., 2]
    return np.stack([x, local[..., 1], z], axis=-1) + np.asarray(location)[:, None, :]


def project(points_rect, P2) -> np.ndarray:
    """Pixel coordinates (..., 2) of rectified-camera points (..., 3) under ``P2`` (3, 4)."""
    pts = np.asarray(points_rect, dtype=np.float64)
    hom = np.concatenate([pts, np.ones(pts.shape[:-1] + (1,))], axis=-1) @ np.asarray(P2).T
    return hom[..., :2] / hom[..., 2:3]


def _area(boxes):
    return np.maximum(boxes[:, 2] - boxes[:, 0], 0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0)


def image_boxes(dimensions, location, rotation_y, P2, image_size=KITTI_IMAGE_SIZE):
    """2D boxes of 3D boxes in the image, and how much of each leaves it.

    Parameters
    ----------
    dimensions, location, rotation_y
        As in :func:`box_corners_rect`.
    P2 : array_like, shape (3, 4)
    image_size : (int, int)
        Width and height in pixels.

    Returns
    -------
    bbox : ndarray, shape (n, 4)
        Left, top, right, bottom, clipped to the image.
    truncation : ndarray, shape (n,)
        1 - (clipped area / unclipped area) of the projected box, in [0, 1];
        1 for boxes entirely outside the image or reaching behind the camera.
    """
    corners = box_corners_rect(dimensions, location, rotation_y)
    in_front = np.all(corners[..., 2] > 0.1, axis=1)
    uv = project(np.where(in_front[:, None, None], corners, 1.0), P2)
    full = np.concatenate([uv.min(axis=1), uv.max(axis=1)], axis=1)
    width, height = image_size
    clipped = np.column_stack(
        [
            np.clip(full[:, 0], 0, width - 1),
            np.clip(full[:, 1], 0, height - 1),
            np.clip(full[:, 2], 0, width - 1),
            np.clip(full[:, 3], 0, height - 1),
        ]
    )
    full_area = _area(full)
    with np.errstate(divide="ignore", invalid="ignore"):
        visible = np.where(full_area > 0, _area(clipped) / full_area, 0.0)
    truncation = np.where(in_front, 1.0 - visible, 1.0)
    return clipped, np.clip(truncation, 0.0, 1.0)


def observation_angle(location, rotation_y) -> np.ndarray:
    """KITTI's alpha: the yaw relative to the ray to the object, in [-pi, pi)."""
    location = np.asarray(location, dtype=np.float64)
    alpha = np.asarray(rotation_y) - np.arctan2(location[:, 0], location[:, 2])
    return (alpha + np.pi) % (2 * np.pi) - np.pi

"""Data types shared by the filter, the metrics and the KITTI tools.

All types are frozen dataclasses whose arrays are read-only copies, checked
for shape, dtype and finiteness on construction, so a malformed box set fails
where it is made rather than deep inside a metric.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Defined without numpy (the CLI's help imports them); every module imports them from here.
from adathresh.errors import InputError, MissingDependency  # noqa: F401


def frozen_array(value, name: str, dtype, shape: tuple, finite: bool = True) -> np.ndarray:
    """Return a read-only copy of ``value`` with the given dtype and shape.

    A read-only array of the right dtype is returned as it is, not copied.

    Parameters
    ----------
    value : array_like
        The data.
    name : str
        Field name used in error messages.
    dtype : numpy dtype
        Target dtype.
    shape : tuple of (int or None)
        Expected shape; ``None`` matches any length along that axis.
    finite : bool
        Reject NaN and infinity (floating dtypes only).

    Raises
    ------
    InputError
        On a shape mismatch or a non-finite value.
    """
    try:
        if isinstance(value, np.ndarray) and not value.flags.writeable and value.dtype == dtype:
            arr = value  # already frozen: sharing it is safe and saves a copy
        else:
            arr = np.array(value, dtype=dtype, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot convert to {np.dtype(dtype).name}: {exc}") from None
    # Plain loops and ndarray methods: this runs about a hundred times per simulated frame.
    fits = arr.ndim == len(shape)
    if fits:
        for got, want in zip(arr.shape, shape, strict=True):
            if want is not None and got != want:
                fits = False
                break
    if not fits:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise InputError(f"{name}: contains NaN or infinity")
    if arr.flags.writeable:
        arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Boxes3D:
    """Oriented 3D boxes in a right-handed, z-up frame (LiDAR or vehicle frame).

    Attributes
    ----------
    centers : ndarray, shape (n, 3), float64
        Geometric box centres in metres.
    sizes : ndarray, shape (n, 3), float64
        Length (along heading), width, height in metres, all > 0.
    yaw : ndarray, shape (n,), float64
        Heading in radians about +z, measured from +x toward +y.
    labels : ndarray, shape (n,), str
        Class names (``"Car"``, ``"Pedestrian"``, ...).
    scores : ndarray, shape (n,), float64, or None
        Confidence in [0, 1] for detections; ``None`` for ground truth.
    """

    centers: np.ndarray
    sizes: np.ndarray
    yaw: np.ndarray
    labels: np.ndarray
    scores: np.ndarray | None = field(default=None)

    def __post_init__(self):
        centers = frozen_array(self.centers, "centers", np.float64, (None, 3))
        n = len(centers)
        sizes = frozen_array(self.sizes, "sizes", np.float64, (n, 3))
        if (sizes <= 0).any():  # the method: np.any costs ~3x more on small arrays
            raise InputError("sizes: every length, width and height must be > 0")
        object.__setattr__(self, "centers", centers)
        object.__setattr__(self, "sizes", sizes)
        object.__setattr__(self, "yaw", frozen_array(self.yaw, "yaw", np.float64, (n,)))
        object.__setattr__(self, "labels", frozen_array(self.labels, "labels", np.str_, (n,)))
        if self.scores is not None:
            scores = frozen_array(self.scores, "scores", np.float64, (n,))
            if ((scores < 0) | (scores > 1)).any():
                bad = scores[(scores < 0) | (scores > 1)][0]
                raise InputError(f"scores: must lie in [0, 1], found {bad:g}")
            object.__setattr__(self, "scores", scores)

    def __len__(self) -> int:
        return len(self.centers)

    @classmethod
    def empty(cls, with_scores: bool = False) -> Boxes3D:
        """An empty box set (``with_scores`` makes it a detection set)."""
        return cls(
            np.zeros((0, 3)),
            np.zeros((0, 3)),
            np.zeros(0),
            np.zeros(0, dtype=np.str_),
            np.zeros(0) if with_scores else None,
        )

    def subset(self, index) -> Boxes3D:
        """Boxes selected by a boolean mask or an integer index array."""
        return Boxes3D(
            self.centers[index],
            self.sizes[index],
            self.yaw[index],
            self.labels[index],
            None if self.scores is None else self.scores[index],
        )

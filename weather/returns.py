"""Per-ray returns as plain arrays, and the bookkeeping of what an effect did.

The models transform :class:`Returns` (the five per-ray return arrays of a
range image) so that a chain of effects builds and validates one
:class:`~sim.lidar_data.RangeImage` at the end instead of one per effect.

Bookkeeping: every ray of a sweep is in exactly one cell of a 9 x 9 matrix
``transitions[source_before, source_after]`` (source codes of
:class:`~sim.lidar_data.Source`). From it, per effect:

* kept: a return whose source did not change (its range or intensity may have),
* moved: a return converted into another source (clutter in front of it),
* dropped: a return that became no return,
* new: a ray without a return that got one (fog or rain from the sky),
* empty: a ray without a return before and after,

and ``kept + moved + dropped + new + empty`` is the number of rays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim import compiled
from sim.lidar_data import SOURCE_NAMES, RangeImage, Source

_N_SOURCES = len(SOURCE_NAMES)
_NONE = int(Source.NONE)


class Returns(NamedTuple):
    """The per-ray return arrays of a sweep, shape (B, A) each."""

    range_m: np.ndarray  # float32, inf where no return
    intensity: np.ndarray  # float32 in [0, 1]
    source: np.ndarray  # uint8 Source codes
    object_id: np.ndarray  # int32, -1 for none
    margin: np.ndarray  # float32, realised detection margin (>= 1), 0 where no return

    @classmethod
    def of(cls, image: RangeImage) -> Returns:
        return cls(image.range_m, image.intensity, image.source, image.object_id, image.margin)

    def flat(self) -> Returns:
        """The same arrays as 1-D views, shape (B * A,)."""
        return Returns(*(a.reshape(-1) for a in self))

    def copy(self) -> Returns:
        """Writable copies of the arrays (models edit these, never their input)."""
        return Returns(*(a.copy() for a in self))

    def set(self, mask: np.ndarray, range_m, intensity, margin, source: Source, object_id=-1):
        """In place: the rays under ``mask`` get new returns (values broadcast to the mask)."""
        self.range_m[mask] = range_m
        self.intensity[mask] = intensity
        self.margin[mask] = margin
        self.source[mask] = source
        self.object_id[mask] = object_id

    def drop(self, mask: np.ndarray) -> None:
        """In place: remove the returns under ``mask``."""
        self.set(mask, np.inf, 0.0, 0.0, Source.NONE, -1)

    def image(self, template: RangeImage) -> RangeImage:
        """A new range image with (copies of) these returns and the template's geometry."""
        return template.with_returns(
            range_m=self.range_m,
            intensity=self.intensity,
            source=self.source,
            object_id=self.object_id,
            margin=self.margin,
        )

    def into_image(self, template: RangeImage) -> RangeImage:
        """:meth:`image` without the copies: the arrays become read-only and the image's.

        For the end of a chain of effects, which owns its arrays.
        """
        for array in self:
            array.setflags(write=False)
        return self.image(template)


def source_counts(source: np.ndarray) -> np.ndarray:
    """Rays per source code, shape (9,) (counting per code beats ``bincount`` on uint8)."""
    flat = source.ravel()
    return np.array([np.count_nonzero(flat == code) for code in range(_N_SOURCES)])


def _changed_pairs_numpy(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """Rays per (source before, source after) among those whose source changed.

    Parameters
    ----------
    before, after : ndarray, shape (n,), uint8

    Returns
    -------
    ndarray, shape (9, 9), int64
        Zero on the diagonal.
    """
    changed = np.flatnonzero(before != after)
    pairs = before[changed].astype(np.intp) * _N_SOURCES + after[changed]
    return np.bincount(pairs, minlength=_N_SOURCES**2).reshape(_N_SOURCES, _N_SOURCES)


@compiled.jit
def _changed_pairs_kernel(before, after, counts):
    """Add the (before, after) pairs of changed rays to ``counts`` (8, 81), the unchanged to 0.

    Consecutive rays count into different rows, so that no increment waits
    for the previous one (most rays add to the same cell).
    """
    for i in range(before.size):
        counts[i & 7, (before[i] * _N_SOURCES + after[i]) * (before[i] != after[i])] += 1


def _changed_pairs(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """:func:`_changed_pairs_numpy`, compiled where numba is installed."""
    if not compiled.enabled():
        return _changed_pairs_numpy(before, after)
    counts = np.zeros((8, _N_SOURCES**2), dtype=np.int64)
    _changed_pairs_kernel(before, after, counts)
    pairs = counts.sum(axis=0)
    pairs[0] = 0  # the unchanged rays (the cell NONE -> NONE, on the diagonal)
    return pairs.reshape(_N_SOURCES, _N_SOURCES)


def on_image(transform, image: RangeImage, params, rng, context) -> RangeImage:
    """Run an array-level model ``transform`` on a range image, returning a new image."""
    return transform(Returns.of(image), image, params, rng, context).into_image(image)


@dataclass(frozen=True)
class EffectReport:
    """What one effect did to one sweep.

    Attributes
    ----------
    effect : str
        The effect's name (``fog``, ``rain``, ...).
    transitions : ndarray, shape (9, 9), int64
        Rays per (source before, source after) pair; sums to the ray count.
    """

    effect: str
    transitions: np.ndarray

    @classmethod
    def between(
        cls,
        effect: str,
        before: np.ndarray,
        after: np.ndarray,
        before_counts: np.ndarray | None = None,
    ) -> EffectReport:
        """Account for every ray given the source arrays before and after an effect.

        Parameters
        ----------
        effect : str
        before, after : ndarray, shape (B, A), uint8
            Source codes.
        before_counts : ndarray, shape (9,), optional
            ``bincount(before)`` if known (the previous report's
            :attr:`after_counts`), to count only the rays that changed.
        """
        b, a = before.ravel(), after.ravel()
        if before_counts is None:
            before_counts = source_counts(b)
        transitions = _changed_pairs(b, a)
        transitions[np.diag_indices(_N_SOURCES)] = before_counts - transitions.sum(axis=1)
        return cls(effect, transitions)

    @property
    def after_counts(self) -> np.ndarray:
        """Rays per source after the effect, shape (9,)."""
        return self.transitions.sum(axis=0)

    @property
    def n_rays(self) -> int:
        return int(self.transitions.sum())

    def _by(self, counts: np.ndarray) -> dict[str, int]:
        return {SOURCE_NAMES[k]: int(c) for k, c in enumerate(counts) if c}

    @property
    def kept(self) -> dict[str, int]:
        """Returns whose source is unchanged, per source."""
        diag = np.diag(self.transitions).copy()
        diag[_NONE] = 0
        return self._by(diag)

    @property
    def moved(self) -> dict[str, int]:
        """Returns converted into clutter, per original source."""
        t = self.transitions.copy()
        np.fill_diagonal(t, 0)
        t[:, _NONE] = 0
        t[_NONE, :] = 0
        return self._by(t.sum(axis=1))

    @property
    def moved_to(self) -> dict[str, int]:
        """Returns converted into clutter, per new source."""
        t = self.transitions.copy()
        np.fill_diagonal(t, 0)
        t[:, _NONE] = 0
        t[_NONE, :] = 0
        return self._by(t.sum(axis=0))

    @property
    def dropped(self) -> dict[str, int]:
        """Returns lost, per original source."""
        col = self.transitions[:, _NONE].copy()
        col[_NONE] = 0
        return self._by(col)

    @property
    def new(self) -> dict[str, int]:
        """Returns on rays that had none, per new source."""
        row = self.transitions[_NONE, :].copy()
        row[_NONE] = 0
        return self._by(row)

    @property
    def empty(self) -> int:
        """Rays without a return before and after."""
        return int(self.transitions[_NONE, _NONE])

    def totals(self) -> dict[str, int]:
        """Ray counts per outcome; they sum to :attr:`n_rays`."""
        return {
            "kept": sum(self.kept.values()),
            "moved": sum(self.moved.values()),
            "dropped": sum(self.dropped.values()),
            "new": sum(self.new.values()),
            "empty": self.empty,
        }

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "effect": self.effect,
            "n_rays": self.n_rays,
            **self.totals(),
            "kept_by_source": self.kept,
            "moved_by_source": self.moved,
            "moved_to_source": self.moved_to,
            "dropped_by_source": self.dropped,
            "new_by_source": self.new,
        }

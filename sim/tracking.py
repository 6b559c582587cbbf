"""Frame-to-frame tracking of detections in the world frame, with N-of-M confirmation.

An optional stage between the threshold filter and the planner. Each frame:

1. every track predicts its centre at the frame's time from its last hit and
   its velocity (its last hit when the velocity is not known yet);
2. detections are assigned to tracks by the Hungarian method
   (:func:`min_cost_assignment`, :func:`scipy.optimize.linear_sum_assignment`'s
   problem, compiled here) on the horizontal distance
   between predicted and detected centres; a pair farther apart than
   ``gate_m`` is never assigned (gated pairs get a cost above any sum of
   valid ones, so the assignment has the most valid pairs and, among those,
   the smallest total distance);
3. an assigned track records the hit; an unassigned one records a miss and is
   dropped after more than ``max_missed_frames`` consecutive misses; an
   unassigned detection starts a new track (ids count up from 0 in detection
   order, so the same input gives the same ids);
4. a detection is reported only when its track has at least
   ``confirm_hits`` (N) hits in the last ``confirm_window`` (M) frames, this
   one included. With N = M = 1, the default, every detection is reported
   unchanged, so confirmation is off;
5. a confirmed track that misses at most ``coast_frames`` consecutive frames
   is still reported ("coasting"), at its predicted centre with its last
   box: trackers bridge a detection that flickers for a frame or two, and a
   planner that forgot an obstacle the moment a frame misses it would
   accelerate toward it. 0 turns coasting off.

Velocity is the least-squares slope of the track's last ``velocity_frames``
hit positions against their times (a moving linear fit). It is exact for
constant velocity from the second hit on. For centre noise sigma per axis
and K hits dt apart, its standard deviation is
``sigma * sqrt(12 / (K (K^2 - 1))) / dt`` per axis (0.32 m/s for
sigma = 0.1 m, K = 5, dt = 0.1 s); under constant acceleration it is the
velocity at the window's middle, (K - 1) dt / 2 old (under 8 m/s^2 braking,
K = 5: 1.6 m/s behind). It is NaN until a track has two hits. Reported boxes
are the detections themselves, never smoothed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adathresh.types import Boxes3D, InputError, frozen_array
from sim import compiled
from sim.checks import Range, number, validate


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's configuration, validated on construction.

    Attributes
    ----------
    confirm_hits : int
        N: hits needed in the last ``confirm_window`` frames, 1 <= N <= M.
    confirm_window : int
        M: frames counted for confirmation, >= 1.
    gate_m : float
        Largest distance between a track's predicted centre and a detection
        it may take, m.
    velocity_frames : int
        Hits in the velocity fit, >= 2.
    max_missed_frames : int
        A track missing more consecutive frames than this is dropped.
    coast_frames : int
        A confirmed track missing up to this many consecutive frames is still
        reported, at its predicted position with its last box (0: off; at
        most ``max_missed_frames``).
    """

    confirm_hits: int = 1
    confirm_window: int = 1
    gate_m: float = 4.0
    velocity_frames: int = 5
    max_missed_frames: int = 5
    coast_frames: int = 5

    def __post_init__(self):
        validate(
            self,
            {
                "confirm_window": Range(1, 100, integer=True),
                "confirm_hits": Range(1, 100, integer=True),
                "gate_m": Range(0.0, 100.0, open_low=True),
                "velocity_frames": Range(2, 100, integer=True),
                "max_missed_frames": Range(0, 100, integer=True),
                "coast_frames": Range(0, 100, integer=True),
            },
        )
        if self.coast_frames > self.max_missed_frames:
            raise InputError(
                f"TrackerConfig.coast_frames: must not exceed max_missed_frames = "
                f"{self.max_missed_frames}, got {self.coast_frames}"
            )
        if self.confirm_hits > self.confirm_window:
            raise InputError(
                f"TrackerConfig.confirm_hits: must not exceed confirm_window = "
                f"{self.confirm_window}, got {self.confirm_hits}"
            )


def fitted_velocity(times_s: np.ndarray, xy_m: np.ndarray) -> np.ndarray:
    """Least-squares slope of each row's stored positions against its times.

    Parameters
    ----------
    times_s : ndarray, shape (T, K)
        Hit times, oldest first, NaN-padded on the left where a row holds
        fewer than K hits (the last column always holds one).
    xy_m : ndarray, shape (T, K, 2)
        Hit centres (NaN where the time is).

    Returns
    -------
    ndarray, shape (T, 2)
        (vx, vy) in m/s; NaN (0 / 0) for a row with a single hit.
    """
    held = ~np.isnan(times_s)
    n = held.sum(axis=1)
    # times relative to the newest hit keep the normal equations free of
    # cancellation however long the episode
    t = np.where(held, times_s - times_s[:, -1:], 0.0)
    xy = np.where(held[..., None], xy_m, 0.0)
    st, stt = t.sum(axis=1), (t * t).sum(axis=1)
    sxy, stxy = xy.sum(axis=1), (t[..., None] * xy).sum(axis=1)
    with np.errstate(invalid="ignore"):
        return (n[:, None] * stxy - st[:, None] * sxy) / (n * stt - st * st)[:, None]


def _array(value, name, dtype, shape, finite=True):
    return frozen_array(value, f"TrackerState.{name}", dtype, shape, finite)


@dataclass(frozen=True)
class TrackerState:
    """Every track between two frames, one row each (T tracks).

    ``TrackerState()`` is the state before the first frame.

    Attributes
    ----------
    track_ids : ndarray of int64, shape (T,)
    times_s : ndarray, shape (T, K)
        Times of each track's last K = ``velocity_frames`` hits, oldest first,
        NaN-padded on the left for a younger track.
    xy_m : ndarray, shape (T, K, 2)
        World-frame centres of those hits.
    velocity_mps : ndarray, shape (T, 2)
        :func:`fitted_velocity` of the stored hits.
    hits : ndarray of bool, shape (T, M)
        Hit or miss in each of the last M = ``confirm_window`` frames, oldest first.
    missed : ndarray of int64, shape (T,)
        Consecutive frames without a hit.
    box_m : ndarray, shape (T, 3)
        Length, width (m) and world-frame yaw (rad) of each track's last hit.
    confirmed : ndarray of bool, shape (T,)
        The track has reached N of M hits at some frame.
    next_id : int
        Id of the next new track.
    time_s : float or None
        Time of the last frame; None before the first.
    """

    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    times_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 2)))
    velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    hits: np.ndarray = field(default_factory=lambda: np.zeros((0, 1), bool))
    missed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    box_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    confirmed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    next_id: int = 0
    time_s: float | None = None

    def __post_init__(self):
        ids = _array(self.track_ids, "track_ids", np.int64, (None,))
        t = len(ids)
        times = _array(self.times_s, "times_s", np.float64, (t, None), False)
        k = times.shape[1]
        object.__setattr__(self, "track_ids", ids)
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "xy_m", _array(self.xy_m, "xy_m", np.float64, (t, k, 2), False))
        velocity = _array(self.velocity_mps, "velocity_mps", np.float64, (t, 2), False)
        object.__setattr__(self, "velocity_mps", velocity)
        object.__setattr__(self, "hits", _array(self.hits, "hits", np.bool_, (t, None)))
        object.__setattr__(self, "missed", _array(self.missed, "missed", np.int64, (t,)))
        object.__setattr__(self, "box_m", _array(self.box_m, "box_m", np.float64, (t, 3)))
        object.__setattr__(self, "confirmed", _array(self.confirmed, "confirmed", np.bool_, (t,)))

    def __len__(self) -> int:
        return len(self.track_ids)

    def predict(self, time_s: float) -> np.ndarray:
        """Centres (T, 2) expected at ``time_s``: the last hits moved on at the velocities."""
        last_xy, last_t = self.xy_m[:, -1], self.times_s[:, -1]
        velocity = np.where(np.isnan(self.velocity_mps), 0.0, self.velocity_mps)
        return last_xy + velocity * (time_s - last_t)[:, None]


@dataclass(frozen=True)
class TrackedDetections:
    """The detections of one frame that belong to confirmed tracks.

    Attributes
    ----------
    boxes : Boxes3D
        Those detections, unchanged (world frame, as given; the input object
        itself when all are reported).
    index : ndarray of int64, shape (k,)
        Their rows in the frame's detections, increasing.
    track_ids : ndarray of int64, shape (k,)
    velocity_mps : ndarray, shape (k, 2)
        World-frame velocity of each detection's track; NaN until it has two hits.
    coasted : Coasted
        Confirmed tracks without a detection this frame, still reported
        (``coast_frames``).
    """

    boxes: Boxes3D
    index: np.ndarray
    track_ids: np.ndarray
    velocity_mps: np.ndarray
    coasted: Coasted = field(default_factory=lambda: Coasted.empty())

    def __post_init__(self):
        k = len(self.boxes)
        object.__setattr__(self, "index", frozen_array(self.index, "index", np.int64, (k,)))
        ids = frozen_array(self.track_ids, "track_ids", np.int64, (k,))
        object.__setattr__(self, "track_ids", ids)
        velocity = frozen_array(self.velocity_mps, "velocity_mps", np.float64, (k, 2), False)
        object.__setattr__(self, "velocity_mps", velocity)


@dataclass(frozen=True)
class Coasted:
    """Confirmed tracks missed in this frame, at their predicted positions (c tracks).

    Attributes
    ----------
    track_ids : ndarray of int64, shape (c,)
    xy_m : ndarray, shape (c, 2)
        Predicted world-frame centres: the last hit moved on at the velocity.
    box_m : ndarray, shape (c, 3)
        Length, width and world yaw of the last hit.
    velocity_mps : ndarray, shape (c, 2)
        World-frame velocity (NaN when unknown).
    """

    track_ids: np.ndarray
    xy_m: np.ndarray
    box_m: np.ndarray
    velocity_mps: np.ndarray

    def __post_init__(self):
        c = len(self.track_ids)
        object.__setattr__(
            self, "track_ids", frozen_array(self.track_ids, "track_ids", np.int64, (c,))
        )
        object.__setattr__(self, "xy_m", frozen_array(self.xy_m, "xy_m", np.float64, (c, 2)))
        object.__setattr__(self, "box_m", frozen_array(self.box_m, "box_m", np.float64, (c, 3)))
        velocity = frozen_array(self.velocity_mps, "velocity_mps", np.float64, (c, 2), False)
        object.__setattr__(self, "velocity_mps", velocity)

    def __len__(self) -> int:
        return len(self.track_ids)

    @classmethod
    def empty(cls) -> Coasted:
        return cls(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 2)))


def associate(predicted_xy: np.ndarray, detected_xy: np.ndarray, gate_m: float) -> np.ndarray:
    """Gated minimum-distance assignment of detections to tracks.

    Parameters
    ----------
    predicted_xy : ndarray, shape (T, 2)
    detected_xy : ndarray, shape (D, 2)
    gate_m : float

    Returns
    -------
    ndarray of int64, shape (D,)
        The track row of each detection, -1 for none.
    """
    owner = np.full(len(detected_xy), -1, np.int64)
    if len(predicted_xy) == 0 or len(detected_xy) == 0:
        return owner
    cost = np.hypot(
        predicted_xy[:, None, 0] - detected_xy[None, :, 0],
        predicted_xy[:, None, 1] - detected_xy[None, :, 1],
    )
    allowed = cost <= gate_m
    # above any sum of allowed costs: the fewest gated pairs first, then the least distance
    gated = gate_m * (min(cost.shape) + 1)
    rows, cols = min_cost_assignment(np.where(allowed, cost, gated))
    valid = allowed[rows, cols]
    owner[cols[valid]] = rows[valid]
    return owner


def min_cost_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The assignment of rows to columns of least total cost, as ``linear_sum_assignment``.

    Parameters
    ----------
    cost : ndarray, shape (R, C), finite

    Returns
    -------
    rows, cols : ndarray of int64, shape (min(R, C),)
        Assigned pairs, by increasing row.

    Notes
    -----
    Compiled: the Hungarian method with row and column potentials in its
    shortest-augmenting-path form (Kuhn-Munkres; O(R^2 C) for R <= C, the
    matrix transposed otherwise), which spares a closed-loop process
    importing :mod:`scipy.optimize` (0.3 s); without numba, scipy's solver
    runs. Both return an optimal assignment, the same one where it is
    unique (tests/sim/test_tracking.py).
    """
    if not compiled.enabled():
        from scipy.optimize import linear_sum_assignment

        return linear_sum_assignment(cost)
    transposed = cost.shape[0] > cost.shape[1]
    matrix = np.ascontiguousarray(cost.T if transposed else cost, dtype=np.float64)
    col_of_row = np.empty(matrix.shape[0], np.int64)
    _assignment_kernel(matrix, col_of_row)
    rows = np.arange(matrix.shape[0])
    if not transposed:
        return rows, col_of_row
    order = np.argsort(col_of_row)
    return col_of_row[order], rows[order]


def _assignment_kernel(cost, col_of_row):
    """Fill ``col_of_row`` (R,) with an optimal assignment of the rows of ``cost`` (R <= C)."""
    n_rows, n_cols = cost.shape
    u = np.zeros(n_rows + 1)  # row potentials (1-based rows)
    v = np.zeros(n_cols + 1)  # column potentials; column 0 is the augmenting path's root
    row_of = np.zeros(n_cols + 1, np.int64)  # row (1-based) holding each column, 0: free
    previous = np.zeros(n_cols + 1, np.int64)  # the path's previous column
    slack = np.empty(n_cols + 1)
    done = np.empty(n_cols + 1, np.bool_)
    for row in range(1, n_rows + 1):
        # grow a shortest augmenting path from the new row to a free column
        row_of[0] = row
        col = 0
        slack[:] = np.inf
        done[:] = False
        while True:
            done[col] = True
            i = row_of[col]
            delta, next_col = np.inf, 0
            for j in range(1, n_cols + 1):
                if not done[j]:
                    reduced = cost[i - 1, j - 1] - u[i] - v[j]
                    if reduced < slack[j]:
                        slack[j] = reduced
                        previous[j] = col
                    if slack[j] < delta:
                        delta, next_col = slack[j], j
            for j in range(n_cols + 1):
                if done[j]:
                    u[row_of[j]] += delta
                    v[j] -= delta
                else:
                    slack[j] -= delta
            col = next_col
            if row_of[col] == 0:
                break
        # flip the path: each column on it takes the row of the one before
        while col != 0:
            before = previous[col]
            row_of[col] = row_of[before]
            col = before
    for j in range(1, n_cols + 1):
        if row_of[j]:
            col_of_row[row_of[j] - 1] = j - 1


_assignment_kernel = compiled.jit(_assignment_kernel)


def _shift_in(history: np.ndarray, rows: np.ndarray, newest) -> np.ndarray:
    """``history`` with the given rows moved one column left and ``newest`` appended."""
    out = history.copy()
    out[rows, :-1] = history[rows, 1:]
    out[rows, -1] = newest
    return out


def track(
    state: TrackerState, detections: Boxes3D, time_s: float, config: TrackerConfig
) -> tuple[TrackerState, TrackedDetections]:
    """Advance the tracker by one frame.

    Parameters
    ----------
    state : TrackerState
        The state after the previous frame (``TrackerState()`` before the first).
    detections : Boxes3D
        This frame's detections in the world frame (only the centres' x, y are used).
    time_s : float
        This frame's time, later than the previous frame's.
    config : TrackerConfig

    Returns
    -------
    TrackerState, TrackedDetections
    """
    time_s = number("time_s", time_s)
    if state.time_s is not None and time_s <= state.time_s:
        raise InputError(f"time_s: must increase, got {time_s:g} after {state.time_s:g}")
    k, m = config.velocity_frames, config.confirm_window
    if len(state) and (state.times_s.shape[1], state.hits.shape[1]) != (k, m):
        raise InputError(
            "TrackerState: built with another velocity_frames or confirm_window than the config"
        )
    detected = detections.centers[:, :2]
    owner = associate(state.predict(time_s), detected, config.gate_m)
    matched = owner[owner >= 0]
    hit = np.zeros(len(state), bool)
    hit[matched] = True

    # old tracks: hits shift in, misses count up, the long-missed go (the reshapes
    # give the empty first state its columns)
    times = _shift_in(state.times_s.reshape(-1, k), matched, time_s)
    xy = _shift_in(state.xy_m.reshape(-1, k, 2), matched, detected[owner >= 0])
    hits = np.concatenate([state.hits.reshape(-1, m)[:, 1:], hit[:, None]], axis=1)
    missed = np.where(hit, 0, state.missed + 1)
    keep = missed <= config.max_missed_frames
    # new tracks: one per unassigned detection, in detection order
    fresh = np.flatnonzero(owner < 0)
    f = len(fresh)
    new_times = np.full((f, k), np.nan)
    new_times[:, -1] = time_s
    new_xy = np.full((f, k, 2), np.nan)
    new_xy[:, -1] = detected[fresh]
    new_hits = np.zeros((f, m), bool)
    new_hits[:, -1] = True
    times = np.concatenate([times[keep], new_times])
    xy = np.concatenate([xy[keep], new_xy])
    box = np.column_stack([detections.sizes[:, :2], detections.yaw])
    old_box = state.box_m.reshape(-1, 3).copy()
    old_box[matched] = box[owner >= 0]
    all_hits = np.concatenate([hits[keep], new_hits])
    confirmed = np.concatenate([state.confirmed[keep], np.zeros(f, bool)]) | (
        all_hits.sum(axis=1) >= config.confirm_hits
    )
    new_state = TrackerState(
        np.concatenate([state.track_ids[keep], state.next_id + np.arange(f)]),
        times,
        xy,
        fitted_velocity(times, xy),
        all_hits,
        np.concatenate([missed[keep], np.zeros(f, np.int64)]),
        np.concatenate([old_box[keep], box[fresh]]),
        confirmed,
        state.next_id + f,
        time_s,
    )

    # each detection's row in the new state
    row = np.empty(len(detected), np.int64)
    row[owner >= 0] = (np.cumsum(keep) - 1)[matched]
    row[fresh] = keep.sum() + np.arange(f)
    index = np.flatnonzero(new_state.hits[row].sum(axis=1) >= config.confirm_hits)
    coast = np.flatnonzero(
        (new_state.missed >= 1) & (new_state.missed <= config.coast_frames) & new_state.confirmed
    )
    tracked = TrackedDetections(
        detections if len(index) == len(detections) else detections.subset(index),
        index,
        new_state.track_ids[row[index]],
        new_state.velocity_mps[row[index]],
        Coasted(
            new_state.track_ids[coast],
            new_state.predict(time_s)[coast],
            new_state.box_m[coast],
            new_state.velocity_mps[coast],
        ),
    )
    return new_state, tracked

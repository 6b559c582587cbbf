"""Multi-object tracking of detections: one Kalman filter per track, in the world frame.

The stage between the threshold filter and the planner. Detections come in
the world frame (the ego's pose applied: that is the ego-motion
compensation), and the world's x axis runs along the road (DESIGN.md, 3), so
"along the lane" is x and "across" is y. Each frame (:meth:`Tracker.step`):

1. **Predict.** Every track's state moves on to the frame's time. Along
   the lane the state is position, velocity and acceleration, moved by a
   constant-acceleration model whose acceleration changes by a white
   increment each frame (the discrete Wiener-process acceleration model of
   Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to
   Tracking and Navigation*, 2001, 6.3.3): ``Q = (sigma_j dt)^2 g g^T``,
   ``g = [dt^2/2, dt, 1]``, with ``sigma_j`` the jerk a braking vehicle
   shows (``jerk_sigma_along_mps3``). A constant-velocity filter lags a
   lead braking at 6 m/s^2 by 3.5 m/s (its velocity is a smoothed past) and
   says nothing of the braking itself; this one follows within about
   0.6 m/s and reports the deceleration the planner's brake threat needs
   (measured on the filter alone, 50 runs, 0.4 m anchor noise). Across the
   lane it is the constant-velocity model with white-noise acceleration
   (6.3.2), ``Q = sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]``: the
   lateral acceleration is held at 0 with no variance (vehicles change
   lanes slowly).
2. **Measure the face the ego sees.** A track follows the *anchor* of its
   object, not the box centre: the middle of the face nearest the observer
   along the lane (the rear bumper of a vehicle ahead, the front bumper of
   one behind), at the box centre's lateral position. A cluster whose extent
   changes as the ego moves (a guardrail segment whose far end comes into
   range, a truck seen partly) keeps its near face where it is, so its track
   does not move; its centre would. A track switches faces when its centre
   passes the observer, shifting its anchor by its own extent, so the
   velocity is untouched. Before anything else each box is turned to within
   ``max_yaw_to_road_rad`` (10 deg) of the road's heading
   (:func:`road_aligned`): on a highway no vehicle at speed is yawed more
   (a lane change, a few degrees), while beside dense vegetation 1.4 % of
   the kept boxes on real vehicles and 5.5 % of those on clutter were
   yawed more than 15 deg, some drawn across the lane, and their
   footprints' corners reached the ego's corridor.
3. **One box per object, then associate.** Taken in order of score, a box
   whose centre or anchor lies within a better-scored box of the frame, or
   within whose footprint such a box's centre or anchor lies, is a second
   box on an object already boxed (``one_box_per_object``, :func:`first_boxes`):
   two vehicles cannot overlap that far, so it is a detector's duplicate or
   fragment, and it neither updates a track nor starts one (the
   suppression a detector's non-maximum suppression makes, at the depth no
   two vehicles reach). Without it, a stopped car's track 67 m ahead, on its
   third detection, took the duplicate 1.5 m beyond the car's box (scored
   0.51 against the box's 0.70) because its speed was still half the
   prior's: it read 5.7 +- 1.4 m/s, coasted away from the car at that speed
   while a second track was born on it, and the ego reached full braking
   at a 23 m gap (rain 25 mm/h, a dangerous missed brake, minimum TTC 0.5 s).
   The cost of a (track, detection) pair is the squared
   Mahalanobis distance of the detection's anchor from the track's
   prediction, ``d^2 = sum over axes of nu^2 / S``. Pairs beyond the gate
   ``d^2 > gate_chi2`` (the chi-square quantile for two degrees of freedom)
   are never assigned. The gate follows the uncertainty: it is long along
   the lane and narrow across it (about 1.2 m for a confirmed track, which
   knows its lateral position and speed), and grows while a track coasts,
   so a car in the next lane (3.5-4 m across) cannot take a lead's track. The Hungarian method
   (:func:`min_cost_assignment`) picks the assignment with the most gated
   pairs and, among those, the least total cost.
4. **Update.** An assigned track takes its detection by the Kalman update;
   its lateral speed is then bounded by ``max_lateral_speed_mps`` (a lane
   change moves at about 1 m/s, rarely over 2; a lateral "velocity" of
   9 m/s is a detector's box jumping, not a vehicle), and by
   ``off_road_lateral_speed_mps`` (0) for a track beyond the road's edges
   (:func:`off_road`): nothing there drives, it is a bush or a guardrail,
   whose boxes' jitter of a metre between frames otherwise reads as 1-3
   m/s toward the lane and predicts it into the ego's path (the dense
   vegetation's phantom brakes, seen from above: a box on the bushes at
   the left edge 6 m ahead "moving" at 2.3 m/s). With ``forward_only``
   (on a one-way road nothing drives backwards, the ego included) a
   negative along-lane speed is set to 0 and a deceleration with it: the
   estimate's projection onto the constraint (Simon, "Kalman filtering with
   state constraints: a survey of linear and nonlinear algorithms", IET
   Control Theory & Applications 4(8), 2010). A lead braking to a
   standstill otherwise read -2.3 m/s a second after it stopped, the
   filter's deceleration carried on, and the ego braked at 8 m/s^2 where
   the oracle braked at 4.8.
5. **Start tracks with a velocity.** A first box (step 3) that no track
   took starts a track at its anchor; a second box does not (it would be a
   second track jumping between the boxes on either side of the object, at
   several m/s toward the ego). A box that merely overlaps another is
   born, and so is one inside a coasting track's predicted footprint,
   which is a guess: a car that
   comes into view beside the fog's boxes around the ego is a car
   (refused on any overlap of more than a metre, it was never tracked and
   was hit, twice in 37 km of fog 50 m; refused inside coasting tracks,
   it was tracked 1 s late).
   Its velocity is never unknown: it starts from the prior
   ``velocity_prior``: ``lane-flow`` takes the median along-lane speed of
   the confirmed tracks in the detection's lane, else the ego's speed (the
   flow it drives in), and 0 for a detection more than a lane width beyond
   the outermost lanes (off the road nothing drives); ``stationary`` takes 0
   everywhere. Either way with a standard deviation of
   ``prior_speed_sigma_mps`` that says how little is known, so that after
   two or three detections the measured motion dominates. A stopped car thus
   reads as stopped once its detections say so, not on first sight.
6. **Confirm, coast, drop.** A track is confirmed once it has
   ``confirm_hits`` (N) hits among its first ``confirm_window`` (M) frames,
   or in any M consecutive frames later; a tentative track that has not
   made it within M frames of its birth is dropped. A confirmed track that
   misses frames is still reported, at its predicted position (it
   "coasts"), and is dropped after more than ``max_missed_frames``
   consecutive misses. Reported are the confirmed tracks alive this frame.

Track ids count up from 0 in detection order, so the same input gives the
same ids.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from adathresh.matching import footprint_half_extents
from adathresh.registry import param, validate_fields
from adathresh.types import Boxes3D, InputError, frozen_array
from sim import compiled

VELOCITY_PRIORS = ("lane-flow", "stationary")
"""How a new track's velocity starts (the module docstring, step 5)."""


@dataclass(frozen=True)
class TrackerConfig:
    """The tracker's configuration, validated on construction (module docstring for each step).

    The defaults are the production-like stack's: measurement noise from
    the mock detector's anchors against the ground truth (about 0.3-0.5 m
    along the lane and 0.2-0.3 m across it, 10-60 m from the car rig), an
    along-lane jerk of 4 m/s^3 (a brake applied within a second or two),
    a lateral acceleration noise of 0.5 m/s^2.
    """

    confirm_hits: int = param(
        3, "1", "hits that confirm a track (N of M)", low=1, high=100, integer=True
    )
    confirm_window: int = param(
        6, "1", "frames the confirmation counts (M)", low=1, high=100, integer=True
    )
    max_missed_frames: int = param(
        10,
        "1",
        "consecutive misses a confirmed track coasts through",
        low=0,
        high=100,
        integer=True,
    )
    velocity_prior: str = param("lane-flow", "", "a new track's velocity", choices=VELOCITY_PRIORS)
    prior_speed_sigma_mps: float = param(
        8.0,
        "m/s",
        "standard deviation of a new track's along-lane speed",
        low=0.0,
        high=100.0,
        low_open=True,
    )
    prior_lateral_speed_sigma_mps: float = param(
        1.0,
        "m/s",
        "standard deviation of a new track's lateral speed",
        low=0.0,
        high=100.0,
        low_open=True,
    )
    jerk_sigma_along_mps3: float = param(
        4.0,
        "m/s^3",
        "process noise: jerk along the lane (the acceleration's change per second)",
        low=0.0,
        high=1000.0,
        low_open=True,
    )
    prior_accel_sigma_mps2: float = param(
        2.0,
        "m/s^2",
        "standard deviation of a new track's along-lane acceleration",
        low=0.0,
        high=100.0,
        low_open=True,
    )
    accel_sigma_across_mps2: float = param(
        0.5,
        "m/s^2",
        "process noise: acceleration across the lane",
        low=0.0,
        high=100.0,
        low_open=True,
    )
    measurement_sigma_along_m: float = param(
        0.4, "m", "anchor measurement noise along the lane", low=0.0, high=20.0, low_open=True
    )
    measurement_sigma_across_m: float = param(
        0.3, "m", "anchor measurement noise across the lane", low=0.0, high=20.0, low_open=True
    )
    gate_chi2: float = param(
        13.82,
        "1",
        "Mahalanobis gate (13.82: 99.9 % of chi-square, 2 dof)",
        low=0.0,
        high=1e4,
        low_open=True,
    )
    max_lateral_speed_mps: float = param(
        3.0, "m/s", "bound on a track's lateral speed", low=0.0, high=50.0, low_open=True
    )
    one_box_per_object: bool = param(
        True, "", "a box whose centre or near face lies within a better-scored one is a "
        "second box on the same object: it neither updates a track nor starts one",
        boolean=True,
    )  # fmt: skip
    off_road_lateral_speed_mps: float = param(
        0.0, "m/s", "bound on the lateral speed of a track beyond the road's edges",
        low=0.0, high=50.0,
    )  # fmt: skip
    forward_only: bool = param(
        True, "", "nothing drives backwards along the lane (speed and braking stop at 0)",
        boolean=True,
    )  # fmt: skip
    max_yaw_to_road_rad: float = param(
        0.1745, "rad", "bound on a box's heading against the road's (either way along it)",
        low=0.0, high=math.pi / 2,
    )  # fmt: skip

    def __post_init__(self):
        validate_fields(self, "TrackerConfig")
        if self.confirm_hits > self.confirm_window:
            raise InputError(
                f"TrackerConfig.confirm_hits: must not exceed confirm_window = "
                f"{self.confirm_window}, got {self.confirm_hits}"
            )

    @property
    def measurement_variance(self) -> np.ndarray:
        """R per axis (along, across), m^2, shape (2,)."""
        return np.array([self.measurement_sigma_along_m, self.measurement_sigma_across_m]) ** 2


RAW_TRACKER = TrackerConfig(
    confirm_hits=1,
    confirm_window=1,
    max_missed_frames=5,
    velocity_prior="stationary",
    prior_speed_sigma_mps=30.0,
    one_box_per_object=False,
    off_road_lateral_speed_mps=3.0,
    max_yaw_to_road_rad=math.pi / 2,
)
"""The raw stack's tracker: every detection is reported from its first frame
with a stationary prior (a detection without history is planned as a
stopped object), loose enough that the second hit's motion takes over, and
a second box on an object is a second object."""


def _array(value, name, dtype, shape, finite=True):
    return frozen_array(value, f"TrackerState.{name}", dtype, shape, finite)


@dataclass(frozen=True)
class TrackerState:
    """Every track between two frames, one row each (T tracks).

    ``TrackerState()`` is the state before the first frame. Axis 0 is along
    the lane (world x), axis 1 across it (world y).

    Attributes
    ----------
    track_ids : ndarray of int64, shape (T,)
    mean : ndarray, shape (T, 2, 3)
        Per axis, the anchor's position (m), velocity (m/s) and acceleration
        (m/s^2; across the lane always 0).
    covariance : ndarray, shape (T, 2, 3, 3)
        Per axis, the 3x3 covariance of (position, velocity, acceleration);
        across the lane the acceleration's row and column are 0.
    side : ndarray of int8, shape (T,)
        +1: the anchor is the face toward -x (the rear of an object ahead of
        the observer); -1: the face toward +x.
    box_m : ndarray, shape (T, 3)
        Length, width (m) and world yaw (rad) of the last detection.
    hits : ndarray of bool, shape (T, M)
        Hit or miss in each of the last M = ``confirm_window`` frames, oldest first.
    age : ndarray of int64, shape (T,)
        Frames since the track's first (0 in its first frame).
    missed : ndarray of int64, shape (T,)
        Consecutive frames without a hit.
    confirmed : ndarray of bool, shape (T,)
    next_id : int
    time_s : float or None
        Time of the last frame; None before the first.
    """

    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    mean: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3, 3)))
    side: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    box_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    hits: np.ndarray = field(default_factory=lambda: np.zeros((0, 1), bool))
    age: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    missed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    confirmed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    next_id: int = 0
    time_s: float | None = None

    def __post_init__(self):
        ids = _array(self.track_ids, "track_ids", np.int64, (None,))
        t = len(ids)
        object.__setattr__(self, "track_ids", ids)
        for name, dtype, shape in (
            ("mean", np.float64, (t, 2, 3)),
            ("covariance", np.float64, (t, 2, 3, 3)),
            ("side", np.int8, (t,)),
            ("box_m", np.float64, (t, 3)),
            ("hits", np.bool_, (t, None)),
            ("age", np.int64, (t,)),
            ("missed", np.int64, (t,)),
            ("confirmed", np.bool_, (t,)),
        ):
            object.__setattr__(self, name, _array(getattr(self, name), name, dtype, shape))

    def __len__(self) -> int:
        return len(self.track_ids)


@dataclass(frozen=True)
class Tracks:
    """The confirmed tracks alive in one frame (k tracks): what the planner sees.

    Attributes
    ----------
    track_ids : ndarray of int64, shape (k,)
    center_xy_m : ndarray, shape (k, 2)
        World-frame footprint centre: the tracked anchor moved by half the
        last detection's extent along the lane.
    box_m : ndarray, shape (k, 3)
        Length, width (m) and world yaw (rad) of the last detection.
    velocity_mps : ndarray, shape (k, 2)
        World-frame velocity estimate.
    velocity_sigma_mps : ndarray, shape (k, 2)
        Its standard deviation per axis.
    acceleration_mps2, acceleration_sigma_mps2 : ndarray, shape (k, 2)
        World-frame acceleration estimate and its standard deviation per
        axis (across the lane 0 and 0: the model has none).
    detection : ndarray of int64, shape (k,)
        The row of the frame's detections the track took, -1 while it coasts.
    """

    track_ids: np.ndarray
    center_xy_m: np.ndarray
    box_m: np.ndarray
    velocity_mps: np.ndarray
    velocity_sigma_mps: np.ndarray
    acceleration_mps2: np.ndarray
    acceleration_sigma_mps2: np.ndarray
    detection: np.ndarray

    def __post_init__(self):
        k = len(self.track_ids)
        for name, dtype, shape in (
            ("track_ids", np.int64, (k,)),
            ("center_xy_m", np.float64, (k, 2)),
            ("box_m", np.float64, (k, 3)),
            ("velocity_mps", np.float64, (k, 2)),
            ("velocity_sigma_mps", np.float64, (k, 2)),
            ("acceleration_mps2", np.float64, (k, 2)),
            ("acceleration_sigma_mps2", np.float64, (k, 2)),
            ("detection", np.int64, (k,)),
        ):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name, dtype, shape))

    def __len__(self) -> int:
        return len(self.track_ids)


# ------------------------------------------------------------------ the filter
def along_reach(box_m: np.ndarray) -> np.ndarray:
    """Half-extent along the lane (world x) of footprints (length, width, yaw), m, shape (n,)."""
    return footprint_half_extents(box_m[:, 0], box_m[:, 1], box_m[:, 2])[0]


def predict(
    mean: np.ndarray, covariance: np.ndarray, dt_s: float, config: TrackerConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The prediction ``dt_s`` ahead, per track and axis (the module docstring, step 1).

    Parameters
    ----------
    mean : ndarray, shape (T, 2, 3)
    covariance : ndarray, shape (T, 2, 3, 3)
    dt_s : float
    config : TrackerConfig
        The jerk along the lane and the acceleration noise across it.

    Returns
    -------
    mean, covariance : ndarray, shapes (T, 2, 3) and (T, 2, 3, 3)
    """
    f = transition(dt_s)
    return mean @ f.T, f @ covariance @ f.T + process_noise(dt_s, config)


def transition(dt_s: float) -> np.ndarray:
    """The constant-acceleration transition over ``dt_s``, shape (3, 3)."""
    return np.array([[1.0, dt_s, dt_s**2 / 2], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])


def process_noise(dt_s: float, config: TrackerConfig) -> np.ndarray:
    """Q per axis over ``dt_s``, shape (2, 3, 3): along the lane the white acceleration
    increment ``jerk * dt`` through ``g = [dt^2/2, dt, 1]``; across it the white
    acceleration of the constant-velocity model, none on the (zero) acceleration."""
    g = np.array([dt_s**2 / 2, dt_s, 1.0])
    q = np.zeros((2, 3, 3))
    q[0] = (config.jerk_sigma_along_mps3 * dt_s) ** 2 * np.outer(g, g)
    q[1, :2, :2] = config.accel_sigma_across_mps2**2 * np.outer(g[:2], g[:2])
    return q


def update(
    mean: np.ndarray, covariance: np.ndarray, innovation: np.ndarray, variance: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman update of each track and axis by a position measurement.

    Parameters
    ----------
    mean : ndarray, shape (n, 2, 3)
    covariance : ndarray, shape (n, 2, 3, 3)
    innovation : ndarray, shape (n, 2)
        Measured minus predicted position, per axis.
    variance : ndarray, shape (2,)
        Measurement variance per axis.

    Returns
    -------
    mean, covariance : ndarray, shapes (n, 2, 3) and (n, 2, 3, 3)
    """
    s = covariance[..., 0, 0] + variance  # (n, 2)
    gain = covariance[..., :, 0] / s[..., None]  # (n, 2, 3): per axis, each state's gain
    mean = mean + gain * innovation[..., None]
    covariance = covariance - gain[..., :, None] * covariance[..., None, 0, :]
    return mean, covariance


def anchors(boxes_xy: np.ndarray, box_m: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Anchor positions (n, 2): the centres moved by ``-side`` times the along-lane half-extent."""
    out = np.array(boxes_xy, dtype=float, copy=True)
    out[:, 0] -= side * along_reach(box_m)
    return out


def road_aligned(yaw_rad: np.ndarray, limit_rad: float) -> np.ndarray:
    """Headings (n,) turned to within ``limit_rad`` of the road's (world x, either way)."""
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    across = (yaw + np.pi / 2) % np.pi - np.pi / 2  # the heading against the road, folded
    return yaw - across + np.clip(across, -limit_rad, limit_rad)


def off_road(y_m: np.ndarray, lane_center_y_m: Sequence[float], lane_width_m: float) -> np.ndarray:
    """Whether each lateral position ``y_m`` (n,) lies beyond the road's edges (the outermost
    lanes' centres plus half a lane width), shape (n,); none without lanes."""
    y = np.asarray(y_m, dtype=float)
    if not len(lane_center_y_m):
        return np.zeros(len(y), bool)
    centres = np.asarray(lane_center_y_m, dtype=float)
    return (y > centres.max() + lane_width_m / 2) | (y < centres.min() - lane_width_m / 2)


def lane_flow(
    y_m: np.ndarray,
    tracks_y_m: np.ndarray,
    tracks_speed_mps: np.ndarray,
    lane_center_y_m: Sequence[float],
    lane_width_m: float,
    ego_speed_mps: float,
) -> np.ndarray:
    """The lane-flow prior of new tracks' along-lane speed (module docstring, step 5).

    Parameters
    ----------
    y_m : ndarray, shape (n,)
        Lateral positions of the new tracks.
    tracks_y_m, tracks_speed_mps : ndarray, shape (c,)
        The confirmed tracks' lateral positions and along-lane speeds.
    lane_center_y_m : sequence of float
        Lane centre lines (world y); empty: every prior is the ego's speed.
    lane_width_m : float
    ego_speed_mps : float

    Returns
    -------
    ndarray, shape (n,)
        The median speed of the confirmed tracks in each new track's lane,
        the ego's speed in a lane without one, 0 beyond the road's edges (the
        outermost lanes' centres plus half a lane width).
    """
    prior = np.full(len(y_m), float(ego_speed_mps))
    if not len(lane_center_y_m) or not len(y_m):
        return prior
    centres = np.asarray(lane_center_y_m, dtype=float)
    lane = np.argmin(np.abs(y_m[:, None] - centres[None, :]), axis=1)
    track_lane = np.argmin(np.abs(tracks_y_m[:, None] - centres[None, :]), axis=1)
    on_lane = np.abs(tracks_y_m - centres[track_lane]) <= lane_width_m / 2
    for k in np.unique(lane):
        speeds = tracks_speed_mps[on_lane & (track_lane == k)]
        if len(speeds):
            prior[lane == k] = np.median(speeds)
    prior[off_road(y_m, lane_center_y_m, lane_width_m)] = 0.0
    return prior


# -------------------------------------------------------------- assignment
def associate(cost: np.ndarray, allowed: np.ndarray, gate: float) -> np.ndarray:
    """Gated minimum-cost assignment of detections (columns) to tracks (rows).

    Parameters
    ----------
    cost : ndarray, shape (T, D)
        Pair costs, in [0, gate] where allowed.
    allowed : ndarray of bool, shape (T, D)
    gate : float
        The largest allowed cost.

    Returns
    -------
    ndarray of int64, shape (D,)
        The track row of each detection, -1 for none.
    """
    owner = np.full(cost.shape[1], -1, np.int64)
    if 0 in cost.shape:
        return owner
    # above any sum of allowed costs: the most gated pairs first, then the least cost
    gated = gate * (min(cost.shape) + 1)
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


# ------------------------------------------------------------------ the step
@dataclass(frozen=True)
class Tracker:
    """The tracking stage of one episode: its configuration and the road's lanes.

    Attributes
    ----------
    config : TrackerConfig
    lane_center_y_m : tuple of float
        World-frame lane centre lines, for the lane-flow prior (empty: the
        prior is the ego's speed everywhere on and off the road).
    lane_width_m : float
    """

    config: TrackerConfig = field(default_factory=TrackerConfig)
    lane_center_y_m: tuple[float, ...] = ()
    lane_width_m: float = 4.0

    def step(
        self,
        state: TrackerState,
        detections: Boxes3D,
        time_s: float,
        observer_xy_m,
        ego_speed_mps: float,
    ) -> tuple[TrackerState, Tracks]:
        """Advance the tracker by one frame (the module docstring's six steps).

        Parameters
        ----------
        state : TrackerState
            The state after the previous frame (``TrackerState()`` before the first).
        detections : Boxes3D
            This frame's detections in the world frame (the centres' x, y,
            lengths, widths and yaws are used; the scores, where given, rank
            the births: without them all rank alike, in detection order).
        time_s : float
            This frame's time, later than the previous frame's.
        observer_xy_m : array_like, shape (2,)
            Where the ego's sensors look from (world frame): which face of an
            object is the near one.
        ego_speed_mps : float
            The ego's speed along the lane (the lane-flow prior's fallback).

        Returns
        -------
        TrackerState, Tracks
        """
        config = self.config
        if not (isinstance(time_s, int | float) and math.isfinite(time_s)):
            raise InputError(f"time_s: must be a finite number, got {time_s!r}")
        if state.time_s is not None and time_s <= state.time_s:
            raise InputError(f"time_s: must increase, got {time_s:g} after {state.time_s:g}")
        if len(state) and state.hits.shape[1] != config.confirm_window:
            raise InputError("TrackerState: built with another confirm_window than the config")
        observer_x = float(np.asarray(observer_xy_m, dtype=float)[0])
        variance = config.measurement_variance

        # 1. predict, and put each anchor on the face its centre now shows the observer
        dt = 0.0 if state.time_s is None else time_s - state.time_s
        mean, covariance = predict(state.mean, state.covariance, dt, config)
        box = state.box_m.copy()
        reach = along_reach(box)
        side = np.where(mean[:, 0, 0] + state.side * reach >= observer_x, 1, -1).astype(np.int8)
        mean[:, 0, 0] += (state.side - side) * reach

        # 2-3. one box per object; each box's anchor on each track's face; gated
        # Mahalanobis costs
        detected_box = np.column_stack([detections.sizes[:, :2], detections.yaw])
        if self.lane_center_y_m:  # a straight road along world x
            detected_box[:, 2] = road_aligned(detected_box[:, 2], config.max_yaw_to_road_rad)
        centres = detections.centers[:, :2]
        facing = np.where(centres[:, 0] >= observer_x, 1, -1).astype(np.int8)
        detected_anchor = anchors(centres, detected_box, facing)
        if config.one_box_per_object:
            scores = np.zeros(len(detections)) if detections.scores is None else detections.scores
            first = first_boxes(
                np.stack([centres, detected_anchor], axis=1),
                np.column_stack([centres, detected_box]),
                scores,
            )
        else:
            first = np.ones(len(detections), bool)
        detected_reach = along_reach(detected_box)
        z = np.repeat(centres[None], len(state), axis=0)  # (T, D, 2)
        z[..., 0] -= side[:, None] * detected_reach[None, :]
        innovation = z - mean[:, None, :, 0]
        s = covariance[:, None, :, 0, 0] + variance  # (T, 1, 2)
        cost = (innovation**2 / s).sum(axis=2)
        allowed = (cost <= config.gate_chi2) & first[None, :]
        owner = associate(cost, allowed, config.gate_chi2)
        matched, taken = owner[owner >= 0], np.flatnonzero(owner >= 0)

        # 4. update the assigned tracks; bound the lateral speed
        mean[matched], covariance[matched] = update(
            mean[matched], covariance[matched], innovation[matched, taken], variance
        )
        mean[:, 1, 1] = np.clip(mean[:, 1, 1], -config.max_lateral_speed_mps,
                                config.max_lateral_speed_mps)  # fmt: skip
        if config.forward_only:  # a braking track stops; it does not reverse
            backwards = mean[:, 0, 1] < 0.0
            mean[backwards, 0, 1] = 0.0
            mean[backwards, 0, 2] = np.maximum(mean[backwards, 0, 2], 0.0)
        beyond = off_road(mean[:, 1, 0], self.lane_center_y_m, self.lane_width_m)
        mean[beyond, 1, 1] = np.clip(mean[beyond, 1, 1], -config.off_road_lateral_speed_mps,
                                     config.off_road_lateral_speed_mps)  # fmt: skip
        box[matched] = detected_box[taken]
        hit = np.zeros(len(state), bool)
        hit[matched] = True

        # 5. new tracks from the first boxes no track took, with a velocity prior
        unassigned = np.ones(len(detections), bool)
        unassigned[taken] = False
        fresh = np.flatnonzero(unassigned & first)
        new_side = facing[fresh]
        new_mean, new_covariance = self._births(detected_anchor[fresh], state, mean, ego_speed_mps)

        # 6. confirmation, misses and deletion
        m = config.confirm_window
        hits = np.concatenate([state.hits.reshape(-1, m)[:, 1:], hit[:, None]], axis=1)
        new_hits = np.zeros((len(fresh), m), bool)
        new_hits[:, -1] = True
        all_hits = np.concatenate([hits, new_hits])
        age = np.concatenate([state.age + 1, np.zeros(len(fresh), np.int64)])
        missed = np.concatenate(
            [np.where(hit, 0, state.missed + 1), np.zeros(len(fresh), np.int64)]
        )
        confirmed = np.concatenate([state.confirmed, np.zeros(len(fresh), bool)]) | (
            all_hits.sum(axis=1) >= config.confirm_hits
        )
        keep = np.where(confirmed, missed <= config.max_missed_frames, age < m - 1)
        detection = np.concatenate([np.full(len(state), -1, np.int64), fresh])
        detection[matched] = taken
        ids = np.concatenate([state.track_ids, state.next_id + np.arange(len(fresh))])
        mean = np.concatenate([mean, new_mean])
        covariance = np.concatenate([covariance, new_covariance])
        side = np.concatenate([side, new_side])
        box = np.concatenate([box, detected_box[fresh]])
        new_state = TrackerState(
            ids[keep],
            mean[keep],
            covariance[keep],
            side[keep],
            box[keep],
            all_hits[keep],
            age[keep],
            missed[keep],
            confirmed[keep],
            state.next_id + len(fresh),
            float(time_s),
        )
        return new_state, reported(new_state, detection[keep])

    def _births(self, anchor_xy, state, predicted_mean, ego_speed_mps):
        """Mean (f, 2, 3) and covariance (f, 2, 3, 3) of new tracks at the given anchors."""
        config = self.config
        f = len(anchor_xy)
        if config.velocity_prior == "stationary":
            speed = np.zeros(f)
        else:
            flowing = state.confirmed
            speed = lane_flow(
                anchor_xy[:, 1],
                predicted_mean[flowing, 1, 0],
                predicted_mean[flowing, 0, 1],
                self.lane_center_y_m,
                self.lane_width_m,
                ego_speed_mps,
            )
        mean = np.zeros((f, 2, 3))
        mean[:, :, 0] = anchor_xy
        mean[:, 0, 1] = speed
        covariance = np.zeros((f, 2, 3, 3))
        covariance[:, :, 0, 0] = config.measurement_variance
        covariance[:, 0, 1, 1] = config.prior_speed_sigma_mps**2
        covariance[:, 1, 1, 1] = config.prior_lateral_speed_sigma_mps**2
        covariance[:, 0, 2, 2] = config.prior_accel_sigma_mps2**2
        return mean, covariance


def inside_footprint(xy: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """Whether each point lies within each footprint, shape (n, k).

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
    footprint : ndarray, shape (k, 5)
        Centre x, y, length, width (m) and yaw (rad) of each footprint.
    """
    d = xy[:, None, :] - footprint[None, :, :2]
    c, s = np.cos(footprint[:, 4]), np.sin(footprint[:, 4])
    along = d[..., 0] * c + d[..., 1] * s
    across = -d[..., 0] * s + d[..., 1] * c
    return (np.abs(along) <= footprint[:, 2] / 2) & (np.abs(across) <= footprint[:, 3] / 2)


def first_boxes(marks: np.ndarray, footprint: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Which boxes are each the first on its object (module docstring, step 3): taken in
    order of score, a box none of whose marks (centre, anchor) lies within a box already
    taken, and within whose footprint no mark of a box already taken lies.

    Two vehicles cannot overlap that far, so a box that fails is a second box on an
    object already boxed (a detector's duplicate or fragment), the suppression a
    detector's non-maximum suppression makes, at the depth where no two vehicles reach.

    Parameters
    ----------
    marks : ndarray, shape (D, 2, 2)
        Each box's centre and anchor.
    footprint : ndarray, shape (D, 5)
        The boxes' footprints (:func:`inside_footprint`).
    scores : ndarray, shape (D,)
        Ties keep the boxes' order.

    Returns
    -------
    ndarray of bool, shape (D,)
    """
    d = len(scores)
    # [i, j]: a mark of box i lies within box j, or one of j's within i
    inside = inside_footprint(marks.reshape(-1, 2), footprint).reshape(d, 2, d).any(axis=1)
    conflict = inside | inside.T
    np.fill_diagonal(conflict, False)
    first = np.ones(d, bool)
    if not conflict.any():
        return first
    first[:] = False
    for i in np.argsort(-np.asarray(scores), kind="stable"):
        first[i] = not (conflict[i] & first).any()
    return first


def reported(state: TrackerState, detection: np.ndarray) -> Tracks:
    """The confirmed tracks of ``state`` as the planner sees them (``detection``: rows, -1)."""
    rows = np.flatnonzero(state.confirmed)
    centre = state.mean[rows, :, 0].copy()
    centre[:, 0] += state.side[rows] * along_reach(state.box_m[rows])
    return Tracks(
        state.track_ids[rows],
        centre,
        state.box_m[rows],
        state.mean[rows, :, 1],
        np.sqrt(state.covariance[rows, :, 1, 1]),
        state.mean[rows, :, 2],
        np.sqrt(state.covariance[rows, :, 2, 2]),
        detection[rows],
    )

"""Longitudinal control of the ego: in-path selection, IDM following, emergency braking, actuation.

Pure functions on frozen values, called once per 10 Hz LiDAR frame by the
closed loop (and, on ground truth, by its shadow oracle):

1. :func:`in_path` keeps the obstacles whose footprint overlaps the ego's lane
   corridor ahead: a straight strip ``|y| <= half width`` in the vehicle frame
   (x forward, y left, origin at the rear axle on the ground), from the front
   bumper to ``lookahead_m`` beyond it. The test is on the whole rotated box,
   not its centre, so a car straddling the lane line counts; the gap is from
   the front bumper to the box's nearest point.
2. :func:`plan` follows the in-path obstacles with the Intelligent Driver
   Model (IDM, Treiber, Hennecke and Helbing, "Congested traffic states in
   empirical observations and microscopic simulations", Phys. Rev. E 62,
   1805, 2000):

       a_IDM = a [1 - (v / v0)^delta - (s* / s)^2]
       s*    = s0 + max(0, v T + v dv / (2 sqrt(a b)))

   with v the ego speed, v0 the desired speed, s the bumper-to-bumper gap,
   dv = v - v_obstacle the closing speed, a the ego's maximum acceleration
   and b its comfortable deceleration. Each in-path obstacle gives one
   a_IDM; the smallest wins, and its id is the ``cause_id`` of the command
   (the detection a brake is attributed to). When the time to collision
   TTC = s / dv (dv > 0) of any in-path obstacle falls below
   ``emergency_ttc_s``, the command is an emergency brake at the maximum
   deceleration. The command is clipped to the ego's limits.
3. :func:`actuate` turns the command into the applied acceleration: a dead
   time of ``delay_s`` (reaction plus actuation, whole frames) and a jerk
   limit. Changes toward a target within the comfort band move at most
   ``jerk_mps3``; a target braking harder than comfortable (IDM's strong
   braking or an emergency brake) builds up at ``brake_jerk_mps3``, the
   rate of the brake system rather than a comfort choice.

An obstacle's speed is its speed along the ego's heading (m/s, absolute).
NaN means unknown (a detector gives no velocity; a tracker needs two frames)
and is treated as stationary: the conservative choice a production AEB
makes for an object it cannot yet measure, since a stopped object is the
one that needs the most braking.

Ego limits (:data:`EGO_LIMITS`) and their sources:

* ``car``: nuPlan's comfort bounds from the nuPlan devkit's simulation metric
  configuration (``ego_lon_acceleration``: longitudinal acceleration within
  [-4.05, 2.40] m/s^2; ``ego_lon_jerk``: |jerk| <= 4.13 m/s^3;
  ``time_to_collision_within_bound``: TTC >= 0.95 s, the default
  ``emergency_ttc_s``). Hard brake at 6 m/s^2: the deceleration at which
  UN Regulation 13-H's emergency braking signal switches on for M1/N1
  vehicles. Maximum 8 m/s^2 (0.82 g): what a car with ABS brakes reaches on
  dry asphalt, above R13-H's minimum of 6.43 m/s^2 mean fully developed
  deceleration, and the floor of ``TrafficConfig.accel_range_mps2`` so
  highway-env applies it unclipped. Brake build-up 20 m/s^3 (full braking in
  0.4 s) and a 0.2 s delay (one frame of processing, one of hydraulic
  actuation) are engineering choices.
* ``van`` (the paper's Kia Carnival, an M1 vehicle): the car's comfort
  bounds (they bound what seated, belted passengers accept), hard brake at
  the same R13-H level, maximum 7 m/s^2 for the heavier, taller body (still
  above R13-H's 6.43), built up in 0.4 s.
* ``bus`` (a 12 m city bus with standing passengers): Krasna et al., "Human
  Response to Longitudinal Perturbations of Standing Passengers on Public
  Transport During Regular Operation", Front. Bioeng. Biotechnol. 9:680883
  (2021): of two braking pulses of a typical bus, 1.0 m/s^2 let standing
  volunteers keep their balance without a step, 2.5 m/s^2 did not; 2.5 is
  the hard-brake level. Their gentler acceleration pulse, 1.5 m/s^2, is the
  maximum acceleration. Comfortable deceleration 1.5 m/s^2: the "medium"
  level of Karekla and Tyler ("Reducing non-collision injuries aboard buses:
  passenger balance whilst walking on the lower deck", UCL, 2018), inside
  the range of regular London bus service. Maximum 4 m/s^2: UN Regulation 13
  treats 4 m/s^2 as emergency braking for M2/M3 vehicles (its emergency
  braking signal threshold); the service brake could do more (R13's type-0
  test asks 5 m/s^2 of M3), at the price of throwing standing passengers.
  Jerk 2 m/s^3 is a choice, half the car's (de Graaf and van Weperen, Ned.
  Tijdschr. Geneeskd. 139:377, 1995, found both the jerk and the level of
  tram, bus and metro accelerations unmanageable without support, and
  recommend limiting the jerk); brake build-up 8 m/s^3 (4 m/s^2 in 0.5 s)
  and a 0.3 s delay reflect air brakes, whose response time R13 allows up to
  0.6 s to 75 % pressure. The R13 figures for M2/M3 (4 m/s^2, 5 m/s^2,
  0.6 s) are as commonly cited; the regulation's current text was not
  re-read for these defaults.

IDM parameters: s0 = 2 m and delta = 4 as in Treiber et al. (2000); time
headway T = 1.5 s, highway-env's own IDM value (``TIME_WANTED``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from adathresh.types import Boxes3D, InputError, frozen_array
from sim.checks import Range, count, number, validate


# ------------------------------------------------------------------ limits
@dataclass(frozen=True)
class EgoLimits:
    """Longitudinal limits of one ego type (all magnitudes, positive).

    Decelerations must not decrease from comfort to hard brake to maximum.

    Attributes
    ----------
    name : str
        Ego type (``car``, ``van``, ``bus``).
    max_accel_mps2 : float
        Largest forward acceleration commanded; IDM's ``a``.
    comfort_decel_mps2 : float
        Largest comfortable deceleration; IDM's ``b``, and the level beyond
        which a brake counts as a brake event in the safety metrics.
    hard_brake_decel_mps2 : float
        Deceleration at or beyond which a sustained brake is a hard brake.
    max_decel_mps2 : float
        Emergency deceleration; every command is clipped to it.
    jerk_mps3 : float
        Largest rate of change of the applied acceleration within the
        comfort band.
    brake_jerk_mps3 : float
        Build-up rate of a brake beyond comfort (the brake system's), at
        least ``jerk_mps3``.
    delay_s : float
        Reaction plus actuation dead time, applied in whole frames.
    """

    name: str
    max_accel_mps2: float
    comfort_decel_mps2: float
    hard_brake_decel_mps2: float
    max_decel_mps2: float
    jerk_mps3: float
    brake_jerk_mps3: float
    delay_s: float

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"EgoLimits.name: must be a non-empty string, got {self.name!r}")
        positive = Range(0.0, 100.0, open_low=True)
        validate(
            self,
            {name: positive for name in _RATES} | {"delay_s": Range(0.0, 2.0)},
        )
        for lower, upper in _ORDERED:
            if getattr(self, lower) > getattr(self, upper):
                raise InputError(
                    f"EgoLimits.{lower}: must not exceed {upper} = {getattr(self, upper):g}, "
                    f"got {getattr(self, lower):g}"
                )


_RATES = (
    "max_accel_mps2",
    "comfort_decel_mps2",
    "hard_brake_decel_mps2",
    "max_decel_mps2",
    "jerk_mps3",
    "brake_jerk_mps3",
)
_ORDERED = (  # (smaller, larger) pairs
    ("comfort_decel_mps2", "hard_brake_decel_mps2"),
    ("hard_brake_decel_mps2", "max_decel_mps2"),
    ("jerk_mps3", "brake_jerk_mps3"),
)

EGO_LIMITS: Mapping[str, EgoLimits] = MappingProxyType(
    {
        limits.name: limits
        for limits in (
            EgoLimits("car", 2.40, 4.05, 6.0, 8.0, 4.13, 20.0, 0.2),
            EgoLimits("van", 2.40, 4.05, 6.0, 7.0, 4.13, 17.5, 0.2),
            EgoLimits("bus", 1.5, 1.5, 2.5, 4.0, 2.0, 8.0, 0.3),
        )
    }
)
"""Limits by ego type; the module docstring gives the source of every value."""


def ego_limits(name: str) -> EgoLimits:
    """The limits of an ego type, or :class:`InputError` listing the valid ones."""
    try:
        return EGO_LIMITS[name]
    except (KeyError, TypeError):
        raise InputError(f"ego type: unknown {name!r}; valid: {', '.join(EGO_LIMITS)}") from None


# ------------------------------------------------------------------ planner
@dataclass(frozen=True)
class PlannerConfig:
    """The planner's configuration, validated on construction.

    Attributes
    ----------
    limits : EgoLimits
        The ego type's limits (IDM's a and b come from them).
    desired_speed_mps : float
        IDM's desired speed v0, in (0, 40] m/s.
    ego_front_m : float
        Rear axle (the vehicle-frame origin) to the front bumper, m.
    ego_width_m : float
        Body width, m.
    corridor_margin_m : float
        Added to each side of the body for the lane corridor: the corridor
        half-width is ``ego_width_m / 2 + corridor_margin_m`` (1.4 m for the
        car, inside half of a 3.5 m lane).
    lookahead_m : float
        Corridor length beyond the front bumper, m.
    time_headway_s : float
        IDM's time headway T, s.
    jam_gap_m : float
        IDM's minimum bumper gap s0, m.
    idm_delta : float
        IDM's acceleration exponent.
    emergency_ttc_s : float
        Emergency brake below this time to collision, s.
    hold_speed_mps : float
        Standstill hold (:func:`standstill_hold`) engages when braking brings
        the ego below this speed.
    resume_speed_mps : float
        The hold releases when an in-path obstacle moves away faster than this.
    hold_decel_mps2 : float
        Brake command while holding.
    """

    limits: EgoLimits = field(default_factory=lambda: EGO_LIMITS["car"])
    desired_speed_mps: float = 25.0
    ego_front_m: float = 3.6  # car_1x32: half of 4.5 m plus the 1.35 m axle offset
    ego_width_m: float = 1.8
    corridor_margin_m: float = 0.5
    lookahead_m: float = 150.0
    time_headway_s: float = 1.5
    jam_gap_m: float = 2.0
    idm_delta: float = 4.0
    emergency_ttc_s: float = 0.95
    hold_speed_mps: float = 0.5
    resume_speed_mps: float = 1.0
    hold_decel_mps2: float = 1.0

    def __post_init__(self):
        if not isinstance(self.limits, EgoLimits):
            raise InputError(f"PlannerConfig.limits: expected EgoLimits, got {self.limits!r}")
        validate(
            self,
            {
                "desired_speed_mps": Range(0.0, 40.0, open_low=True),
                "ego_front_m": Range(0.0, 20.0, open_low=True),
                "ego_width_m": Range(0.0, 5.0, open_low=True),
                "corridor_margin_m": Range(0.0, 3.0),
                "lookahead_m": Range(0.0, 500.0, open_low=True),
                "time_headway_s": Range(0.0, 5.0, open_low=True),
                "jam_gap_m": Range(0.0, 20.0),
                "idm_delta": Range(1.0, 10.0),
                "emergency_ttc_s": Range(0.0, 10.0),
                "hold_speed_mps": Range(0.0, 5.0),
                "resume_speed_mps": Range(0.0, 10.0),
                "hold_decel_mps2": Range(0.0, 10.0),
            },
        )

    @property
    def corridor_half_width_m(self) -> float:
        return self.ego_width_m / 2 + self.corridor_margin_m

    @classmethod
    def for_rig(cls, rig, ego_type: str, **overrides) -> PlannerConfig:
        """The configuration for a :class:`sim.lidar.Rig`'s body and an ego type.

        The front bumper sits ``vehicle_length_m / 2 - reference_x_m`` ahead of
        the rig's reference point (its rear axle).
        """
        return cls(
            limits=ego_limits(ego_type),
            ego_front_m=rig.vehicle_length_m / 2 - rig.reference_x_m,
            ego_width_m=rig.vehicle_width_m,
            **overrides,
        )


@dataclass(frozen=True)
class Obstacles:
    """Obstacle footprints in the ego vehicle frame (x forward, y left, rear axle origin).

    Attributes
    ----------
    x_m, y_m : ndarray, shape (n,), float64
        Footprint centre, m.
    length_m, width_m : ndarray, shape (n,), float64
        Footprint size along and across the obstacle's heading, m, > 0.
    yaw_rad : ndarray, shape (n,), float64
        Heading relative to the ego's, from +x toward +y.
    speed_mps : ndarray, shape (n,), float64
        Speed along the ego's heading, m/s, absolute; NaN = unknown, treated
        as stationary.
    ids : ndarray, shape (n,), int64
        The caller's ids (a detection index, a track id, an actor id),
        reported back as the cause of a brake.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    ids: np.ndarray

    def __post_init__(self):
        n = len(np.atleast_1d(self.x_m))
        for name in ("x_m", "y_m", "length_m", "width_m", "yaw_rad"):
            arr = frozen_array(getattr(self, name), f"Obstacles.{name}", np.float64, (n,))
            object.__setattr__(self, name, arr)
        if (self.length_m <= 0).any() or (self.width_m <= 0).any():
            raise InputError("Obstacles.length_m, width_m: every size must be > 0")
        speed = frozen_array(self.speed_mps, "Obstacles.speed_mps", np.float64, (n,), finite=False)
        if np.isinf(speed).any():
            raise InputError("Obstacles.speed_mps: must be finite or NaN (unknown), got infinity")
        object.__setattr__(self, "speed_mps", speed)
        ids = np.asarray(self.ids)
        if ids.size and ids.dtype.kind not in "iu":
            raise InputError(f"Obstacles.ids: must be integers, got dtype {ids.dtype}")
        object.__setattr__(self, "ids", frozen_array(ids, "Obstacles.ids", np.int64, (n,)))

    def __len__(self) -> int:
        return len(self.x_m)

    @classmethod
    def empty(cls) -> Obstacles:
        none = np.zeros(0)
        return cls(none, none, none, none, none, none, np.zeros(0, np.int64))

    @classmethod
    def from_boxes(cls, boxes: Boxes3D, ids=None, speed_mps=None) -> Obstacles:
        """Footprints of boxes already in the vehicle frame.

        ``ids`` default to the box indices, ``speed_mps`` to unknown (NaN).
        """
        n = len(boxes)
        return cls(
            boxes.centers[:, 0],
            boxes.centers[:, 1],
            boxes.sizes[:, 0],
            boxes.sizes[:, 1],
            boxes.yaw,
            np.full(n, np.nan) if speed_mps is None else speed_mps,
            np.arange(n) if ids is None else ids,
        )

    @classmethod
    def from_world(
        cls,
        x_m,
        y_m,
        length_m,
        width_m,
        yaw_rad,
        velocity_mps,
        ids,
        vehicle_to_world: np.ndarray,
    ) -> Obstacles:
        """Footprints given in the world frame, moved into the ego's vehicle frame.

        For the oracle (every actor's true box and velocity) and for tracked
        detections (world-frame boxes, track velocities).

        Parameters
        ----------
        x_m, y_m, length_m, width_m, yaw_rad : array_like, shape (n,)
            World-frame footprints.
        velocity_mps : array_like, shape (n, 2)
            World-frame velocities (NaN rows: unknown); the speed kept is the
            component along the ego's heading.
        ids : array_like of int, shape (n,)
        vehicle_to_world : ndarray, shape (4, 4)
            The ego's pose (vehicle frame to world), level.
        """
        pose = frozen_array(vehicle_to_world, "vehicle_to_world", np.float64, (4, 4))
        heading = pose[:2, 0]  # the vehicle frame's x axis in the world
        ego_yaw = math.atan2(heading[1], heading[0])
        offset = np.column_stack([x_m, y_m]) - pose[:2, 3]
        along, across = offset @ heading, offset @ [-heading[1], heading[0]]
        yaw = np.asarray(yaw_rad, dtype=float) - ego_yaw
        velocity = np.asarray(velocity_mps, dtype=float).reshape(-1, 2)
        return cls(
            along,
            across,
            length_m,
            width_m,
            np.arctan2(np.sin(yaw), np.cos(yaw)),
            velocity @ heading,
            ids,
        )


@dataclass(frozen=True)
class Plan:
    """One frame's longitudinal decision.

    Attributes
    ----------
    accel_mps2 : float
        Commanded acceleration, within the ego's limits.
    emergency : bool
        The command is an emergency brake (TTC below the threshold).
    cause_id : int
        Id of the obstacle that set the command (smallest IDM acceleration,
        or smallest TTC in an emergency); -1 on a free road.
    gap_m : float
        Bumper gap to the nearest in-path obstacle; inf if none.
    ttc_s : float
        Smallest time to collision over the in-path obstacles; inf if none
        is closing.
    """

    accel_mps2: float
    emergency: bool
    cause_id: int
    gap_m: float
    ttc_s: float


def footprint_reach(obstacles: Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Half-extents along x and y of each rotated footprint, m, shape (n,) each."""
    c, s = np.abs(np.cos(obstacles.yaw_rad)), np.abs(np.sin(obstacles.yaw_rad))
    half_length, half_width = obstacles.length_m / 2, obstacles.width_m / 2
    return c * half_length + s * half_width, s * half_length + c * half_width


def in_path(obstacles: Obstacles, config: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Which obstacles overlap the lane corridor ahead, and their bumper gaps.

    A rectangle meets the strip ``|y| <= corridor_half_width_m`` exactly when
    its projection on y does (both are convex), so the overlap test is exact
    for any yaw. The gap runs from the front bumper to the footprint's
    nearest point; for a yawed box straddling the corridor edge that point
    can lie just outside the corridor, which shortens the gap by at most
    ``width * |sin(yaw)|`` (the conservative side).

    Returns
    -------
    mask : ndarray of bool, shape (n,)
        The footprint overlaps the corridor, reaches beyond the front bumper
        and starts within the lookahead.
    gap_m : ndarray, shape (n,)
        Front bumper to the footprint's nearest point, 0 where the footprint
        reaches behind the bumper (it overlaps the ego); inf where not in path.
    """
    reach_x, reach_y = footprint_reach(obstacles)
    near = obstacles.x_m - reach_x
    front = config.ego_front_m
    mask = (
        (np.abs(obstacles.y_m) - reach_y <= config.corridor_half_width_m)
        & (obstacles.x_m + reach_x > front)
        & (near <= front + config.lookahead_m)
    )
    return mask, np.where(mask, np.maximum(near - front, 0.0), np.inf)


def touches_ego(obstacles: Obstacles, config: PlannerConfig, ego_length_m: float) -> np.ndarray:
    """Which footprints overlap (or touch) the ego's own, by separating axes.

    The ego's footprint is the rectangle from ``ego_front_m - ego_length_m`` to
    ``ego_front_m`` along x, ``ego_width_m`` wide. Two rectangles are apart
    exactly when their projections on one of the four edge normals are
    apart; this is the collision test of the safety metrics ("our own box
    overlap"), counting the ego being hit from behind or the side too.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    length = number("ego_length_m", ego_length_m, 0.0, 50.0, open_low=True)
    half_x, half_y = length / 2, config.ego_width_m / 2
    dx = obstacles.x_m - (config.ego_front_m - half_x)  # from the ego's centre
    dy = obstacles.y_m
    c, s = np.cos(obstacles.yaw_rad), np.sin(obstacles.yaw_rad)
    reach_x, reach_y = footprint_reach(obstacles)
    ego_along = half_x * np.abs(c) + half_y * np.abs(s)  # the ego projected on the box's axes
    ego_across = half_x * np.abs(s) + half_y * np.abs(c)
    return (
        (np.abs(dx) <= half_x + reach_x)
        & (np.abs(dy) <= half_y + reach_y)
        & (np.abs(dx * c + dy * s) <= obstacles.length_m / 2 + ego_along)
        & (np.abs(-dx * s + dy * c) <= obstacles.width_m / 2 + ego_across)
    )


def plan(obstacles: Obstacles, ego_speed_mps: float, config: PlannerConfig) -> Plan:
    """IDM following of the in-path obstacles, with emergency braking on low TTC.

    Parameters
    ----------
    obstacles : Obstacles
        Everything perceived this frame, in the vehicle frame.
    ego_speed_mps : float
        Current ego speed, >= 0.
    config : PlannerConfig

    Returns
    -------
    Plan
    """
    v = number("ego_speed_mps", ego_speed_mps, 0.0, 100.0)
    limits = config.limits
    a, b, brake = limits.max_accel_mps2, limits.comfort_decel_mps2, limits.max_decel_mps2
    free = a * (1.0 - (v / config.desired_speed_mps) ** config.idm_delta)
    mask, gaps = in_path(obstacles, config)
    if not mask.any():
        return Plan(min(max(free, -brake), a), False, -1, math.inf, math.inf)

    gap, speed = gaps[mask], obstacles.speed_mps[mask]
    closing = v - np.where(np.isnan(speed), 0.0, speed)  # unknown speed = stationary
    desired = config.jam_gap_m + np.maximum(
        0.0, v * config.time_headway_s + v * closing / (2.0 * math.sqrt(a * b))
    )
    idm = free - a * (desired / np.maximum(gap, 1e-3)) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0.0, gap / closing, np.inf)
    ttc[gap <= 0.0] = 0.0
    worst = int(np.argmin(ttc))
    emergency = bool(ttc[worst] < config.emergency_ttc_s)
    binding = worst if emergency else int(np.argmin(idm))
    accel = -brake if emergency else min(max(float(idm[binding]), -brake), a)
    return Plan(
        accel, emergency, int(obstacles.ids[mask][binding]), float(gap.min()), float(ttc[worst])
    )


@dataclass(frozen=True)
class HoldState:
    """Whether the ego is holding at standstill (:func:`standstill_hold`)."""

    holding: bool = False


def standstill_hold(
    decision: Plan,
    state: HoldState,
    obstacles: Obstacles,
    ego_speed_mps: float,
    applied_mps2: float,
    config: PlannerConfig,
) -> tuple[Plan, HoldState]:
    """ACC stop-and-go: once braked to a stop, stay stopped until the obstacle drives off.

    The hold engages when braking (``applied_mps2`` < 0) has brought the ego
    below ``hold_speed_mps``; while it holds,
    the command is at most ``-hold_decel_mps2``, whatever perception shows,
    until an in-path obstacle is seen moving away faster than
    ``resume_speed_mps`` (the lead drives off). A production ACC holds the
    same way and waits for the driver, since an obstacle right in front can
    leave the sensors' view (the roof sensor's blind zone over the bonnet)
    without having left. A phantom stop therefore stays a stop.

    Parameters
    ----------
    decision : Plan
        This frame's :func:`plan`.
    state : HoldState
    obstacles : Obstacles
        What ``decision`` was planned on.
    ego_speed_mps : float
    applied_mps2 : float
        The acceleration the actuator applied during the previous frame.
    config : PlannerConfig

    Returns
    -------
    Plan, HoldState
    """
    mask, _ = in_path(obstacles, config)
    if state.holding:
        if (mask & (obstacles.speed_mps > config.resume_speed_mps)).any():
            return decision, HoldState(False)
        accel = min(decision.accel_mps2, -config.hold_decel_mps2)
        return Plan(
            accel, decision.emergency, decision.cause_id, decision.gap_m, decision.ttc_s
        ), state
    if ego_speed_mps < config.hold_speed_mps and applied_mps2 < 0.0:
        return decision, HoldState(True)
    return decision, state


# ---------------------------------------------------------------- actuation
@dataclass(frozen=True)
class ActuatorState:
    """The actuator between two frames.

    Attributes
    ----------
    accel_mps2 : float
        Acceleration being applied, m/s^2.
    pending : tuple of float
        Commands still inside the dead time, oldest first.
    """

    accel_mps2: float = 0.0
    pending: tuple[float, ...] = ()


def delay_steps(delay_s: float, dt_s: float) -> int:
    """The dead time in whole frames of ``dt_s`` (rounded to the nearest)."""
    dt = number("dt_s", dt_s, 0.0, 10.0, open_low=True)
    return count("delay steps", round(delay_s / dt))


def actuate(
    state: ActuatorState, command_mps2: float, limits: EgoLimits, dt_s: float
) -> ActuatorState:
    """Advance the actuator by one frame.

    The command issued at frame k becomes the target at frame k + n, n =
    ``delay_steps(limits.delay_s, dt_s)``; until the dead time is filled the
    current acceleration is held. The applied acceleration moves toward the
    target by at most ``jerk * dt``: ``brake_jerk_mps3`` when the target
    brakes harder than ``comfort_decel_mps2``, else ``jerk_mps3``.

    Parameters
    ----------
    state : ActuatorState
    command_mps2 : float
        This frame's command; clipped to ``[-max_decel, max_accel]``.
    limits : EgoLimits
    dt_s : float
        Frame period, s.

    Returns
    -------
    ActuatorState
        ``accel_mps2`` is the acceleration to apply during this frame.
    """
    n = delay_steps(limits.delay_s, dt_s)
    if len(state.pending) > n:
        raise InputError(
            f"ActuatorState.pending: holds {len(state.pending)} commands, the delay only {n}"
        )
    command = number("command_mps2", command_mps2, -1e3, 1e3)
    queue = (*state.pending, min(max(command, -limits.max_decel_mps2), limits.max_accel_mps2))
    if len(queue) > n:
        target, queue = queue[0], queue[1:]
    else:
        target = state.accel_mps2
    braking_hard = target < -limits.comfort_decel_mps2
    max_step = (limits.brake_jerk_mps3 if braking_hard else limits.jerk_mps3) * dt_s
    step = min(max(target - state.accel_mps2, -max_step), max_step)
    return ActuatorState(state.accel_mps2 + step, queue)

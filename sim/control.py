"""Longitudinal control of the ego: in-path selection, ACC, staged emergency braking, actuation.

Pure functions on frozen values, called once per 10 Hz LiDAR frame by the
closed loop (and, on ground truth, by its shadow oracle). :func:`plan` is a
production-like longitudinal stack in four parts:

1. **In path** (:func:`in_path`): the obstacles whose footprint overlaps the
   ego's lane corridor ahead (a straight strip ``|y| <= half width`` in the
   vehicle frame: x forward, y left, origin at the rear axle on the
   ground, from the front bumper to ``lookahead_m`` beyond it) now, or will
   enter it within ``path_horizon_s`` at their lateral speed (nuPlan's TTC
   metric looks 3 s ahead; ``time_to_collision_within_bound``) while still
   ahead of the front bumper. A car cutting in counts before it crosses the
   line; a car in the next lane holding its lane does not.
   The test is on the whole rotated box, not its centre; the gap is from
   the front bumper to the box's nearest point.
2. **ACC** (:func:`idm_acceleration`): the Intelligent Driver Model
   (Treiber, Hennecke and Helbing, "Congested traffic states in empirical
   observations and microscopic simulations", Phys. Rev. E 62, 1805, 2000)

       a_IDM = a [1 - (v / v0)^delta - (s* / s)^2]
       s*    = s0 + max(0, v T + v dv / (2 sqrt(a b)))

   with v the ego speed, v0 the desired speed, s the bumper gap, dv the
   closing speed, a the maximum acceleration and b the comfortable
   deceleration. The smallest a_IDM over the in-path obstacles wins; its id
   is the ``cause_id``. ACC's authority ends at the comfort bound
   (``acc_limited``): ISO 15622 limits an ACC's automatic deceleration to a
   few m/s^2 (3.5 averaged over 2 s above 20 m/s, as commonly cited) and
   leaves harder braking to the driver and to emergency braking; here the
   bound is the ego type's comfort deceleration (nuPlan's 4.05 m/s^2 for the
   car).
3. **Staged emergency braking (AEB)**, after Mercedes-Benz's PRE-SAFE Brake
   (Mercedes-Benz TechCenter, "PRE-SAFE Brake"; Daimler press release,
   12 Nov 2008): partial braking at about 0.4 g (4 m/s^2, about 40 % of the
   brake force) from about 1.6 s before the collision, full braking from
   about 0.6 s before it. A stage engages when *the same* in-path obstacle
   has a TTC below the stage's threshold in ``aeb_frames`` consecutive frames
   (2: one frame's box is no reason to brake a car at 8 m/s^2), and is in
   the corridor: the predicted path serves ACC, which answers a cut-in at
   comfort before it crosses the line, while AEB, as in production, brakes
   only for a target in the ego's lane (a car beside it whose box is drawn
   half a metre too close and whose lateral speed is a noisy estimate is no
   reason for a full brake), and only while the ego moves faster than
   ``hold_speed_mps`` (stopped 1.5 m behind a stopped car whose track still
   reads -0.5 m/s, braking harder moves nothing; the hold brakes); the partial
   stage brakes at ``aeb_partial_share`` of the maximum deceleration (half:
   4 m/s^2 for the car's 8, 2 m/s^2 for the bus's 4), the full stage at the
   maximum. The TTC of an obstacle is ``gap / closing speed``. With
   ``aeb_brake_threat`` the partial stage also engages, in the same way, when
   stopping behind the target needs more than the ACC's authority (the
   brake threat of Brännström, Coelingh and Sjöberg, "Model-based threat
   assessment for avoiding arbitrary vehicle collisions", IEEE T-ITS 11(3),
   2010: the constant deceleration that keeps ``s0`` of the gap, counting
   the target's own deceleration less ``decel_sigmas`` of its standard
   deviation, :func:`required_deceleration`), and brakes as hard as that
   needs, up to the maximum. A lead 40 m ahead at 25 m/s that brakes at
   6 m/s^2 needs 4.2 m/s^2 of the ego 1 s later (the ego at 22.9 m/s, the
   gap 35 m), where the closing speed alone (3.9 m/s) says 0.2: judged on
   the closing speed, the ego stayed at ACC's 4 m/s^2 until the TTC fell
   below 1.6 s, and hit the lead. And a bus (comfort 1.5 m/s^2, partial stage 2)
   that first sees a stopped car 49 m ahead at 14 m/s needs 2.1 m/s^2,
   which neither ACC nor a TTC-staged partial brake gives it until the full
   stage at 0.6 s, too late for its 4 m/s^2.
4. **Standstill hold** (ACC stop-and-go): once braking has brought the ego
   below ``hold_speed_mps`` (the command still braking), it holds at
   ``-hold_decel_mps2`` until an in-path
   obstacle drives off faster than ``resume_speed_mps`` or the path has been
   empty for ``hold_release_s`` (1 s: ten frames, longer than a track needs
   to be confirmed, so a real obstacle that flickers out of the detections
   is seen again before the ego moves).

:data:`STACKS` names two presets. ``production`` is the above. ``raw`` is how
the paper's field bus behaved and how this project's loop reacted before:
every kept detection acts from its first frame (the tracker's
:data:`sim.tracking.RAW_TRACKER`), IDM with the full brake authority, an
emergency brake at the maximum deceleration the first frame any in-path TTC
is below ``emergency_ttc_s`` (0.95 s, nuPlan's TTC bound), in-path judged
by the current box only, and a hold that only a lead driving off releases.

An obstacle's speed is its speed along the ego's heading (m/s, absolute);
NaN means unknown and is treated as stationary (a raw detection without
history). :func:`actuate` turns the command into the applied acceleration:
a dead time of ``delay_s`` (reaction plus actuation, whole frames) and a
jerk limit: within the comfort band it moves at most at ``jerk_mps3``; a
brake harder than comfortable builds up and is released at
``brake_jerk_mps3``, the rate of the brake system rather than a comfort
choice (a hard brake released at the comfort jerk would hang on for two
seconds after its cause is gone).

Ego limits (:data:`EGO_LIMITS`) and their sources:

* ``car``: nuPlan's comfort bounds from the nuPlan devkit's simulation metric
  configuration (``low_level/ego_lon_acceleration_statistics.yaml``:
  longitudinal acceleration within [-4.05, 2.40] m/s^2;
  ``ego_lon_jerk_statistics.yaml``: |jerk| <= 4.13 m/s^3;
  ``high_level/time_to_collision_within_bound_statistics.yaml``: TTC >=
  0.95 s, the raw stack's ``emergency_ttc_s``). Hard brake at 6 m/s^2: the
  deceleration at which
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
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType

import numpy as np

from adathresh.matching import footprint_half_extents
from adathresh.registry import checked_number, param, validate_fields
from adathresh.types import Boxes3D, InputError, frozen_array
from sim.tracking import RAW_TRACKER, TrackerConfig

FRAME_RATE_HZ = 10
"""LiDAR frames per second: the planner and the actuator run once per frame."""

FRAME_PERIOD_S = 1 / FRAME_RATE_HZ
"""The control loop's period, s (durations of whole frames: ``frames / FRAME_RATE_HZ``)."""


# ------------------------------------------------------------------ limits
def _rate(default: float, unit: str, doc: str):
    """A positive magnitude of :class:`EgoLimits` (at most 100)."""
    return param(default, unit, doc, low=0.0, high=100.0, low_open=True)


@dataclass(frozen=True)
class EgoLimits:
    """Longitudinal limits of one ego type (all magnitudes, positive; the defaults are
    the car's, :data:`EGO_LIMITS`).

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
    max_accel_mps2: float = _rate(2.4, "m/s^2", "largest forward acceleration")
    comfort_decel_mps2: float = _rate(4.05, "m/s^2", "largest comfortable deceleration")
    hard_brake_decel_mps2: float = _rate(6.0, "m/s^2", "a hard brake from here")
    max_decel_mps2: float = _rate(8.0, "m/s^2", "emergency deceleration")
    jerk_mps3: float = _rate(4.13, "m/s^3", "jerk within the comfort band")
    brake_jerk_mps3: float = _rate(20.0, "m/s^3", "build-up rate of a brake beyond comfort")
    delay_s: float = param(0.2, "s", "reaction plus actuation dead time", low=0.0, high=2.0)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"EgoLimits.name: must be a non-empty string, got {self.name!r}")
        validate_fields(self, "EgoLimits")
        for lower, upper in _ORDERED:
            if getattr(self, lower) > getattr(self, upper):
                raise InputError(
                    f"EgoLimits.{lower}: must not exceed {upper} = {getattr(self, upper):g}, "
                    f"got {getattr(self, lower):g}"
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
        The ego type's limits (IDM's a and b, the comfort, partial and full
        brake levels come from them).
    desired_speed_mps, ego_front_m, ego_width_m, corridor_margin_m, lookahead_m,
    time_headway_s, jam_gap_m, idm_delta
        IDM and the lane corridor (see :func:`in_path`); the corridor
        half-width is ``ego_width_m / 2 + corridor_margin_m`` (1.4 m for the
        car, inside half of a 3.5 m lane).
    path_horizon_s : float
        How far ahead in-path obstacles are predicted (0: the current box only).
    lateral_sigmas : float
        A lateral speed toward the corridor counts for the prediction only
        beyond this many of its standard deviations (a track's lateral speed
        of 0.4 +- 0.3 m/s is no evidence of a cut-in; 1.0 +- 0.2 is).
    decel_sigmas : float
        An obstacle's deceleration counts for the brake threat only beyond
        this many of its standard deviations (a track's -0.5 +- 1.1 m/s^2 on
        a lead at constant speed is no braking; -5 +- 1.1 is).
    acc_limited : bool
        ACC brakes at most at the comfort deceleration (False: IDM's command
        up to the maximum).
    aeb_partial_ttc_s, aeb_full_ttc_s : float
        TTC below which the partial and the full stage engage (0: no such stage).
    aeb_partial_share : float
        The partial stage's deceleration as a share of the maximum.
    aeb_frames : int
        Consecutive frames the same obstacle must be below a stage's TTC.
    aeb_brake_threat : bool
        The partial stage also engages when stopping behind a target needs
        more than the ACC's authority, and brakes as hard as it needs.
    forward_only : bool
        An obstacle is in the path only when its footprint lies wholly ahead
        of the front bumper (ACC and AEB are forward systems: a box alongside
        the ego or over its bonnet, reaching behind the bumper, is the ego's
        own clutter or a side contact, not a lead); False: any footprint
        reaching beyond the bumper, touching ones included.
    hold_speed_mps, resume_speed_mps, hold_decel_mps2 : float
        The standstill hold: engages below ``hold_speed_mps`` after braking,
        holds at ``-hold_decel_mps2``, releases when an in-path obstacle moves
        away faster than ``resume_speed_mps``.
    hold_release_s : float or None
        ...or when the path has been empty this long (None: never).
    """

    limits: EgoLimits = field(default_factory=lambda: EGO_LIMITS["car"])
    desired_speed_mps: float = param(
        25.0, "m/s", "IDM's desired speed v0", low=0.0, high=40.0, low_open=True
    )
    ego_front_m: float = param(
        3.6, "m", "rear axle to front bumper", low=0.0, high=20.0, low_open=True
    )
    ego_width_m: float = param(1.8, "m", "body width", low=0.0, high=5.0, low_open=True)
    corridor_margin_m: float = param(
        0.5, "m", "corridor beyond each side of the body", low=0.0, high=3.0
    )
    lookahead_m: float = param(
        150.0, "m", "corridor length beyond the front bumper", low=0.0, high=500.0, low_open=True
    )
    time_headway_s: float = param(
        1.5, "s", "IDM's time headway T", low=0.0, high=5.0, low_open=True
    )
    jam_gap_m: float = param(2.0, "m", "IDM's minimum gap s0", low=0.0, high=20.0)
    idm_delta: float = param(4.0, "1", "IDM's acceleration exponent", low=1.0, high=10.0)
    path_horizon_s: float = param(3.0, "s", "in-path prediction horizon", low=0.0, high=10.0)
    lateral_sigmas: float = param(
        2.0,
        "1",
        "standard deviations a lateral speed is shrunk by for prediction",
        low=0.0,
        high=10.0,
    )
    decel_sigmas: float = param(
        1.0,
        "1",
        "standard deviations an obstacle's deceleration is shrunk by for the brake threat",
        low=0.0,
        high=10.0,
    )
    acc_limited: bool = param(True, "", "ACC brakes at most at the comfort level", boolean=True)
    aeb_partial_ttc_s: float = param(1.6, "s", "TTC of AEB's partial stage", low=0.0, high=10.0)
    aeb_full_ttc_s: float = param(0.6, "s", "TTC of AEB's full stage", low=0.0, high=10.0)
    aeb_partial_share: float = param(
        0.5, "1", "partial stage's share of the maximum brake", low=0.0, high=1.0
    )
    forward_only: bool = param(
        True, "", "ACC and AEB act only on obstacles ahead of the front bumper", boolean=True
    )
    aeb_frames: int = param(
        2, "1", "consecutive frames that engage a stage", low=1, high=20, integer=True
    )
    aeb_brake_threat: bool = param(
        True,
        "",
        "the partial stage also engages when stopping needs more than ACC may brake",
        boolean=True,
    )
    hold_speed_mps: float = param(0.5, "m/s", "standstill hold below this speed", low=0.0, high=5.0)
    resume_speed_mps: float = param(
        1.0, "m/s", "an obstacle driving off this fast releases", low=0.0, high=10.0
    )
    hold_decel_mps2: float = param(1.0, "m/s^2", "brake command while holding", low=0.0, high=10.0)
    hold_release_s: float | None = param(
        1.0, "s", "an empty path this long releases", low=0.0, high=600.0, optional=True
    )

    def __post_init__(self):
        if not isinstance(self.limits, EgoLimits):
            raise InputError(f"PlannerConfig.limits: expected EgoLimits, got {self.limits!r}")
        validate_fields(self, "PlannerConfig")
        if self.aeb_full_ttc_s > self.aeb_partial_ttc_s and self.aeb_partial_ttc_s > 0:
            raise InputError(
                f"PlannerConfig.aeb_full_ttc_s: must not exceed aeb_partial_ttc_s = "
                f"{self.aeb_partial_ttc_s:g}, got {self.aeb_full_ttc_s:g}"
            )

    @property
    def corridor_half_width_m(self) -> float:
        return self.ego_width_m / 2 + self.corridor_margin_m

    @property
    def acc_decel_mps2(self) -> float:
        """The deepest ACC command's magnitude."""
        limits = self.limits
        return limits.comfort_decel_mps2 if self.acc_limited else limits.max_decel_mps2

    @classmethod
    def for_rig(cls, rig, ego_type: str, stack: str = "production", **overrides) -> PlannerConfig:
        """The configuration of a stack (:data:`STACKS`) for a rig's body and an ego type.

        The front bumper sits ``vehicle_length_m / 2 - reference_x_m`` ahead of
        the rig's reference point (its rear axle). The standstill gap ``s0`` is
        at least half a metre beyond where the rig's sensors lose a car's rear
        face (:meth:`sim.lidar.Rig.front_blind_m`): a stack stops where it still
        sees what it stops for (the bus: 4.3 m; closer, its track of a stopped
        car froze 1.2 m long and drifted away at 1.2 m/s, and the bus crept
        into the car at 0.8 m/s in 44 of 45 episodes).
        """
        settings = {
            "jam_gap_m": max(cls.jam_gap_m, rig.front_blind_m(LEAD_REAR_HEIGHT_M) + 0.5),
            **stack_preset(stack).planner,
            **overrides,
        }
        return cls(
            limits=ego_limits(ego_type),
            ego_front_m=rig.front_bumper_x_m,
            ego_width_m=rig.vehicle_width_m,
            **settings,
        )


@dataclass(frozen=True)
class Stack:
    """A perception-to-planning stack: the tracker and the planner settings it runs with.

    Attributes
    ----------
    name : str
    tracker : sim.tracking.TrackerConfig
    planner : mapping of str -> value
        :class:`PlannerConfig` fields that differ from the defaults.
    summary : str
        One line for the help and the README.
    """

    name: str
    tracker: TrackerConfig
    planner: Mapping
    summary: str


STACKS: Mapping[str, Stack] = MappingProxyType(
    {
        stack.name: stack
        for stack in (
            Stack(
                "production",
                TrackerConfig(),
                MappingProxyType({}),
                "Kalman tracks confirmed 3 of 6, ACC at comfort, AEB staged 1.6 / 0.6 s on "
                "two consecutive frames, predicted path, hold released after 1 s clear",
            ),
            Stack(
                "raw",
                RAW_TRACKER,
                MappingProxyType(
                    {
                        "path_horizon_s": 0.0,
                        "acc_limited": False,
                        "aeb_partial_ttc_s": 0.0,
                        "aeb_full_ttc_s": 0.95,
                        "aeb_frames": 1,
                        "forward_only": False,
                        "hold_release_s": None,
                        "aeb_brake_threat": False,
                    }
                ),
                "every kept detection acts from its first frame (a new one as stopped), IDM "
                "up to full braking, full brake the first frame TTC < 0.95 s",
            ),
        )
    }
)
"""The stacks by name (the module docstring says what each models)."""


#: Height of a car's rear face a stack must still see when it stops behind it (a car's
#: body height, the catalogue's cars: 1.5 m).
LEAD_REAR_HEIGHT_M = 1.5


def stack_preset(name: str) -> Stack:
    """A stack by name, or :class:`InputError` listing the valid ones."""
    try:
        return STACKS[name]
    except (KeyError, TypeError):
        raise InputError(f"stack: unknown {name!r}; valid: {', '.join(STACKS)}") from None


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
    lateral_speed_mps : ndarray, shape (n,), float64
        Speed across the ego's heading (toward +y), m/s; 0 by default.
    lateral_speed_sigma_mps : ndarray, shape (n,), float64
        Its standard deviation (a track's estimate), m/s; 0 (known) by default.
    accel_mps2 : ndarray, shape (n,), float64
        Acceleration along the ego's heading, m/s^2 (< 0: braking); 0 by default.
    accel_sigma_mps2 : ndarray, shape (n,), float64
        Its standard deviation, m/s^2; 0 (known) by default.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    ids: np.ndarray
    lateral_speed_mps: np.ndarray | None = None
    lateral_speed_sigma_mps: np.ndarray | None = None
    accel_mps2: np.ndarray | None = None
    accel_sigma_mps2: np.ndarray | None = None

    def __post_init__(self):
        n = len(np.atleast_1d(self.x_m))
        known = ("lateral_speed_mps", "lateral_speed_sigma_mps", "accel_mps2", "accel_sigma_mps2")
        for name in known:
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros(n))
        for name in ("x_m", "y_m", "length_m", "width_m", "yaw_rad", *known):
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

    def subset(self, mask) -> Obstacles:
        """The obstacles where ``mask`` (bool, shape (n,)) is True."""
        return Obstacles(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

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
        velocity_sigma_mps=None,
        acceleration_mps2=None,
        acceleration_sigma_mps2=None,
    ) -> Obstacles:
        """Footprints given in the world frame, moved into the ego's vehicle frame.

        For the oracle (every actor's true box and velocity) and for tracks
        (world-frame footprints and velocities).

        Parameters
        ----------
        x_m, y_m, length_m, width_m, yaw_rad : array_like, shape (n,)
            World-frame footprints.
        velocity_mps : array_like, shape (n, 2)
            World-frame velocities; the components along and across the
            ego's heading become ``speed_mps`` and ``lateral_speed_mps``.
        ids : array_like of int, shape (n,)
        vehicle_to_world : ndarray, shape (4, 4)
            The ego's pose (vehicle frame to world), level.
        velocity_sigma_mps : array_like, shape (n, 2), optional
            Standard deviations of the velocities' world components
            (independent); the lateral one's becomes ``lateral_speed_sigma_mps``.
        acceleration_mps2, acceleration_sigma_mps2 : array_like, shape (n, 2), optional
            World-frame accelerations and their standard deviations; the
            components along the ego's heading become ``accel_mps2`` and
            ``accel_sigma_mps2`` (0 without).
        """
        pose = frozen_array(vehicle_to_world, "vehicle_to_world", np.float64, (4, 4))
        heading = pose[:2, 0]  # the vehicle frame's x axis in the world
        left = np.array([-heading[1], heading[0]])
        ego_yaw = math.atan2(heading[1], heading[0])
        offset = np.column_stack([x_m, y_m]) - pose[:2, 3]
        yaw = np.asarray(yaw_rad, dtype=float) - ego_yaw
        velocity = np.asarray(velocity_mps, dtype=float).reshape(-1, 2)

        def component(vectors, axis):
            if vectors is None:
                return None
            return np.asarray(vectors, dtype=float).reshape(-1, 2) @ axis

        def spread(sigmas, axis):
            return None if sigmas is None else np.sqrt(component(np.square(sigmas), axis**2))

        return cls(
            offset @ heading,
            offset @ left,
            length_m,
            width_m,
            np.arctan2(np.sin(yaw), np.cos(yaw)),
            velocity @ heading,
            ids,
            np.nan_to_num(velocity @ left, nan=0.0),  # unknown: not moving across
            spread(velocity_sigma_mps, left),
            component(acceleration_mps2, heading),
            spread(acceleration_sigma_mps2, heading),
        )


@dataclass(frozen=True)
class Plan:
    """One frame's longitudinal decision.

    Attributes
    ----------
    accel_mps2 : float
        Commanded acceleration, within the ego's limits.
    emergency : bool
        An emergency brake stage is engaged (``aeb_stage`` > 0).
    cause_id : int
        Id of the obstacle that set the command (smallest IDM acceleration,
        or the engaged stage's obstacle of smallest TTC); -1 on a free road.
    gap_m : float
        Bumper gap to the nearest in-path obstacle; inf if none.
    ttc_s : float
        Smallest time to collision over the in-path obstacles; inf if none
        is closing.
    aeb_stage : int
        0 none, 1 partial, 2 full.
    aeb_threat : float
        How near the emergency braking came to engaging this frame: the
        largest, over the in-path obstacles in the corridor, of the stages'
        TTC threshold over the obstacle's TTC and (with ``aeb_brake_threat``)
        the brake threat's need over the ACC's authority; >= 1 where a
        stage's condition holds (it engages after ``aeb_frames`` such frames
        on one obstacle), 0 on a free road, at most :data:`THREAT_CAP`.
    """

    accel_mps2: float
    emergency: bool
    cause_id: int
    gap_m: float
    ttc_s: float
    aeb_stage: int = 0
    aeb_threat: float = 0.0


#: Bound of :attr:`Plan.aeb_threat` (a TTC of a hundredth of the threshold, or a collision).
THREAT_CAP = 100.0


@dataclass(frozen=True)
class PlannerState:
    """What the planner remembers between frames.

    Attributes
    ----------
    holding : bool
        The standstill hold is engaged.
    clear_frames : int
        Consecutive frames with an empty path while holding.
    below_counts : tuple of (int, int, int)
        ``(id, frames, frames_full)`` for each in-path obstacle whose TTC was
        below a stage's threshold in the last frame: how many consecutive
        frames it has been below the partial stage's (or the full one's,
        whichever is longer) and below the full stage's.
    """

    holding: bool = False
    clear_frames: int = 0
    below_counts: tuple[tuple[int, int, int], ...] = ()


def footprint_reach(obstacles: Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Half-extents along x and y of each rotated footprint, m, shape (n,) each."""
    return footprint_half_extents(obstacles.length_m, obstacles.width_m, obstacles.yaw_rad)


def time_to_collision(gap_m: np.ndarray, closing_mps: np.ndarray) -> np.ndarray:
    """``gap / closing`` where closing, inf where not, 0 at contact, shape (n,)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing_mps > 0.0, gap_m / closing_mps, np.inf)
    return np.where(gap_m <= 0.0, 0.0, ttc)


def in_path(
    obstacles: Obstacles,
    config: PlannerConfig,
    ego_speed_mps: float = 0.0,
    braking_for: frozenset = frozenset(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which obstacles are in the ego's path, now or within the horizon, with gaps and entry times.

    A rectangle meets the strip ``|y| <= corridor_half_width_m`` exactly when
    its projection on y does (both are convex), so the overlap test is exact
    for any yaw; with ``forward_only`` the footprint must lie wholly ahead of
    the front bumper, else reach beyond it, except for the obstacles the
    emergency braking was counting in the last frame (``braking_for``, ids),
    which need only their centre ahead of the bumper: a lead the ego is
    braking for does not leave the path when, at contact, its box's rear
    reaches a little behind the bumper. An obstacle outside the corridor
    now is in the path if it will enter it within ``path_horizon_s``: its
    ``lateral_speed_mps`` toward the corridor closes the lateral distance
    between its footprint and the corridor at ``t_in``, and at ``t_in``,
    moved on by its speed relative to the ego (unknown speed as stationary),
    it is still ahead of the bumper (or reaches beyond it) and starts within
    the lookahead; a forward obstacle that enters in time is thus one whose
    longitudinal TTC is longer than ``t_in``. The gap runs from the front
    bumper to the footprint's nearest point now; for a yawed box straddling
    the corridor edge that point can lie just outside the corridor, which
    shortens the gap by at most ``width * |sin(yaw)|`` (the conservative
    side).

    Returns
    -------
    mask : ndarray of bool, shape (n,)
        The obstacle is in the path (now, or entering within the horizon).
    gap_m : ndarray, shape (n,)
        Front bumper to the footprint's nearest point, 0 where the footprint
        reaches behind the bumper (it overlaps the ego); inf where not in path.
    entry_s : ndarray, shape (n,)
        ``t_in``: 0 for an obstacle in the corridor now (AEB's targets); inf
        where not in path.
    """
    reach_x, reach_y = footprint_reach(obstacles)
    x, y = obstacles.x_m, obstacles.y_m
    front = config.ego_front_m
    outside = np.abs(y) - reach_y - config.corridor_half_width_m  # > 0: apart across
    # the lateral speed toward the corridor that the estimate is sure of
    toward = (
        -np.sign(y) * obstacles.lateral_speed_mps
        - config.lateral_sigmas * obstacles.lateral_speed_sigma_mps
    )
    entry = np.full(len(x), np.inf)
    entry[outside <= 0] = 0.0
    if config.path_horizon_s > 0:
        coming = (outside > 0) & (toward > 0)
        entry[coming] = outside[coming] / toward[coming]
    relative = np.nan_to_num(obstacles.speed_mps, nan=0.0) - ego_speed_mps
    moved = x + relative * np.where(np.isfinite(entry), entry, 0.0)  # where it is at t_in
    if config.forward_only:
        held = np.isin(obstacles.ids, list(braking_for)) & (moved > front)
        reaches = (moved - reach_x > front) | held
    else:
        reaches = moved + reach_x > front
    mask = (
        (entry <= config.path_horizon_s) & reaches & (moved - reach_x <= front + config.lookahead_m)
    )
    gap = np.maximum(x - reach_x - front, 0.0)
    return mask, np.where(mask, gap, np.inf), np.where(mask, entry, np.inf)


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
    length = checked_number("ego_length_m", ego_length_m, 0.0, 50.0, low_open=True)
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


def follower_ttc(
    obstacles: Obstacles, config: PlannerConfig, ego_length_m: float, ego_speed_mps: float
) -> float:
    """TTC of the nearest obstacle behind the ego in its corridor closing on it, s (inf: none).

    Behind: the footprint ends before the ego's rear bumper (``ego_front_m -
    ego_length_m``) and overlaps the corridor's width; its gap runs from its
    nearest point to the rear bumper, its closing speed is its speed minus
    the ego's.
    """
    reach_x, reach_y = footprint_reach(obstacles)
    rear = config.ego_front_m - ego_length_m
    behind = (obstacles.x_m + reach_x <= rear) & (
        np.abs(obstacles.y_m) - reach_y <= config.corridor_half_width_m
    )
    gap = rear - (obstacles.x_m + reach_x)
    closing = np.nan_to_num(obstacles.speed_mps, nan=0.0) - ego_speed_mps
    ttc = time_to_collision(gap[behind], closing[behind])
    return float(ttc.min()) if len(ttc) else math.inf


def idm_acceleration(
    gap_m: np.ndarray, closing_mps: np.ndarray, ego_speed_mps: float, config: PlannerConfig
) -> np.ndarray:
    """IDM's acceleration behind each obstacle (module docstring), unclipped, shape (n,)."""
    v, limits = ego_speed_mps, config.limits
    a, b = limits.max_accel_mps2, limits.comfort_decel_mps2
    free = a * (1.0 - (v / config.desired_speed_mps) ** config.idm_delta)
    desired = config.jam_gap_m + np.maximum(
        0.0, v * config.time_headway_s + v * closing_mps / (2.0 * math.sqrt(a * b))
    )
    return free - a * (desired / np.maximum(gap_m, 1e-3)) ** 2


def required_deceleration(
    gap_m, closing_mps, margin_m: float = 0.0, lead_speed_mps=None, lead_decel_mps2=None
) -> np.ndarray:
    """The constant deceleration that keeps the ego ``margin_m`` short of the obstacle.

    With the obstacle at constant speed, ``closing^2 / (2 (gap - margin))``.
    With the obstacle braking at ``lead_decel_mps2`` (d, > 0) from
    ``lead_speed_mps`` (v_l, > 0), the ego's speed being ``v_l + closing``:
    where the closing speed reaches 0 before the obstacle stops
    (``2 (gap - margin) d <= closing v_l``) it is ``d + closing^2 / (2 (gap -
    margin))``, else the deceleration that stops the ego ``margin_m`` behind
    where the obstacle stops, ``v^2 / (2 (gap - margin + v_l^2 / (2 d)))``
    (Brännström, Coelingh and Sjöberg 2010). 0 for an obstacle neither
    closing in nor braking; infinite once the gap is within the margin while
    still closing.

    Parameters
    ----------
    gap_m, closing_mps : array_like, shape (n,)
        Bumper-to-bumper gap (m) and closing speed (m/s, > 0 when closing in).
    margin_m : float
    lead_speed_mps, lead_decel_mps2 : array_like, shape (n,), optional
        The obstacle's speed along the ego's heading (m/s) and deceleration
        (m/s^2, >= 0); without them the obstacle keeps its speed.

    Returns
    -------
    ndarray, shape (n,)
        m/s^2, >= 0.
    """
    gap = np.asarray(gap_m, dtype=np.float64) - margin_m
    closing = np.asarray(closing_mps, dtype=np.float64)
    room = np.maximum(gap, 1e-9)
    with np.errstate(divide="ignore"):
        need = np.where(gap > 0, closing**2 / (2.0 * room), np.inf)
    need = np.where(closing > 0, need, 0.0)
    if lead_decel_mps2 is None:
        return need
    decel = np.asarray(lead_decel_mps2, dtype=np.float64)
    lead = np.maximum(np.asarray(lead_speed_mps, dtype=np.float64), 0.0)
    braking = (decel > 0) & (lead > 0) & (gap > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        catches_up = (closing > 0) & (2.0 * room * decel <= closing * lead)
        behind_stop = (lead + closing) ** 2 / (2.0 * (room + lead**2 / (2.0 * decel)))
        braked = np.where(catches_up, decel + need, behind_stop)
    return np.where(braking, braked, need)


def plan(
    obstacles: Obstacles,
    ego_speed_mps: float,
    config: PlannerConfig,
    state: PlannerState | None = None,
) -> tuple[Plan, PlannerState]:
    """ACC on the in-path obstacles, staged emergency braking, the standstill hold.

    Parameters
    ----------
    obstacles : Obstacles
        What the planner acts on this frame (confirmed tracks, or the
        ground truth), in the vehicle frame.
    ego_speed_mps : float
        Current ego speed, >= 0.
    config : PlannerConfig
    state : PlannerState, optional
        What the previous frame left (a fresh state by default).

    Returns
    -------
    Plan, PlannerState
    """
    v = checked_number("ego_speed_mps", ego_speed_mps, 0.0, 100.0)
    state = state or PlannerState()
    limits = config.limits
    braking_for = frozenset(i for i, _, _ in state.below_counts)
    mask, gaps, entries = in_path(obstacles, config, v, braking_for)
    free = limits.max_accel_mps2 * (1.0 - (v / config.desired_speed_mps) ** config.idm_delta)
    ids = obstacles.ids[mask]
    gap, speed = gaps[mask], np.nan_to_num(obstacles.speed_mps[mask], nan=0.0)
    ttc = time_to_collision(gap, v - speed)
    idm = idm_acceleration(gap, v - speed, v, config)

    # ACC: the most restrictive IDM command, within the ACC's authority
    binding = int(np.argmin(idm)) if len(ids) else -1
    accel = min(max(free if binding < 0 else float(idm[binding]), -config.acc_decel_mps2),
                limits.max_accel_mps2)  # fmt: skip
    cause = -1 if binding < 0 else int(ids[binding])

    # AEB: a stage engages on the same obstacle in the corridor below its TTC in aeb_frames
    # frames in a row (the predicted path is ACC's: a car still beside the ego is no target)
    before = {i: (p, f) for i, p, f in state.below_counts}
    threshold = max(config.aeb_partial_ttc_s, config.aeb_full_ttc_s)
    counts, stage, stage_ttc, stage_cause, stage_need = [], 0, math.inf, -1, 0.0
    inside = (entries[mask] == 0.0) & (v > config.hold_speed_mps)  # at a standstill: the hold
    decel = np.maximum(
        0.0, -obstacles.accel_mps2[mask] - config.decel_sigmas * obstacles.accel_sigma_mps2[mask]
    )
    need = required_deceleration(gap, v - speed, config.jam_gap_m, speed, decel)
    threat = need > config.acc_decel_mps2 if config.aeb_brake_threat else np.zeros(len(ids), bool)
    nearness = aeb_nearness(ttc[inside], need[inside], threshold, config)
    for i, t, n, over, target in zip(ids.tolist(), ttc.tolist(), need.tolist(), threat.tolist(),
                                     inside.tolist(), strict=True):  # fmt: skip
        if not target or (t >= threshold and not over):
            continue
        frames, frames_full = before.get(i, (0, 0))
        frames, frames_full = frames + 1, frames_full + 1 if t < config.aeb_full_ttc_s else 0
        counts.append((i, frames, frames_full))
        engaged = 2 if frames_full >= config.aeb_frames else int(frames >= config.aeb_frames)
        if (engaged, -t) > (stage, -stage_ttc):
            stage, stage_ttc, stage_cause, stage_need = engaged, t, i, n if over else 0.0
    if stage:
        share = 1.0 if stage == 2 else config.aeb_partial_share
        brake = min(limits.max_decel_mps2, max(limits.max_decel_mps2 * share, stage_need))
        accel, cause = min(accel, -brake), stage_cause
    decision = Plan(
        accel,
        stage > 0,
        cause,
        float(gap.min()) if len(gap) else math.inf,
        float(ttc.min()) if len(ttc) else math.inf,
        stage,
        nearness,
    )
    return _hold(decision, state, obstacles, mask, v, config, tuple(counts))


def aeb_nearness(
    ttc_s: np.ndarray, need_mps2: np.ndarray, threshold_s: float, config: PlannerConfig
) -> float:
    """:attr:`Plan.aeb_threat` of the corridor targets' TTCs and brake-threat needs, shape (k,)."""
    with np.errstate(divide="ignore"):
        near = threshold_s / np.asarray(ttc_s, dtype=np.float64)
    if config.aeb_brake_threat:
        near = np.maximum(near, np.asarray(need_mps2) / config.acc_decel_mps2)
    return float(min(near.max(), THREAT_CAP)) if len(near) else 0.0


def _hold(decision, state, obstacles, mask, v, config, counts):
    """The standstill hold on top of a decision (module docstring, part 4)."""
    if state.holding:
        clear = 0 if mask.any() else state.clear_frames + 1
        driving_off = (mask & (obstacles.speed_mps > config.resume_speed_mps)).any()
        released = (
            config.hold_release_s is not None
            and clear * FRAME_PERIOD_S >= config.hold_release_s - 1e-9
        )
        if driving_off or released:
            return decision, PlannerState(False, 0, counts)
        held = replace(decision, accel_mps2=min(decision.accel_mps2, -config.hold_decel_mps2))
        return held, PlannerState(True, clear, counts)
    # braked to a stop and still braking (not the frame after a release, whose applied
    # acceleration lags the new command by the dead time)
    holding = v < config.hold_speed_mps and decision.accel_mps2 < 0.0
    return decision, PlannerState(holding, 0, counts)


# ---------------------------------------------------------------- actuation
@dataclass(frozen=True)
class ActuatorState:
    """The actuator between two frames.

    Attributes
    ----------
    accel_mps2 : float
        Acceleration being applied, m/s^2.
    pending : tuple of (float, bool)
        Commands still inside the dead time, oldest first, each with whether
        it is an emergency brake.
    """

    accel_mps2: float = 0.0
    pending: tuple[tuple[float, bool], ...] = ()


def delay_steps(delay_s: float, dt_s: float) -> int:
    """The dead time in whole frames of ``dt_s`` (rounded to the nearest)."""
    dt = checked_number("dt_s", dt_s, 0.0, 10.0, low_open=True)
    return checked_number("delay steps", round(delay_s / dt), 0, integer=True)


def actuate(
    state: ActuatorState,
    command_mps2: float,
    limits: EgoLimits,
    dt_s: float,
    emergency: bool = False,
) -> ActuatorState:
    """Advance the actuator by one frame.

    The command issued at frame k becomes the target at frame k + n, n =
    ``delay_steps(limits.delay_s, dt_s)``; until the dead time is filled the
    current acceleration is held. The applied acceleration moves toward the
    target by at most ``jerk * dt``: ``brake_jerk_mps3`` while the target or
    the applied acceleration brakes harder than ``comfort_decel_mps2``, or the
    target is an emergency brake (the brake system's rate, building a hard
    brake up or releasing it; an AEB stage is a brake intervention whatever
    its level), else ``jerk_mps3``.

    Parameters
    ----------
    state : ActuatorState
    command_mps2 : float
        This frame's command; clipped to ``[-max_decel, max_accel]``.
    limits : EgoLimits
    dt_s : float
        Frame period, s.
    emergency : bool
        The command is an emergency brake stage.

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
    command = checked_number("command_mps2", command_mps2, -1e3, 1e3)
    clipped = min(max(command, -limits.max_decel_mps2), limits.max_accel_mps2)
    queue = (*state.pending, (clipped, bool(emergency)))
    if len(queue) > n:
        (target, urgent), queue = queue[0], queue[1:]
    else:
        target, urgent = state.accel_mps2, False
    comfort = -limits.comfort_decel_mps2
    braking_hard = urgent or target < comfort or state.accel_mps2 < comfort
    max_step = (limits.brake_jerk_mps3 if braking_hard else limits.jerk_mps3) * dt_s
    step = min(max(target - state.accel_mps2, -max_step), max_step)
    return ActuatorState(state.accel_mps2 + step, queue)

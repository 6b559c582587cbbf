"""Highway traffic from highway-env, in the project's world frame.

:class:`HighwayTraffic` runs highway-env's ``highway-v0`` environment (its
:class:`HighwayEnv` class, rendering off) with three changes:

* the road is built here, so lanes can be narrower or wider than
  highway-env's fixed 4 m (:func:`road_geometry` exports it for the scene);
* vehicles are built here: other vehicles get a body from
  :data:`VEHICLE_CLASSES` (car, van, truck, bus with real footprints, so
  highway-env's collision checks use them) and one of highway-env's driver
  models; the ego keeps its lane with highway-env's steering controller and
  takes its longitudinal acceleration from the caller, without reversing;
  scripted situations (:data:`SCENARIO_NAMES`) replace the random traffic;
* :meth:`HighwayTraffic.step` advances the road itself instead of calling
  ``env.step``, which would also build an observation and a reward that
  nobody reads (``benchmarks/bench_traffic.py``: ``env.step`` is about 2x
  slower with 20 vehicles).

Frames: highway-env's +y points to the driver's right and its headings turn
from +x toward that +y. The world frame here has +y to the left (x along the
road, z up). :func:`highway_to_world` is the only place that converts. Lane
ids stay highway-env's: lane 0 is the leftmost lane (largest y), ids grow to
the right.

Configuration goes to highway-env through :func:`highway_config` only, and
:func:`verify_highway_env` checks afterwards that highway-env knows every key
and built the action and observation types asked for, because highway-env
accepts misspelled keys silently. Keys highway-env defines (lane and vehicle
counts, density, driver class, ego lane, frequencies, duration) are read back
from the env's config by the code below, so that check covers them; the
extensions (lane width, speeds, vehicle mix, scenario) come from
:class:`TrafficConfig` and the scenario.

``highway_env`` (1.3 s to import, pulls in pygame) is imported on first use,
not with this module. All randomness comes from highway-env's generator,
seeded by :meth:`HighwayTraffic.reset`: the same seed gives bit-identical
states.
"""

from __future__ import annotations

import functools
import logging
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import ClassVar, NamedTuple

import numpy as np

from adathresh.types import InputError, frozen_array

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ vehicles
@dataclass(frozen=True)
class VehicleClass:
    """A vehicle body: its box in metres (highway-env knows only length and width).

    Attributes
    ----------
    name : str
    length_m, width_m, height_m : float
    """

    name: str
    length_m: float
    width_m: float
    height_m: float


VEHICLE_CLASSES: Mapping[str, VehicleClass] = MappingProxyType(
    {
        body.name: body
        for body in (
            VehicleClass("car", 4.5, 1.8, 1.5),
            VehicleClass("van", 5.2, 2.0, 2.0),
            VehicleClass("truck", 12.0, 2.5, 3.5),
            VehicleClass("bus", 12.0, 2.55, 3.2),
        )
    }
)
"""Bodies by name; the ego is a ``car``."""

EGO_CLASS = "car"

DRIVER_MODELS: Mapping[str, str] = MappingProxyType(
    {
        "idm": "highway_env.vehicle.behavior.IDMVehicle",
        "linear": "highway_env.vehicle.behavior.LinearVehicle",
        "aggressive": "highway_env.vehicle.behavior.AggressiveVehicle",
        "defensive": "highway_env.vehicle.behavior.DefensiveVehicle",
    }
)
"""Driver model names for the other vehicles -> highway-env behaviour classes."""

LINE_TYPES = ("none", "striped", "continuous")
"""Lane boundary markings, in increasing order of precedence."""

# Bumper-to-bumper gap kept between vehicles spawned in one lane: the jam gap
# of highway-env's IDM (its DISTANCE_WANTED is 5 m plus a 5 m car, centre to centre).
SPAWN_GAP_M = 5.0


# --------------------------------------------------------------------- frame
class WorldPose(NamedTuple):
    """A planar pose and velocity in the world frame (x along the road, y left)."""

    x: float
    y: float
    yaw: float
    vx: float
    vy: float


def highway_to_world(
    x_hw: float, y_hw: float, heading_hw: float = 0.0, vx_hw: float = 0.0, vy_hw: float = 0.0
) -> WorldPose:
    """Convert a highway-env position, heading and velocity to the world frame.

    highway-env's frame is the world frame mirrored in the road axis: its +y
    points to the driver's right. So y, the heading and the lateral velocity
    change sign; x and vx do not.

    Parameters
    ----------
    x_hw, y_hw : float
        Position in highway-env's frame, metres.
    heading_hw : float
        Heading in highway-env's frame, radians.
    vx_hw, vy_hw : float
        Velocity in highway-env's frame, m/s.

    Returns
    -------
    WorldPose
        Yaw wrapped to [-pi, pi].
    """
    # 0.0 - v rather than -v: no negative zeros in the outputs.
    return WorldPose(
        float(x_hw),
        0.0 - float(y_hw),
        math.remainder(0.0 - float(heading_hw), 2 * math.pi),
        float(vx_hw),
        0.0 - float(vy_hw),
    )


# -------------------------------------------------------------- validation
def _number(
    name: str, value, lo: float = -math.inf, hi: float = math.inf, *, open_lo: bool = False
) -> float:
    """``value`` as a float, or InputError naming ``name`` and the valid range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"{name}: must be a finite number, got {value!r}")
    if value < lo or (open_lo and value == lo) or value > hi:
        low = "(" if open_lo else "["
        raise InputError(f"{name}: must lie in {low}{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def _integer(name: str, value, lo: int, hi: float = math.inf) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name}: must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(f"{name}: must lie in [{lo}, {hi:g}], got {value!r}")
    return int(value)


def _choice(name: str, value, options) -> str:
    if value not in options:
        raise InputError(f"{name}: unknown value {value!r}; valid: {', '.join(options)}")
    return value


def _range(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    try:
        low, high = value
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be a (min, max) pair, got {value!r}") from None
    low, high = _number(f"{name}[0]", low, lo, hi), _number(f"{name}[1]", high, lo, hi)
    if low > high:
        raise InputError(f"{name}: min {low:g} exceeds max {high:g}")
    return low, high


def _vehicle_mix(value) -> tuple[tuple[str, float], ...]:
    try:
        pairs = [(name, f) for name, f in (value.items() if isinstance(value, Mapping) else value)]
    except (TypeError, ValueError):
        raise InputError(
            f"vehicle_mix: expected {{class: fraction}} or (class, fraction) pairs, got {value!r}"
        ) from None
    names = [name for name, _ in pairs]
    for name in names:
        _choice("vehicle_mix", name, VEHICLE_CLASSES)
    if len(set(names)) != len(names) or not names:
        raise InputError(f"vehicle_mix: needs each class at most once, got {names}")
    fractions = [_number(f"vehicle_mix[{name!r}]", f, 0.0, 1.0) for name, f in pairs]
    if abs(sum(fractions) - 1.0) > 1e-6:
        raise InputError(f"vehicle_mix: fractions must sum to 1, got {sum(fractions):g}")
    return tuple(zip(names, fractions, strict=True))


# ------------------------------------------------------------ configuration
@dataclass(frozen=True)
class TrafficConfig:
    """The traffic stage's configuration, validated on construction.

    Attributes
    ----------
    lanes_count : int
        Lanes in the driving direction, >= 1.
    lane_width_m : float
        Width of every lane, metres (highway-env's own is 4.0).
    road_length_m : float
        Length of the straight road, starting at x = 0; long enough for the
        ego to drive ``duration_s`` at ``ego_speed_mps`` from ``ego_start_m``.
    speed_limit_mps : float
        Lane speed limit: highway-env's drivers clip their target speed to it.
    vehicles_count : int
        Other vehicles of the ``highway-traffic`` scenario, >= 0. They spawn
        ahead of the ego, as in highway-env.
    vehicles_density : float
        highway-env's spawn density factor: the mean spacing between
        successive vehicles is ``(12 + v) exp(-lanes_count / 8) / density`` m.
    ego_lane : int or None
        Lane id of the ego at reset (0 = leftmost); None draws one of the
        lanes the scenario allows.
    ego_start_m : float
        Longitudinal position of the ego's centre at reset, metres.
    ego_speed_mps : float
        Ego speed at reset, m/s, at most highway-env's 40 m/s vehicle limit.
    other_speed_range_mps : (float, float)
        Initial speeds of the other vehicles, drawn uniformly, m/s; their
        drivers keep them as target speeds.
    accel_range_mps2 : (float, float)
        Clamp applied to the ego's commanded acceleration, m/s^2; contains 0.
    duration_s : float
        Episode length: the state is ``truncated`` from this time on.
    simulation_hz : int
        Rate of the vehicle dynamics integration.
    policy_hz : int
        Rate of :meth:`HighwayTraffic.step`: >= 10 (the LiDAR rate) and a
        divisor of ``simulation_hz`` (highway-env silently desynchronises
        its clock otherwise).
    driver : str
        Driver model of the other vehicles, a key of :data:`DRIVER_MODELS`.
    vehicle_mix : tuple of (str, float) pairs, or a mapping
        Fraction of each :data:`VEHICLE_CLASSES` body among the other
        vehicles; fractions sum to 1.
    """

    lanes_count: int = 3
    lane_width_m: float = 4.0
    road_length_m: float = 2000.0
    speed_limit_mps: float = 30.0
    vehicles_count: int = 20
    vehicles_density: float = 1.0
    ego_lane: int | None = None
    ego_start_m: float = 100.0
    ego_speed_mps: float = 25.0
    other_speed_range_mps: tuple[float, float] = (21.0, 24.0)
    accel_range_mps2: tuple[float, float] = (-8.0, 4.0)
    duration_s: float = 40.0
    simulation_hz: int = 10
    policy_hz: int = 10
    driver: str = "idm"
    vehicle_mix: tuple[tuple[str, float], ...] = (
        ("car", 0.75),
        ("van", 0.1),
        ("truck", 0.1),
        ("bus", 0.05),
    )

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("lanes_count", _integer("lanes_count", self.lanes_count, 1, 20))
        put("lane_width_m", _number("lane_width_m", self.lane_width_m, 2.0, 6.0))
        put(
            "speed_limit_mps",
            _number("speed_limit_mps", self.speed_limit_mps, 0.0, 40.0, open_lo=True),
        )
        put("vehicles_count", _integer("vehicles_count", self.vehicles_count, 0))
        put(
            "vehicles_density",
            _number("vehicles_density", self.vehicles_density, 0.0, 10.0, open_lo=True),
        )
        if self.ego_lane is not None:
            put("ego_lane", _integer("ego_lane", self.ego_lane, 0, self.lanes_count - 1))
        put("ego_start_m", _number("ego_start_m", self.ego_start_m, 0.0))
        put("ego_speed_mps", _number("ego_speed_mps", self.ego_speed_mps, 0.0, 40.0))
        put(
            "other_speed_range_mps",
            _range("other_speed_range_mps", self.other_speed_range_mps, 0.0, self.speed_limit_mps),
        )
        accel = _range("accel_range_mps2", self.accel_range_mps2, -20.0, 20.0)
        if not accel[0] <= 0.0 <= accel[1] or accel[0] == accel[1]:
            raise InputError(f"accel_range_mps2: must contain 0 and be non-empty, got {accel}")
        put("accel_range_mps2", accel)
        put("duration_s", _number("duration_s", self.duration_s, 0.0, open_lo=True))
        put("road_length_m", _number("road_length_m", self.road_length_m, 0.0, open_lo=True))
        needed = self.ego_start_m + self.ego_speed_mps * self.duration_s
        if self.road_length_m < needed:
            raise InputError(
                f"road_length_m: must be >= ego_start_m + ego_speed_mps * duration_s = "
                f"{needed:g} m, got {self.road_length_m:g}"
            )
        put("simulation_hz", _integer("simulation_hz", self.simulation_hz, 10, 1000))
        put("policy_hz", _integer("policy_hz", self.policy_hz, 10, self.simulation_hz))
        if self.simulation_hz % self.policy_hz:
            raise InputError(
                f"policy_hz: must divide simulation_hz = {self.simulation_hz}, got {self.policy_hz}"
            )
        _choice("driver", self.driver, DRIVER_MODELS)
        put("vehicle_mix", _vehicle_mix(self.vehicle_mix))


# ---------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class Placement:
    """A scripted vehicle, placed relative to the ego at reset.

    Attributes
    ----------
    lane_offset : int
        Lane id relative to the ego's: 0 its lane, -1 the lane to its left.
    distance_m : float
        Longitudinal distance ahead of the ego, centre to centre, metres.
    speed_mps : float
    vehicle_class : str
    driver : str
        ``"kinematic"``: a plain highway-env Vehicle, which holds its speed
        and heading exactly (stopped or constant-speed vehicles);
        ``"idm"``: highway-env's IDM with lane changes only when scripted.
    """

    lane_offset: int
    distance_m: float
    speed_mps: float
    vehicle_class: str
    driver: str


def _lead_distance(name: str, distance_m, vehicle_class: str) -> float:
    """Validate a scripted vehicle's distance: its box must not overlap the ego's."""
    _choice(f"{name}.vehicle_class", vehicle_class, VEHICLE_CLASSES)
    touching = (VEHICLE_CLASSES[EGO_CLASS].length_m + VEHICLE_CLASSES[vehicle_class].length_m) / 2
    return _number(f"{name}.distance_m", distance_m, touching, 5000.0, open_lo=True)


@dataclass(frozen=True)
class EmptyRoad:
    """The ego alone on the road."""

    name: ClassVar[str] = "empty-road"
    random_traffic: ClassVar[bool] = False

    def placements(self) -> tuple[Placement, ...]:
        return ()


@dataclass(frozen=True)
class RandomTraffic:
    """highway-env's random traffic, as configured by :class:`TrafficConfig`."""

    name: ClassVar[str] = "highway-traffic"
    random_traffic: ClassVar[bool] = True

    def placements(self) -> tuple[Placement, ...]:
        return ()


@dataclass(frozen=True)
class StoppedCar:
    """A stopped vehicle in the ego lane, ``distance_m`` ahead (centre to centre)."""

    distance_m: float = 60.0
    vehicle_class: str = "car"
    name: ClassVar[str] = "stopped-car"
    random_traffic: ClassVar[bool] = False

    def __post_init__(self):
        object.__setattr__(
            self, "distance_m", _lead_distance(self.name, self.distance_m, self.vehicle_class)
        )

    def placements(self) -> tuple[Placement, ...]:
        return (Placement(0, self.distance_m, 0.0, self.vehicle_class, "kinematic"),)


@dataclass(frozen=True)
class SlowLead:
    """A vehicle in the ego lane, ``distance_m`` ahead, at a constant ``speed_mps``."""

    distance_m: float = 40.0
    speed_mps: float = 15.0
    vehicle_class: str = "car"
    name: ClassVar[str] = "slow-lead"
    random_traffic: ClassVar[bool] = False

    def __post_init__(self):
        object.__setattr__(
            self, "distance_m", _lead_distance(self.name, self.distance_m, self.vehicle_class)
        )
        object.__setattr__(
            self, "speed_mps", _number(f"{self.name}.speed_mps", self.speed_mps, 0.0, 40.0)
        )

    def placements(self) -> tuple[Placement, ...]:
        return (Placement(0, self.distance_m, self.speed_mps, self.vehicle_class, "kinematic"),)


@dataclass(frozen=True)
class CutIn:
    """A vehicle in the lane beside the ego that changes into the ego lane.

    It starts ``distance_m`` ahead (centre to centre) on the ``side`` lane,
    drives highway-env's IDM at ``speed_mps``, and starts its lane change at
    the first step where ``time_s >= trigger_time_s`` or its distance ahead
    of the ego is ``<= trigger_gap_m`` (either may be None, not both).
    """

    distance_m: float = 30.0
    speed_mps: float = 20.0
    side: str = "left"
    trigger_time_s: float | None = 1.0
    trigger_gap_m: float | None = None
    vehicle_class: str = "car"
    name: ClassVar[str] = "cut-in"
    random_traffic: ClassVar[bool] = False

    def __post_init__(self):
        def put(field, value):
            object.__setattr__(self, field, value)

        _choice(f"{self.name}.vehicle_class", self.vehicle_class, VEHICLE_CLASSES)
        put(
            "distance_m",
            _number(f"{self.name}.distance_m", self.distance_m, 0.0, 5000.0, open_lo=True),
        )
        put("speed_mps", _number(f"{self.name}.speed_mps", self.speed_mps, 0.0, 40.0))
        _choice(f"{self.name}.side", self.side, ("left", "right"))
        if self.trigger_time_s is None and self.trigger_gap_m is None:
            raise InputError(f"{self.name}: set trigger_time_s, trigger_gap_m or both")
        if self.trigger_time_s is not None:
            put("trigger_time_s", _number(f"{self.name}.trigger_time_s", self.trigger_time_s, 0.0))
        if self.trigger_gap_m is not None:
            put("trigger_gap_m", _number(f"{self.name}.trigger_gap_m", self.trigger_gap_m, 0.0))

    def placements(self) -> tuple[Placement, ...]:
        offset = -1 if self.side == "left" else 1
        return (Placement(offset, self.distance_m, self.speed_mps, self.vehicle_class, "idm"),)

    def due(self, time_s: float, gap_m: float) -> bool:
        """Whether the lane change starts at ``time_s`` with the cutter ``gap_m`` ahead."""
        return (self.trigger_time_s is not None and time_s >= self.trigger_time_s) or (
            self.trigger_gap_m is not None and gap_m <= self.trigger_gap_m
        )


Scenario = EmptyRoad | RandomTraffic | StoppedCar | SlowLead | CutIn

_SCENARIOS = {cls.name: cls for cls in (EmptyRoad, RandomTraffic, StoppedCar, SlowLead, CutIn)}

SCENARIO_NAMES = tuple(_SCENARIOS)
"""Names :func:`make_scenario` (and the CLI's ``--scenario``) accept."""


def make_scenario(name: str, **params) -> Scenario:
    """A validated scenario by name.

    Parameters
    ----------
    name : str
        One of :data:`SCENARIO_NAMES`.
    **params
        The scenario's parameters (the fields of its class); the rest keep
        their defaults.

    Raises
    ------
    InputError
        On an unknown name or parameter (listing the valid ones) or an
        invalid value.
    """
    cls = _SCENARIOS.get(name)
    if cls is None:
        raise InputError(f"scenario: unknown name {name!r}; valid: {', '.join(SCENARIO_NAMES)}")
    valid = [f.name for f in fields(cls)]
    if unknown := sorted(set(params) - set(valid)):
        raise InputError(
            f"scenario {name}: unknown parameter(s) {', '.join(unknown)}; "
            f"valid: {', '.join(valid) or '(none)'}"
        )
    return cls(**params)


def allowed_ego_lanes(scenario: Scenario, lanes_count: int) -> tuple[int, ...]:
    """Lane ids the ego can start in so that every scripted vehicle is on the road."""
    offsets = [p.lane_offset for p in scenario.placements()]
    return tuple(
        lane for lane in range(lanes_count) if all(0 <= lane + o < lanes_count for o in offsets)
    )


# ------------------------------------------------------------------- states
@dataclass(frozen=True)
class Actor:
    """One vehicle's box and motion, in the world frame.

    The box stands on the ground: its centre is at (x_m, y_m, height_m / 2).

    Attributes
    ----------
    actor_id : int
        Stable within an episode: 0 is the ego, others count from 1 in spawn
        order.
    vehicle_class : str
        Key of :data:`VEHICLE_CLASSES`.
    x_m, y_m : float
        Centre of the box's footprint.
    yaw_rad : float
        Heading from +x toward +y, in [-pi, pi].
    length_m, width_m, height_m : float
    speed_mps : float
        Along the heading.
    vx_mps, vy_mps : float
        Velocity in the world frame.
    lane : int
        Id of the nearest lane (0 = leftmost).
    crashed : bool
        Sticky: set at the first collision (highway-env marks both parties).
    """

    actor_id: int
    vehicle_class: str
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    speed_mps: float
    vx_mps: float
    vy_mps: float
    lane: int
    crashed: bool


@dataclass(frozen=True)
class TrafficState:
    """The traffic after a reset or a step.

    Attributes
    ----------
    time_s : float
        Simulated time since the reset, ``step / policy_hz``.
    step : int
        Steps since the reset.
    ego : Actor
    actors : tuple of Actor
        The other vehicles, by increasing ``actor_id``.
    truncated : bool
        ``time_s`` has reached the configured duration.
    """

    time_s: float
    step: int
    ego: Actor
    actors: tuple[Actor, ...]
    truncated: bool

    @property
    def ego_crashed(self) -> bool:
        return self.ego.crashed


@dataclass(frozen=True)
class RoadGeometry:
    """The straight road, in the world frame, for the scene builder.

    Attributes
    ----------
    lane_center_y_m : ndarray, shape (L,)
        Centre line of each lane by lane id (decreasing: lane 0 is leftmost).
    lane_width_m : float
    boundary_y_m : ndarray, shape (L + 1,)
        Lane boundaries from the left road edge to the right one.
    boundary_line_types : tuple of str, length L + 1
        Marking of each boundary, one of :data:`LINE_TYPES`.
    start_x_m, length_m : float
        The road runs along +x from ``start_x_m`` for ``length_m``.
    """

    lane_center_y_m: np.ndarray
    lane_width_m: float
    boundary_y_m: np.ndarray
    boundary_line_types: tuple[str, ...]
    start_x_m: float
    length_m: float

    def __post_init__(self):
        centres = frozen_array(self.lane_center_y_m, "lane_center_y_m", np.float64, (None,))
        n = len(centres)
        object.__setattr__(self, "lane_center_y_m", centres)
        object.__setattr__(
            self,
            "boundary_y_m",
            frozen_array(self.boundary_y_m, "boundary_y_m", np.float64, (n + 1,)),
        )
        types = tuple(self.boundary_line_types)
        if len(types) != n + 1 or any(t not in LINE_TYPES for t in types):
            raise InputError(f"boundary_line_types: need {n + 1} of {LINE_TYPES}, got {types}")
        object.__setattr__(self, "boundary_line_types", types)

    @classmethod
    def straight(
        cls,
        lanes: int,
        lane_width_m: float = 4.0,
        length_m: float = 10_000.0,
        start_x_m: float = 0.0,
    ) -> RoadGeometry:
        """Lanes centred at y = 0, -w, -2w, ..., continuous edge lines and striped lines
        between lanes (the layout highway-env builds)."""
        if lanes < 1 or not lane_width_m > 0 or not length_m > 0:
            raise InputError("road: need lanes >= 1, lane_width_m > 0 and length_m > 0")
        centres = -lane_width_m * np.arange(lanes)
        bounds = lane_width_m / 2 - lane_width_m * np.arange(lanes + 1)
        types = tuple("continuous" if i in (0, lanes) else "striped" for i in range(lanes + 1))
        return cls(centres, lane_width_m, bounds, types, start_x_m, length_m)

    @property
    def lanes_count(self) -> int:
        return len(self.lane_center_y_m)

    @property
    def y_min_m(self) -> float:
        """Right road edge."""
        return float(self.boundary_y_m[-1])

    @property
    def y_max_m(self) -> float:
        """Left road edge."""
        return float(self.boundary_y_m[0])


def road_geometry(network) -> RoadGeometry:
    """Read a straight highway-env road network into a :class:`RoadGeometry`.

    Parameters
    ----------
    network : highway_env.road.road.RoadNetwork
        One edge of parallel straight lanes of equal width along +x.
    """
    from highway_env.road.lane import LineType

    names = {
        LineType.NONE: "none",
        LineType.STRIPED: "striped",
        LineType.CONTINUOUS: "continuous",
        LineType.CONTINUOUS_LINE: "continuous",
    }
    lanes = network.lanes_list()
    width = float(lanes[0].width)
    centres = [highway_to_world(*lane.position(0.0, 0.0)).y for lane in lanes]
    # Each lane marks both its sides; a boundary between two lanes takes the
    # more visible of the two markings.
    boundaries: dict[float, str] = {}
    for lane in lanes:
        for side, line in zip((-0.5, 0.5), lane.line_types, strict=True):
            y = round(highway_to_world(*lane.position(0.0, side * lane.width)).y, 6)
            boundaries[y] = max(boundaries.get(y, "none"), names[line], key=LINE_TYPES.index)
    order = sorted(boundaries, reverse=True)
    start = highway_to_world(*lanes[0].position(0.0, 0.0)).x
    return RoadGeometry(
        lane_center_y_m=centres,
        lane_width_m=width,
        boundary_y_m=order,
        boundary_line_types=tuple(boundaries[y] for y in order),
        start_x_m=start,
        length_m=float(lanes[0].length),
    )


# ------------------------------------------------------------------- spawning
@dataclass(frozen=True)
class Spawn:
    """Where a random vehicle starts: lane id, longitudinal position (m), speed, body."""

    lane: int
    s_m: float
    speed_mps: float
    vehicle_class: str


def spawn_layout(config: TrafficConfig, ego_lane: int, rng: np.random.Generator) -> list[Spawn]:
    """Random traffic ahead of the ego, spaced as highway-env spaces it.

    Each vehicle starts ahead of the previous one by highway-env's spacing
    ``(12 + v) exp(-lanes / 8) / density * U(0.9, 1.1)`` metres (so
    ``vehicles_density`` means what it means there), and further ahead if
    needed to leave :data:`SPAWN_GAP_M` to the last vehicle in its lane, which
    highway-env's 5 m boxes did not need but trucks and buses do.

    Parameters
    ----------
    config : TrafficConfig
        Counts, density, speed range, vehicle mix, ego start.
    ego_lane : int
    rng : numpy.random.Generator

    Returns
    -------
    list of Spawn
        ``config.vehicles_count`` entries, in spawn order.
    """
    n = config.vehicles_count
    names = [name for name, _ in config.vehicle_mix]
    fractions = np.array([f for _, f in config.vehicle_mix])
    bodies = rng.choice(len(names), size=n, p=fractions / fractions.sum())
    lanes = rng.integers(config.lanes_count, size=n)
    speeds = rng.uniform(*config.other_speed_range_mps, size=n)
    steps = (
        (12.0 + speeds)
        * math.exp(-config.lanes_count / 8)
        / config.vehicles_density
        * rng.uniform(0.9, 1.1, size=n)
    )
    ego_length = VEHICLE_CLASSES[EGO_CLASS].length_m
    last_in_lane = {ego_lane: (config.ego_start_m, ego_length)}
    s = config.ego_start_m
    spawns = []
    draws = zip(bodies.tolist(), lanes.tolist(), speeds.tolist(), steps.tolist(), strict=True)
    for body, lane, speed, step in draws:
        length = VEHICLE_CLASSES[names[body]].length_m
        s += step
        if lane in last_in_lane:
            behind_s, behind_length = last_in_lane[lane]
            s = max(s, behind_s + (behind_length + length) / 2 + SPAWN_GAP_M)
        last_in_lane[lane] = (s, length)
        spawns.append(Spawn(lane, s, speed, names[body]))
    return spawns


# ------------------------------------------------------- highway-env bridge
def highway_config(config: TrafficConfig, scenario: Scenario) -> dict:
    """highway-env's configuration for ``config`` and ``scenario``: the only translation.

    The ego's acceleration goes through highway-env's ContinuousAction
    (longitudinal only), whose range is our clamp. The observation is only
    built by reset and never read; it stays highway-env's default (5
    vehicles): ``vehicles_count=1`` would observe every vehicle, because
    highway-env passes ``count=0`` to its neighbour search, meaning no limit.
    """
    return {
        "lanes_count": config.lanes_count,
        "vehicles_count": config.vehicles_count if scenario.random_traffic else 0,
        "vehicles_density": config.vehicles_density,
        "other_vehicles_type": DRIVER_MODELS[config.driver],
        "initial_lane_id": config.ego_lane,
        "duration": config.duration_s,
        "simulation_frequency": config.simulation_hz,
        "policy_frequency": config.policy_hz,
        "show_trajectories": False,
        "action": {
            "type": "ContinuousAction",
            "longitudinal": True,
            "lateral": False,
            "acceleration_range": list(config.accel_range_mps2),
            "clip": True,
        },
        "observation": {"type": "Kinematics"},
    }


def verify_highway_env(env, requested: dict) -> None:
    """Check that highway-env took ``requested`` as meant (it ignores typos silently).

    Parameters
    ----------
    env : highway_env.envs.common.abstract.AbstractEnv
        The unwrapped env, after construction.
    requested : dict
        The configuration it was given.

    Raises
    ------
    RuntimeError
        If a top-level key is not one of the env's default keys, or the
        built action / observation type is not the one asked for or lacks
        an attribute with the requested value.
    """
    from highway_env.envs.common.action import ContinuousAction
    from highway_env.envs.common.observation import KinematicObservation

    if unknown := sorted(set(requested) - set(type(env).default_config())):
        raise RuntimeError(f"highway-env does not know config key(s) {unknown}")
    built = {
        "action": (env.action_type, {"ContinuousAction": ContinuousAction}),
        "observation": (env.observation_type, {"Kinematics": KinematicObservation}),
    }
    for kind, (obj, classes) in built.items():
        spec = requested.get(kind)
        if spec is None:
            continue
        if not isinstance(obj, classes.get(spec["type"], ())):
            raise RuntimeError(f"highway-env built {type(obj).__name__} for {kind} {spec}")
        for key, want in spec.items():
            if key == "type":
                continue
            got = getattr(obj, key, KeyError)
            if got is KeyError or not np.array_equal(got, want):
                raise RuntimeError(
                    f"highway-env {kind} {type(obj).__name__} ignored {key}={want!r} (has {got!r})"
                )


def _road_network(lanes_count: int, lane_width_m: float, length_m: float, speed_limit_mps: float):
    """Parallel straight lanes from x = 0, highway-env's markings, any lane width."""
    from highway_env.road.lane import LineType, StraightLane
    from highway_env.road.road import RoadNetwork

    net = RoadNetwork()
    for lane in range(lanes_count):
        y_hw = lane * lane_width_m
        left = LineType.CONTINUOUS_LINE if lane == 0 else LineType.STRIPED
        right = LineType.CONTINUOUS_LINE if lane == lanes_count - 1 else LineType.NONE
        net.add_lane(
            "0",
            "1",
            StraightLane(
                [0.0, y_hw],
                [length_m, y_hw],
                width=lane_width_m,
                line_types=[left, right],
                speed_limit=speed_limit_mps,
            ),
        )
    return net


@functools.cache
def _body_class(base: type, body_name: str) -> type:
    """``base`` (a highway-env vehicle class) with a body's footprint.

    highway-env reads LENGTH and WIDTH from the class (its collision
    pre-check caches the diagonal at construction), so a subclass is the way
    to give a vehicle another size.
    """
    body = VEHICLE_CLASSES[body_name]
    attrs = {"LENGTH": body.length_m, "WIDTH": body.width_m, "BODY": body}
    if hasattr(base, "DISTANCE_WANTED"):
        # highway-env's jam distance is centre to centre, 5 m plus its 5 m car;
        # keep the 5 m bumper gap for longer bodies.
        from highway_env.vehicle.kinematics import Vehicle

        attrs["DISTANCE_WANTED"] = base.DISTANCE_WANTED - Vehicle.LENGTH + body.length_m
    return type(f"{body_name.capitalize()}{base.__name__}", (base,), attrs)


@functools.cache
def _ego_class() -> type:
    from highway_env.vehicle.controller import ControlledVehicle
    from highway_env.vehicle.kinematics import Vehicle

    class AccelCommandVehicle(ControlledVehicle):
        """Keeps its lane with highway-env's steering controller; never reverses.

        The acceleration comes from ``act({"acceleration": a})``; highway-env
        calls ``act()`` with no action at every simulation step, which keeps
        the last command.
        """

        accel_cmd = 0.0

        def act(self, action=None) -> None:
            if isinstance(action, dict):
                self.accel_cmd = float(action["acceleration"])
            self.follow_road()
            Vehicle.act(
                self,
                {
                    "steering": self.steering_control(self.target_lane_index),
                    "acceleration": self.accel_cmd,
                },
            )

        def step(self, dt: float) -> None:
            # Brake to a standstill, not beyond: highway-env's speed goes negative.
            self.action["acceleration"] = max(self.action["acceleration"], -self.speed / dt)
            super().step(dt)
            self.speed = max(self.speed, 0.0)

    return _body_class(AccelCommandVehicle, EGO_CLASS)


def _make_vehicle(cls: type, road, lane: int, s_m: float, speed_mps: float):
    from highway_env.vehicle.behavior import LinearVehicle

    vehicle = cls.make_on_lane(road, ("0", "1", lane), longitudinal=s_m, speed=speed_mps)
    if isinstance(vehicle, LinearVehicle):
        # It logs regression features at every step for offline fitting: an extra
        # neighbour search per step, memory that grows without bound, never read.
        vehicle.collecting_data = False
    return vehicle


@functools.cache
def _env_class() -> type:
    from highway_env import utils
    from highway_env.envs.highway_env import HighwayEnv
    from highway_env.road.road import Road
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    drivers = {"kinematic": Vehicle, "idm": IDMVehicle}

    class ScenarioHighwayEnv(HighwayEnv):
        """highway-v0 with our road, bodies, ego and scripted vehicles."""

        def __init__(self, traffic: TrafficConfig, scenario: Scenario, config: dict):
            self.traffic, self.scenario = traffic, scenario
            self.scripted: list = []
            super().__init__(config=config)

        def _create_road(self) -> None:
            self.road = Road(
                network=_road_network(
                    self.config["lanes_count"],
                    self.traffic.lane_width_m,
                    self.traffic.road_length_m,
                    self.traffic.speed_limit_mps,
                ),
                np_random=self.np_random,
                record_history=self.config["show_trajectories"],
            )

        def _create_vehicles(self) -> None:
            lane = self.config["initial_lane_id"]
            if lane is None:
                lanes = allowed_ego_lanes(self.scenario, self.config["lanes_count"])
                lane = int(self.np_random.choice(lanes))
            ego = _make_vehicle(
                _ego_class(), self.road, lane, self.traffic.ego_start_m, self.traffic.ego_speed_mps
            )
            self.controlled_vehicles = [ego]
            self.road.vehicles.append(ego)

            driver = utils.class_from_path(self.config["other_vehicles_type"])
            layout = spawn_layout(self._layout_config(), lane, self.np_random)
            if layout and layout[-1].s_m > self.traffic.road_length_m:
                log.warning(
                    "traffic spawned up to %.0f m, beyond the %.0f m road: raise road_length_m "
                    "or vehicles_density",
                    layout[-1].s_m,
                    self.traffic.road_length_m,
                )
            for spawn in layout:
                cls = _body_class(driver, spawn.vehicle_class)
                vehicle = _make_vehicle(cls, self.road, spawn.lane, spawn.s_m, spawn.speed_mps)
                vehicle.randomize_behavior()
                self.road.vehicles.append(vehicle)

            self.scripted = []
            for p in self.scenario.placements():
                cls = _body_class(drivers[p.driver], p.vehicle_class)
                s = self.traffic.ego_start_m + p.distance_m
                vehicle = _make_vehicle(cls, self.road, lane + p.lane_offset, s, p.speed_mps)
                if isinstance(vehicle, IDMVehicle):
                    vehicle.enable_lane_change = False  # lane changes are scripted
                self.scripted.append(vehicle)
                self.road.vehicles.append(vehicle)

        def _layout_config(self) -> TrafficConfig:
            # The counts highway-env has keys for come from its config.
            return replace(
                self.traffic,
                lanes_count=self.config["lanes_count"],
                vehicles_count=self.config["vehicles_count"],
                vehicles_density=self.config["vehicles_density"],
            )

    return ScenarioHighwayEnv


# ---------------------------------------------------------------- simulator
class HighwayTraffic:
    """highway-env traffic around an ego driven by an acceleration command.

    Parameters
    ----------
    config : TrafficConfig
    scenario : Scenario
        From :func:`make_scenario`; the default is random traffic.

    Raises
    ------
    InputError
        If the scenario cannot be placed (e.g. a cut-in from the left with
        the ego in the leftmost lane).

    Examples
    --------
    >>> traffic = HighwayTraffic(TrafficConfig(vehicles_count=10))
    >>> state = traffic.reset(seed=1)
    >>> state = traffic.step(-2.0)  # brake at 2 m/s^2 for 1 / policy_hz s
    """

    def __init__(self, config: TrafficConfig | None = None, scenario: Scenario | None = None):
        config = TrafficConfig() if config is None else config
        scenario = RandomTraffic() if scenario is None else scenario
        if not isinstance(config, TrafficConfig):
            raise InputError(f"config: expected a TrafficConfig, got {type(config).__name__}")
        if not isinstance(scenario, tuple(_SCENARIOS.values())):
            raise InputError(f"scenario: expected one of {SCENARIO_NAMES} from make_scenario")
        lanes = allowed_ego_lanes(scenario, config.lanes_count)
        if not lanes or (config.ego_lane is not None and config.ego_lane not in lanes):
            raise InputError(
                f"ego_lane: scenario {scenario} needs the ego in one of lanes {list(lanes)} "
                f"of {config.lanes_count}, got {config.ego_lane}"
            )
        self.config, self.scenario = config, scenario
        self._requested = highway_config(config, scenario)
        self._env = _env_class()(config, scenario, self._requested)
        verify_highway_env(self._env, self._requested)
        self.road_geometry: RoadGeometry = road_geometry(self._env.road.network)
        self._frames = (
            self._env.config["simulation_frequency"] // self._env.config["policy_frequency"]
        )
        self._vehicles: tuple = ()
        self._step = 0
        self._cut_in_started = False

    def reset(self, seed: int) -> TrafficState:
        """Rebuild the road and vehicles from ``seed`` (e.g. ``int(seq.generate_state(1)[0])``)."""
        seed = _integer("seed", seed, 0)
        self._env.reset(seed=seed)
        self._vehicles = tuple(self._env.road.vehicles)  # actor id = index; ego first
        self._step = 0
        self._cut_in_started = False
        log.debug("traffic reset: seed %d, %d vehicles", seed, len(self._vehicles))
        return self.state()

    def step(self, accel_mps2: float) -> TrafficState:
        """Hold the ego acceleration for ``1 / policy_hz`` s while traffic moves.

        Parameters
        ----------
        accel_mps2 : float
            Longitudinal acceleration command, m/s^2, clamped to
            ``config.accel_range_mps2``. Braking stops the ego; it never
            reverses.
        """
        self._require_reset()
        accel = _number("accel_mps2", accel_mps2)
        env = self._env
        if isinstance(self.scenario, CutIn) and not self._cut_in_started:
            cutter = env.scripted[0]
            if self.scenario.due(self._time_s(), env.vehicle.lane_distance_to(cutter)):
                cutter.target_lane_index = env.vehicle.target_lane_index
                self._cut_in_started = True
        env.action_type.act(np.array([_normalised(accel, self.config.accel_range_mps2)]))
        dt = 1.0 / env.config["simulation_frequency"]
        for _ in range(self._frames):
            env.road.act()
            env.road.step(dt)
        self._step += 1
        env.steps += self._frames
        env.time = self._time_s()
        return self.state()

    def state(self) -> TrafficState:
        """The current state (what the last reset or step returned)."""
        self._require_reset()
        actors = tuple(_actor(i, v) for i, v in enumerate(self._vehicles))
        time_s = self._time_s()
        return TrafficState(
            time_s=time_s,
            step=self._step,
            ego=actors[0],
            actors=actors[1:],
            truncated=time_s >= self._env.config["duration"],
        )

    def close(self) -> None:
        self._env.close()

    def _require_reset(self) -> None:
        # The env's constructor built a scene from an unseeded generator: not ours to show.
        if not self._vehicles:
            raise RuntimeError("HighwayTraffic: call reset(seed) first")

    def _time_s(self) -> float:
        return self._step / self._env.config["policy_frequency"]


def _normalised(accel_mps2: float, accel_range: tuple[float, float]) -> float:
    """ContinuousAction's [-1, 1] input for an acceleration (it maps linearly back)."""
    lo, hi = accel_range
    return 2.0 * (accel_mps2 - lo) / (hi - lo) - 1.0


def _actor(actor_id: int, vehicle) -> Actor:
    pose = highway_to_world(
        vehicle.position[0], vehicle.position[1], vehicle.heading, *vehicle.velocity
    )
    body = vehicle.BODY
    return Actor(
        actor_id=actor_id,
        vehicle_class=body.name,
        x_m=pose.x,
        y_m=pose.y,
        yaw_rad=pose.yaw,
        length_m=body.length_m,
        width_m=body.width_m,
        height_m=body.height_m,
        speed_mps=float(vehicle.speed),
        vx_mps=pose.vx,
        vy_mps=pose.vy,
        lane=int(vehicle.lane_index[2]),
        crashed=bool(vehicle.crashed),
    )

"""The closed loop: one LiDAR frame, top to bottom, as the algorithm reads.

:meth:`Pipeline.step` is the frame (10 Hz)::

    traffic  -> scene -> raycast -> weather -> points -> detect -> filter
             -> track -> plan (and the shadow oracle on ground truth) -> act

Each stage is built from its own configuration in :class:`Pipeline`'s
constructor; ``adathresh scan`` runs the same frames with the planner off
(the ego holds its speed) and exports them, ``adathresh run`` closes the
loop and records safety metrics (:mod:`scenarios.safety`).

Randomness: every stochastic stage draws from its own stream, derived from
the episode's seed and the stage's name (:mod:`sim.streams`): the traffic,
each sensor's range noise, each sensor's weather per frame, the detector
per frame. Adding a stage, or switching one off, leaves every other stage's
numbers unchanged, and two filters compared on the same seed see the same
traffic and the same clutter until their decisions make the ego diverge.

The filter's distance ``d`` is the horizontal distance of a detection's box
centre from the rig's export origin: the roof sensor of the car, the
virtual Velodyne of a rig (where KITTI-fitted filters measure it).
Detections are kept when ``score >= thr(d)`` (:func:`adathresh.filter.keep_mask`).
The filter ``oracle`` replaces perception by the ground truth: every
labelled vehicle, with its true box and speed (no raycasting).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from adathresh.filter import keep_mask
from adathresh.params import resolve_params
from adathresh.types import Boxes3D, InputError
from sim.control import (
    ActuatorState,
    HoldState,
    Obstacles,
    Plan,
    PlannerConfig,
    actuate,
    plan,
    standstill_hold,
    touches_ego,
)
from sim.detector import DensityDetector, Detections, FileDetector, default_config
from sim.export import KITTI_CLASS
from sim.lidar import Rig, level_pose, rig_preset
from sim.scan import SOURCE_NAMES, PointCloud, RangeImage, Source
from sim.scene import (
    SHAPE_OF_CLASS,
    Scene,
    SceneConfig,
    VehicleBox,
    assemble,
    build_static,
    paint_reflectivity,
)
from sim.streams import seed_sequence, stream
from sim.sweep import merged_cloud, render_rig
from sim.tracking import TrackerConfig, TrackerState, track
from sim.traffic import HighwayTraffic, TrafficConfig, TrafficState, make_scenario
from weather import (
    Roadside,
    Vehicles,
    WeatherContext,
    apply_weather,
    parse_spec,
    place_volumes,
)

#: The ego type (its limits, :data:`sim.control.EGO_LIMITS`) of each rig's vehicle.
RIG_EGO_TYPE = {"car_1x32": "car", "van_4x32": "van", "bus_6x32": "bus"}

#: Detections and ground truth farther than this from the sensor are not scored
#: (recall, precision): the paper's 0-60 m range.
EVALUATED_RANGE_M = 60.0

#: A labelled vehicle with fewer returns than this cannot be detected: not counted in recall.
DETECTABLE_POINTS = 5

#: A detection is attributed to every source holding at least this share of its points.
SOURCE_SHARE = 0.2

ORACLE = "oracle"


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: what to simulate and which filter drives the ego.

    Attributes
    ----------
    scenario : str
        The name records carry (a catalogue id, or the situation's name).
    situation : str
        A traffic situation (:data:`sim.traffic.SCENARIO_NAMES`).
    situation_params : tuple of (str, value)
        Its parameters, e.g. ``(("distance_m", 60.0),)``.
    rig : str
        A rig preset (:data:`sim.lidar.RIGS`).
    weather : str
        A weather spec (``clear`` for none).
    filter : str
        ``paper``, ``single:X``, a parameter file, or ``oracle``.
    seed : int
    duration_s : float
        Simulated time; one frame per 0.1 s.
    detector : str
        ``mock`` (:class:`sim.detector.DensityDetector`, the rig's calibrated
        configuration), a detector configuration file (``*.json``), or a
        directory of KITTI result files (:class:`sim.detector.FileDetector`).
    traffic : TrafficConfig
    tracker : TrackerConfig
        Track confirmation (default 1 of 1: every kept detection passes).
    scene : SceneConfig
    backend : str
        Raycasting backend.
    """

    scenario: str = "highway-traffic"
    situation: str = "highway-traffic"
    situation_params: tuple = ()
    rig: str = "car_1x32"
    weather: str = "clear"
    filter: str = "paper"
    seed: int = 0
    duration_s: float = 20.0
    detector: str = "mock"
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    backend: str = "auto"

    def __post_init__(self):
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise InputError(f"seed: must be a non-negative integer, got {self.seed!r}")
        if not (isinstance(self.duration_s, int | float) and 0 < self.duration_s <= 36_000):
            raise InputError(f"duration_s: must lie in (0, 36000] s, got {self.duration_s!r}")
        if self.rig not in RIG_EGO_TYPE:
            raise InputError(f"rig: unknown {self.rig!r}; valid: {', '.join(RIG_EGO_TYPE)}")
        for name in ("traffic", "tracker", "scene"):
            kind = {"traffic": TrafficConfig, "tracker": TrackerConfig, "scene": SceneConfig}
            if not isinstance(getattr(self, name), kind[name]):
                raise InputError(f"{name}: expected a {kind[name].__name__}")

    @property
    def frames(self) -> int:
        """Frames of the episode (10 Hz)."""
        return max(1, round(self.duration_s * 10))


@dataclass(frozen=True)
class Sweep:
    """What the rig sensed in one frame, with the ground truth beside it.

    Attributes
    ----------
    index : int
    state : TrafficState
        The traffic when the sweep was taken.
    vehicle_to_world : ndarray, shape (4, 4)
        Pose of the ego's vehicle frame (rear axle on the ground).
    scene : Scene or None
        None for the oracle (nothing is raycast).
    images : list of RangeImage
        Each sensor's sweep after weather (empty for the oracle).
    cloud : PointCloud
        All returns in the vehicle frame (with ground truth, for evaluation).
    objects : Boxes3D
        The vehicles within the sensors' reach in the vehicle frame (KITTI types).
    object_ids : ndarray of int64, shape (n,)
        Their actor ids.
    actors : tuple of sim.traffic.states.Actor
        The same vehicles as the traffic reports them (speeds included).
    """

    index: int
    state: TrafficState
    vehicle_to_world: np.ndarray
    scene: Scene | None
    images: list
    cloud: PointCloud
    objects: Boxes3D
    object_ids: np.ndarray
    actors: tuple


@dataclass(frozen=True)
class Frame(Sweep):
    """One frame of the loop: the :class:`Sweep` and what perception and planning made of it.

    Attributes
    ----------
    detections : Detections or None
        The detector's output in the vehicle frame (None for the oracle).
    kept : ndarray of bool, shape (m,)
        Detections the filter keeps.
    obstacles : Obstacles
        What the planner sees: confirmed tracks (ids are track ids), or the
        ground truth for the oracle filter.
    truth : Obstacles
        Every vehicle in reach, true box and velocity (ids are actor ids).
    obstacle_sources : dict of int -> tuple of str
        Ground-truth sources (:func:`detection_sources`) of each obstacle,
        by id: for evaluation only, computed after detection.
    collision : bool
        The ego's footprint overlaps another vehicle's.
    plan, oracle : Plan or None
        The ego's and the shadow oracle's decisions (None with the planner off).
    accel_mps2 : float
        Acceleration applied until the next frame (0 with the planner off).
    """

    detections: Detections | None
    kept: np.ndarray
    obstacles: Obstacles
    truth: Obstacles
    obstacle_sources: dict
    collision: bool
    plan: Plan | None = None
    oracle: Plan | None = None
    accel_mps2: float = 0.0


@dataclass(frozen=True)
class LoopState:
    """What one frame hands the next: actuator, tracker and both planners' holds."""

    actuator: ActuatorState = field(default_factory=ActuatorState)
    tracker: TrackerState = field(default_factory=TrackerState)
    hold: HoldState = field(default_factory=HoldState)
    oracle_hold: HoldState = field(default_factory=HoldState)


def _vehicle_box(actor, reflectivity: float) -> VehicleBox:
    return VehicleBox(
        actor.actor_id,
        actor.x_m,
        actor.y_m,
        actor.yaw_rad,
        actor.length_m,
        actor.width_m,
        actor.height_m,
        reflectivity,
        SHAPE_OF_CLASS[actor.vehicle_class],
    )


def make_detector(spec: EpisodeSpec, rig: Rig):
    """The episode's detector: the mock (calibrated for the rig, or from a file) or files."""
    if spec.detector == "mock":
        return DensityDetector(default_config(spec.rig))
    path = Path(spec.detector)
    if path.is_file() and path.suffix == ".json":
        from sim.detector import DetectorConfig

        return DensityDetector(DetectorConfig.load(path))
    if path.is_dir():
        from adathresh.kitti.io import read_calib
        from sim.export import ExportConfig

        calib_file = path.parent / "calib" / "000000.txt"
        calib = read_calib(calib_file) if calib_file.is_file() else ExportConfig().calib
        return FileDetector(path, calib, rig.export_to_vehicle)
    raise InputError(
        f"detector: {spec.detector!r} is neither 'mock', a detector configuration (.json) "
        "nor a directory of KITTI result files"
    )


class Pipeline:
    """The stages of one episode, built from its spec; :meth:`frames` runs them.

    Parameters
    ----------
    spec : EpisodeSpec
    closed_loop : bool
        Plan and act on the filtered detections (``run``); False holds the
        ego's speed and skips the planner (``scan``).
    """

    def __init__(self, spec: EpisodeSpec, closed_loop: bool = True):
        self.spec = spec
        self.closed_loop = closed_loop
        self.rig = rig_preset(spec.rig)
        self.oracle_only = spec.filter == ORACLE
        self.filter = None if self.oracle_only else resolve_params(spec.filter)
        self.weather = parse_spec(spec.weather)
        situation = make_scenario(spec.situation, **dict(spec.situation_params))
        self.reach_m = max(s.max_range_m for s in self.rig.sensors) + self.rig.vehicle_length_m
        # The ego in highway-env has the rig vehicle's body and limits.
        self.traffic = HighwayTraffic(spec.traffic.for_rig(self.rig, self.reach_m), situation)
        self.traffic_seed = int(seed_sequence(spec.seed, "traffic").generate_state(1)[0])
        road = self.traffic.road_geometry
        self.static = build_static(road, spec.scene)
        self.poses = np.stack(self.rig.poses)
        self.sensor_origin_xy = self.rig.export_to_vehicle[:2, 3]
        self.detector = None if self.oracle_only else make_detector(spec, self.rig)
        self.planner = PlannerConfig.for_rig(
            self.rig,
            RIG_EGO_TYPE[spec.rig],
            desired_speed_mps=min(40.0, max(spec.traffic.ego_speed_mps, 1.0)),
        )
        self._sensor_rngs = [stream(spec.seed, "sensor", i) for i in range(len(self.rig.sensors))]
        self._paint_rng = stream(spec.seed, "paint")
        self._paint: dict[int, float] = {}
        self.vegetation = None
        if self.weather.vegetation is not None:
            # Planted once, along the stretch the ego can cover (the road is endless).
            first, last = self.traffic.ego_span_m(spec.duration_s)
            roadside = Roadside(
                road.y_max_m,
                road.y_min_m,
                max(road.start_x_m, first - self.reach_m),
                min(road.end_x_m, last + self.reach_m),
            )
            self.vegetation = place_volumes(
                roadside, self.weather.vegetation, stream(spec.seed, "vegetation")
            )
        self.timings_ms: dict[str, float] = {}
        self._last_detection: dict[int, int] = {}
        self._sources_by_track: dict[int, tuple[str, ...]] = {}

    # ------------------------------------------------------------ the loop
    def frames(self) -> Iterator[Frame]:
        """Every frame of the episode, the loop closed when ``closed_loop``."""
        state = self._timed("traffic", self.traffic.reset, self.traffic_seed)
        memory = LoopState()
        for index in range(self.spec.frames):
            frame, memory = self.step(index, state, memory)
            yield frame
            state = self._timed("traffic", self.traffic.step, frame.accel_mps2)

    def sweeps(self) -> Iterator[Sweep]:
        """Every sweep of the episode with the ego holding its speed (``adathresh scan``)."""
        state = self._timed("traffic", self.traffic.reset, self.traffic_seed)
        for index in range(self.spec.frames):
            yield self.sense(index, state)
            state = self._timed("traffic", self.traffic.step, 0.0)

    def step(self, index: int, state: TrafficState, memory: LoopState):
        """One frame at ``state``; returns the frame and what the next frame remembers."""
        frame, memory = self.perceive(index, state, memory)
        if not self.closed_loop:
            return frame, memory
        applied = memory.actuator.accel_mps2
        ego_plan, hold = self._timed("plan", self.plan, frame.obstacles, state, applied,
                                     memory.hold)  # fmt: skip
        oracle_plan, oracle_hold = self._timed("plan", self.plan, frame.truth, state, applied,
                                               memory.oracle_hold)  # fmt: skip
        memory = replace(memory, hold=hold, oracle_hold=oracle_hold)
        accel, memory = self.act(ego_plan.accel_mps2, memory)
        return replace(frame, plan=ego_plan, oracle=oracle_plan, accel_mps2=accel), memory

    def sense(self, index: int, state: TrafficState) -> Sweep:
        """Scene, raycast, weather and points at ``state``, and the ground truth."""
        pose = self.vehicle_to_world(state)
        scene, near = self._timed("scene", self.scene, state)
        images = self._timed("raycast", self.raycast, scene, pose, state) if scene else []
        images = self._timed("weather", self.apply_weather, images, pose, state, index)
        cloud = self._timed("points", merged_cloud, images)
        objects, object_ids = self.ground_truth(state, pose, near)
        return Sweep(index, state, pose, scene, images, cloud, objects, object_ids, tuple(near))

    def perceive(self, index: int, state: TrafficState, memory: LoopState):
        """Everything up to the planner: the sweep, then detect, filter and track."""
        sweep = self.sense(index, state)
        truth = self.true_obstacles(state, sweep.vehicle_to_world, sweep.actors)
        if sweep.scene is None:  # the oracle filter: perception is the ground truth
            detections, kept = None, np.zeros(0, bool)
            obstacles, sources = truth, dict.fromkeys(truth.ids.tolist(), ("VEHICLE",))
        else:
            detections = self._timed("detect", self.detect, sweep.cloud, index)
            kept = self._timed("filter", self.keep, detections)
            obstacles, tracker = self._timed("track", self.track, detections, kept,
                                             sweep.vehicle_to_world, state,
                                             memory.tracker)  # fmt: skip
            memory = replace(memory, tracker=tracker)
            sources = self._track_sources(obstacles, detections, sweep.cloud)
        frame = Frame(
            **vars(sweep),
            detections=detections,
            kept=kept,
            obstacles=obstacles,
            truth=truth,
            obstacle_sources=sources,
            collision=self.collides(state, truth),
        )
        return frame, memory

    def act(self, command_mps2: float, memory: LoopState) -> tuple[float, LoopState]:
        """The actuator (dead time, jerk limits) on a command; the acceleration to apply."""
        actuator = self._timed("act", actuate, memory.actuator, command_mps2,
                               self.planner.limits, 0.1)  # fmt: skip
        return actuator.accel_mps2, replace(memory, actuator=actuator)

    # ------------------------------------------------------------- stages
    def vehicle_to_world(self, state: TrafficState) -> np.ndarray:
        """Pose of the ego's vehicle frame: the rear axle under the body centre's line."""
        ego = state.ego
        back = self.rig.reference_x_m
        return level_pose(
            ego.x_m + back * np.cos(ego.yaw_rad), ego.y_m + back * np.sin(ego.yaw_rad), 0.0,
            ego.yaw_rad,
        )  # fmt: skip

    def scene(self, state: TrafficState) -> tuple[Scene | None, list]:
        """The vehicles within the sensors' reach, placed in the static scene."""
        ego = state.ego
        near = [a for a in state.actors if abs(a.x_m - ego.x_m) <= self.reach_m]
        if self.oracle_only:
            return None, near
        vehicles = [_vehicle_box(a, self._reflectivity(a.actor_id)) for a in near]
        window = (ego.x_m - self.reach_m, ego.x_m + self.reach_m)
        return assemble(self.static, vehicles, self.ego_body(state), window), near

    def ego_body(self, state: TrafficState) -> VehicleBox:
        """The ego's own body in the scene (occludes, returns nothing): the traffic's ego,
        which has the rig vehicle's footprint (:meth:`TrafficConfig.for_rig`)."""
        return _vehicle_box(state.ego, 0.0)

    def raycast(self, scene: Scene, pose: np.ndarray, state: TrafficState) -> list[RangeImage]:
        """One sweep of every sensor (range noise from each sensor's stream)."""
        return render_rig(scene, self.rig, pose, self._sensor_rngs, state.time_s, self.spec.backend)

    def apply_weather(self, images, pose: np.ndarray, state: TrafficState, index: int) -> list:
        """Each sweep through the weather, from the stream of its sensor and frame."""
        if self.weather.is_clear or not images:
            return images
        movers = [state.ego, *state.actors]
        vehicles = Vehicles(
            np.array([[a.x_m, a.y_m, a.height_m / 2] for a in movers]),
            np.array([[a.length_m, a.width_m, a.height_m] for a in movers]),
            np.array([a.yaw_rad for a in movers]),
            np.array([max(a.speed_mps, 0.0) for a in movers]),
        )
        out = []
        for i, (image, mount) in enumerate(zip(images, self.rig.poses, strict=True)):
            context = WeatherContext(np.linalg.inv(pose @ mount), self.vegetation, vehicles)
            seed = seed_sequence(self.spec.seed, "weather", i, index)
            out.append(apply_weather(image, self.weather, seed, context).image)
        return out

    def ground_truth(
        self, state: TrafficState, pose: np.ndarray, near
    ) -> tuple[Boxes3D, np.ndarray]:
        """The vehicles in reach as boxes in the vehicle frame, and their actor ids."""
        ego = state.ego
        world_to_vehicle = np.linalg.inv(pose)
        centers = np.array([[a.x_m, a.y_m, a.height_m / 2, 1.0] for a in near]).reshape(-1, 4)
        boxes = Boxes3D(
            (centers @ world_to_vehicle.T)[:, :3],
            np.array([[a.length_m, a.width_m, a.height_m] for a in near]).reshape(-1, 3),
            np.array([a.yaw_rad - ego.yaw_rad for a in near]),
            np.array([KITTI_CLASS[a.vehicle_class] for a in near], dtype=np.str_),
        )
        return boxes, np.array([a.actor_id for a in near], dtype=np.int64)

    def detect(self, cloud: PointCloud, index: int) -> Detections:
        """The detector on what a detector may see of the cloud, from its stream per frame."""
        rng = stream(self.spec.seed, "detector", index)
        return self.detector.detect(cloud.observed(self.poses), rng, index)

    def distances(self, boxes: Boxes3D) -> np.ndarray:
        """The filter's d: horizontal distance from the rig's export origin, metres."""
        return np.hypot(*(boxes.centers[:, :2] - self.sensor_origin_xy).T)

    def keep(self, detections: Detections) -> np.ndarray:
        """Which detections pass the threshold filter."""
        boxes = detections.boxes
        return keep_mask(self.filter, boxes.scores, self.distances(boxes), boxes.labels)

    def collides(self, state: TrafficState, truth: Obstacles) -> bool:
        """The ego touches another vehicle: its box overlaps ours, or highway-env saw a crash.

        highway-env detects collisions within its sub-steps and then pushes
        the two bodies apart, so the state a frame sees can show them
        separated; its ``crashed`` flag (sticky; the episode ends at the first
        collision) catches those, the box test (:func:`sim.control.touches_ego`)
        the overlaps highway-env does not resolve.
        """
        touching = touches_ego(truth, self.planner, self.rig.vehicle_length_m).any()
        return bool(touching or state.ego.crashed)

    def track(self, detections, kept, pose, state, tracker):
        """Confirmed tracks as obstacles (this frame's detections and coasting tracks).

        Obstacle ids are track ids; the state carries, per track, the
        detection index it last took (:attr:`_last_detection`).
        """
        world = _transformed(detections.boxes.subset(kept), pose)
        tracker, tracked = track(tracker, world, state.time_s, self.spec.tracker)
        b, coast = tracked.boxes, tracked.coasted
        tracks_then_coasting = (
            (b.centers[:, 0], coast.xy_m[:, 0]),
            (b.centers[:, 1], coast.xy_m[:, 1]),
            (b.sizes[:, 0], coast.box_m[:, 0]),
            (b.sizes[:, 1], coast.box_m[:, 1]),
            (b.yaw, coast.box_m[:, 2]),
            (tracked.velocity_mps, coast.velocity_mps),
            (tracked.track_ids, coast.track_ids),
        )  # np.concatenate, not np.r_ (~15 us a call on the project's machine)
        obstacles = Obstacles.from_world(*map(np.concatenate, tracks_then_coasting), pose)
        self._last_detection = dict(
            zip(tracked.track_ids.tolist(), np.flatnonzero(kept)[tracked.index].tolist(),
                strict=True)
        )  # fmt: skip
        return obstacles, tracker

    def plan(self, obstacles: Obstacles, state: TrafficState, applied: float, hold: HoldState):
        """IDM and emergency braking, then the standstill hold (for the ego and the oracle)."""
        speed = state.ego.speed_mps
        decision = plan(obstacles, speed, self.planner)
        return standstill_hold(decision, hold, obstacles, speed, applied, self.planner)

    def _track_sources(self, obstacles, detections, cloud) -> dict:
        """Sources of each obstacle: its detection's this frame, else its track's last."""
        per_detection = detection_sources(detections, cloud)
        for track_id, index in self._last_detection.items():
            self._sources_by_track[track_id] = per_detection[index]
        return {i: self._sources_by_track.get(i, ()) for i in obstacles.ids.tolist()}

    def true_obstacles(self, state: TrafficState, pose: np.ndarray, near) -> Obstacles:
        """Every vehicle in reach with its true box and velocity (the oracle's perception)."""
        return Obstacles.from_world(
            [a.x_m for a in near],
            [a.y_m for a in near],
            [a.length_m for a in near],
            [a.width_m for a in near],
            [a.yaw_rad for a in near],
            np.array([[a.vx_mps, a.vy_mps] for a in near]).reshape(-1, 2),
            np.array([a.actor_id for a in near], dtype=np.int64),
            pose,
        )

    # ------------------------------------------------------------ helpers
    def _reflectivity(self, actor_id: int) -> float:
        if actor_id not in self._paint:
            self._paint[actor_id] = float(paint_reflectivity(self._paint_rng, 1)[0])
        return self._paint[actor_id]

    def _timed(self, stage: str, func, *args):
        start = time.perf_counter()
        out = func(*args)
        self.timings_ms[stage] = self.timings_ms.get(stage, 0.0) + 1e3 * (
            time.perf_counter() - start
        )
        return out


def _transformed(boxes: Boxes3D, pose: np.ndarray) -> Boxes3D:
    """Boxes moved by a level 4x4 pose (rotation about z and translation)."""
    yaw = math.atan2(pose[1, 0], pose[0, 0])
    return Boxes3D(
        boxes.centers @ pose[:3, :3].T + pose[:3, 3],
        boxes.sizes,
        boxes.yaw + yaw,
        boxes.labels,
        boxes.scores,
    )


def detection_sources(detections: Detections, cloud: PointCloud) -> list[tuple[str, ...]]:
    """Per detection, the ground-truth sources of at least :data:`SOURCE_SHARE` of its points."""
    m, n_sources = len(detections), len(SOURCE_NAMES)
    member = detections.point_detection >= 0
    pair = detections.point_detection[member].astype(np.int64) * n_sources + cloud.source[member]
    table = np.bincount(pair, minlength=m * n_sources).reshape(m, n_sources)
    share = table / np.maximum(table.sum(axis=1, keepdims=True), 1)
    ranked = np.argsort(-share, axis=1)  # per row, as np.argsort(-row)
    shown = np.take_along_axis(share, ranked, axis=1) >= SOURCE_SHARE
    return [
        tuple(SOURCE_NAMES[k] for k, ok in zip(order, keep, strict=True) if ok)
        for order, keep in zip(ranked.tolist(), shown.tolist(), strict=True)
    ]


def detection_objects(detections: Detections, cloud: PointCloud) -> np.ndarray:
    """Per detection, the object id most of its vehicle points belong to (-1: none)."""
    m = len(detections)
    out = np.full(m, -1, np.int64)
    member = (detections.point_detection >= 0) & (cloud.source == int(Source.VEHICLE))
    if not member.any():
        return out
    det, obj = detections.point_detection[member], cloud.object_id[member]
    # The (detection, object) pairs as one integer key each, in the pairs' lexicographic
    # order: np.unique of the 1-D keys, not of the (n, 2) rows (~10x slower).
    ids, rank = np.unique(obj, return_inverse=True)
    keys, counts = np.unique(det.astype(np.int64) * len(ids) + rank, return_counts=True)
    pair_det, pair_obj = keys // len(ids), ids[keys % len(ids)]
    order = np.lexsort((-counts, pair_det))  # per detection, most points first; ties: lower id
    pair_det, pair_obj = pair_det[order], pair_obj[order]
    first = np.ones(len(order), bool)
    first[1:] = pair_det[1:] != pair_det[:-1]
    out[pair_det[first]] = pair_obj[first]
    return out

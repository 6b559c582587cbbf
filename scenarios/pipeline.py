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
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from adathresh.filter import keep_mask
from adathresh.params import resolve_params
from adathresh.registry import param, validate_fields
from adathresh.types import Boxes3D, InputError
from sim import odd
from sim.control import (
    FRAME_PERIOD_S,
    ActuatorState,
    Obstacles,
    Plan,
    PlannerConfig,
    PlannerState,
    actuate,
    follower_ttc,
    in_path,
    plan,
    stack_preset,
    touches_ego,
)
from sim.detector import (
    DensityDetector,
    Detections,
    FileDetector,
    default_config,
    object_appearance,
)
from sim.export import KITTI_CLASS
from sim.lidar import Rig, level_pose, rig_preset
from sim.lidar_data import SOURCE_NAMES, PointCloud, RangeImage, Source
from sim.raycast import BACKENDS
from sim.render import merged_cloud, render_rig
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
from sim.tracking import Tracker, TrackerConfig, TrackerState, Tracks
from sim.traffic import (
    HighwayTraffic,
    RoadGeometry,
    TrafficConfig,
    TrafficState,
    make_scenario,
)
from weather import (
    Roadside,
    Vehicles,
    Volumes,
    WeatherContext,
    WeatherSpec,
    apply_weather,
    parse_spec,
    place_volumes,
)

#: The ego type (its limits, :data:`sim.control.EGO_LIMITS`) of each rig's vehicle.
RIG_EGO_TYPE = {"car_1x32": "car", "van_4x32": "van", "bus_6x32": "bus", "car_1x64": "car"}

#: Detections and ground truth farther than this from the sensor are not scored
#: (recall, precision): the paper's 0-60 m range.
EVALUATED_RANGE_M = 60.0

#: A labelled vehicle with fewer returns than this cannot be detected: not counted in recall.
DETECTABLE_POINTS = 5

#: A detection is attributed to every source holding at least this share of its points.
SOURCE_SHARE = 0.2

ORACLE = "oracle"

#: Warm-up of a situation with random traffic, s: traffic settles into equilibrium
#: gaps and speeds (its spawn only approximates them) with the oracle driving.
RANDOM_TRAFFIC_WARMUP_S = 10.0

#: The last seconds of a warm-up in which the sensors, the detector, the filter
#: and the tracker already run, so that the clock starts with tracks that are
#: confirmed and have converged velocities (confirmation takes 3 hits in 6 frames).
WARMUP_SENSING_S = 2.0


def seed_param():
    """A spec's seed: a non-negative integer that keys every random stream."""
    return param(0, "1", "seed of every random stream", low=0, high=2**63 - 1, integer=True)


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
        Simulated time counted, after the warm-up; one frame per 0.1 s.
    warmup_s : float or None
        Time driven before the clock starts, with the oracle driving and
        nothing counted (:meth:`Pipeline.frames`); None: the situation's,
        :data:`RANDOM_TRAFFIC_WARMUP_S` for random traffic and 0 for the
        scripted situations, whose set-up at t = 0 is the test.
    detector : str
        ``mock`` (:class:`sim.detector.DensityDetector`, the rig's calibrated
        configuration), a detector configuration file (``*.json``), or a
        directory of KITTI result files (:class:`sim.detector.FileDetector`).
    traffic : TrafficConfig
    stack : str
        The perception-to-planning stack after the filter (:data:`sim.control.STACKS`):
        ``production`` (the default) or ``raw``.
    tracker : TrackerConfig or None
        The tracker; None: the stack's own.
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
    seed: int = seed_param()
    duration_s: float = param(
        20.0, "s", "simulated time counted", low=0.0, high=36_000.0, low_open=True
    )
    warmup_s: float | None = param(
        None, "s", "time driven before the clock starts", low=0.0, high=600.0, optional=True
    )
    detector: str = "mock"
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    stack: str = "production"
    tracker: TrackerConfig | None = None
    scene: SceneConfig = field(default_factory=SceneConfig)
    backend: str = "auto"

    def __post_init__(self):
        validate_fields(self)
        if self.rig not in RIG_EGO_TYPE:
            raise InputError(f"rig: unknown preset {self.rig!r}; valid: {', '.join(RIG_EGO_TYPE)}")
        for name in ("traffic", "tracker", "scene"):
            kind = {"traffic": TrafficConfig, "tracker": TrackerConfig, "scene": SceneConfig}
            value = getattr(self, name)
            if not isinstance(value, kind[name]) and not (name == "tracker" and value is None):
                raise InputError(f"{name}: expected a {kind[name].__name__}")
        stack_preset(self.stack)
        if self.backend not in BACKENDS:
            raise InputError(f"backend: {self.backend!r}; valid: {', '.join(BACKENDS)}")
        pairs = tuple(tuple(p) for p in self.situation_params)
        if any(len(p) != 2 or not isinstance(p[0], str) for p in pairs):
            raise InputError(f"situation_params: expected (name, value) pairs, got {pairs!r}")
        object.__setattr__(self, "situation_params", pairs)
        # what the pipeline parses, parsed once here: a bad spec fails where it is made
        parse_spec(self.weather)
        if self.filter != ORACLE:
            resolve_params(self.filter)
        make_scenario(self.situation, **dict(pairs))

    @property
    def frames(self) -> int:
        """Frames of the episode (10 Hz)."""
        return max(1, round(self.duration_s / FRAME_PERIOD_S))


@dataclass(frozen=True)
class SensedFrame:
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
class Frame(SensedFrame):
    """One frame of the loop: the :class:`SensedFrame` and what perception and planning made
    of it.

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
    obstacle_actors : dict of int -> int
        The labelled vehicle (actor id) most of each obstacle's vehicle
        points belong to (:func:`detection_objects`), -1 for none; for
        evaluation only.
    collision : bool
        The ego's footprint overlaps another vehicle's.
    rear_collision : bool
        ... and that vehicle is behind the ego (it was hit from behind).
    plan, oracle : Plan or None
        The ego's and the shadow oracle's decisions (None with the planner off).
    accel_mps2 : float
        Acceleration applied until the next frame (0 with the planner off).
    oracle_accel_mps2 : float
        What the ego's actuator would apply on the oracle's commands (the shadow's).
    oracle_path : frozenset of int
        Actor ids of the vehicles in the oracle's path (evaluation only).
    follower_ttc_s : float
        TTC of the true vehicle closing on the ego from behind (inf: none).
    """

    detections: Detections | None
    kept: np.ndarray
    obstacles: Obstacles
    truth: Obstacles
    obstacle_sources: dict
    obstacle_actors: dict
    collision: bool
    rear_collision: bool = False
    plan: Plan | None = None
    oracle: Plan | None = None
    accel_mps2: float = 0.0
    oracle_accel_mps2: float = 0.0
    oracle_path: frozenset = frozenset()
    follower_ttc_s: float = math.inf


@dataclass(frozen=True)
class LoopState:
    """What one frame hands the next.

    Attributes
    ----------
    actuator, oracle_actuator : ActuatorState
        The ego's actuator, and the shadow oracle's (fed with the oracle's
        commands at the ego's states: what the ego would apply had it
        followed the oracle so far).
    tracker : TrackerState
    planner, oracle_planner : PlannerState
    track_truth : dict of int -> (tuple of str, int)
        Per track id, the ground-truth sources and actor of the detection it
        last took (evaluation only; the stack never reads it).
    """

    actuator: ActuatorState = field(default_factory=ActuatorState)
    oracle_actuator: ActuatorState = field(default_factory=ActuatorState)
    tracker: TrackerState = field(default_factory=TrackerState)
    planner: PlannerState = field(default_factory=PlannerState)
    oracle_planner: PlannerState = field(default_factory=PlannerState)
    track_truth: dict = field(default_factory=dict)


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


def tracker_config(spec: EpisodeSpec) -> TrackerConfig:
    """The episode's tracker configuration: the spec's own, else its stack's."""
    return spec.tracker or stack_preset(spec.stack).tracker


def make_tracker(spec: EpisodeSpec, road: RoadGeometry) -> Tracker:
    """The episode's tracker (:func:`tracker_config`) on the road's lanes."""
    return Tracker(tracker_config(spec), tuple(road.lane_center_y_m), road.lane_width_m)


def make_planner(spec: EpisodeSpec, rig: Rig, desired_speed_mps: float) -> PlannerConfig:
    """The ego's planner: the rig vehicle's limits and footprint, the stack's settings and
    a desired speed (clipped to 1 to 40 m/s)."""
    return PlannerConfig.for_rig(
        rig,
        RIG_EGO_TYPE[spec.rig],
        spec.stack,
        desired_speed_mps=min(40.0, max(desired_speed_mps, 1.0)),
    )


def domain_speeds(spec: EpisodeSpec, rig: Rig, weather: WeatherSpec) -> tuple[float, float]:
    """The fastest the human drivers and the ego may go in the episode's air (:mod:`sim.odd`),
    m/s, infinite where nothing binds.

    The ego's reaction is its actuator's dead time plus the frames its stack takes
    to confirm a track and to engage a brake stage (:func:`sim.odd.ego_speed_mps`
    adds the brake's build-up), so the oracle row of a stack drives the speeds of
    that stack.
    """
    planner = PlannerConfig.for_rig(rig, RIG_EGO_TYPE[spec.rig], spec.stack)
    frames = tracker_config(spec).confirm_hits + planner.aeb_frames
    reaction_s = planner.limits.delay_s + frames * FRAME_PERIOD_S
    human = odd.human_speed_mps(weather.visibility_m)
    sensed = odd.ego_speed_mps(
        rig, planner.limits, reaction_s, planner.jam_gap_m, weather.atmospheric_extinction_per_m
    )
    return human, min(human, sensed)


def held_speeds(specs) -> list[str]:
    """One line per weather, rig and stack whose speed (:func:`domain_speeds`) holds the ego
    below the speed its episodes ask for, for a command to say so; empty where none does."""
    lines = {}
    for spec in specs:
        asked = spec.traffic.ego_speed_mps
        key = (spec.weather, spec.rig, spec.stack, spec.tracker, asked)
        if key in lines:
            continue
        _, ego = domain_speeds(spec, rig_preset(spec.rig), parse_spec(spec.weather))
        lines[key] = (
            f"the ego's {asked:g} m/s is held to {ego:.1f} m/s in {spec.weather} on {spec.rig}, "
            f"the speed the weather allows (adathresh weather --check {spec.weather})"
            if asked > ego
            else None
        )
    return [line for line in lines.values() if line]


def plant_vegetation(
    spec: EpisodeSpec,
    weather: WeatherSpec,
    traffic: HighwayTraffic,
    warmup_s: float,
    reach_m: float,
) -> Volumes | None:
    """The roadside volumes of the weather's vegetation, planted once along the stretch the
    ego can cover in the warm-up and the episode, plus the sensors' reach each way (the road
    is endless); None without vegetation."""
    if weather.vegetation is None:
        return None
    road = traffic.road_geometry
    first, last = traffic.ego_span_m(warmup_s + spec.duration_s)
    roadside = Roadside(
        road.y_max_m,
        road.y_min_m,
        max(road.start_x_m, first - reach_m),
        min(road.end_x_m, last + reach_m),
    )
    return place_volumes(roadside, weather.vegetation, stream(spec.seed, "vegetation"))


class Pipeline:
    """The stages of one episode, built from its spec; :meth:`frames` runs them.

    Parameters
    ----------
    spec : EpisodeSpec
    closed_loop : bool
        Plan and act on the filtered detections (``run``); False lets the
        oracle drive, on the ground truth, as in a run's oracle row (``scan``,
        calibration: a careful driver's frames, never an ego that holds its
        speed into the car ahead).
    """

    def __init__(self, spec: EpisodeSpec, closed_loop: bool = True):
        self.spec = spec
        self.closed_loop = closed_loop
        self.rig = rig_preset(spec.rig)
        self.oracle_only = spec.filter == ORACLE
        self.filter = None if self.oracle_only else resolve_params(spec.filter)
        self.weather = parse_spec(spec.weather)
        situation = make_scenario(spec.situation, **dict(spec.situation_params))
        default_warmup = RANDOM_TRAFFIC_WARMUP_S if situation.random_traffic else 0.0
        self.warmup_s = default_warmup if spec.warmup_s is None else float(spec.warmup_s)
        self.warmup_frames = round(self.warmup_s / FRAME_PERIOD_S)
        self.reach_m = max(s.max_range_m for s in self.rig.sensors) + self.rig.vehicle_length_m
        # The ego in highway-env has the rig vehicle's body and limits.
        # Everyone drives within the air's domain speeds (sim.odd); in clear air nothing binds.
        traffic = odd.traffic_within(spec.traffic, *domain_speeds(spec, self.rig, self.weather))
        self.traffic = HighwayTraffic(traffic.for_rig(self.rig, self.reach_m), situation)
        self.traffic_seed = int(seed_sequence(spec.seed, "traffic").generate_state(1)[0])
        road = self.traffic.road_geometry
        self.static = build_static(road, spec.scene)
        self.poses = np.stack(self.rig.poses)
        self.sensor_origin_xy = self.rig.export_to_vehicle[:2, 3]
        self.detector = None if self.oracle_only else make_detector(spec, self.rig)
        self.tracker = make_tracker(spec, road)
        self.planner = make_planner(spec, self.rig, traffic.ego_speed_mps)
        self.vegetation = plant_vegetation(
            spec, self.weather, self.traffic, self.warmup_s, self.reach_m
        )
        self._sensor_rngs = [stream(spec.seed, "sensor", i) for i in range(len(self.rig.sensors))]
        self._paint_rng = stream(spec.seed, "paint")
        self._paint: dict[int, float] = {}
        self.timings_ms: dict[str, float] = {}

    # ------------------------------------------------------------ the loop
    def start(self) -> tuple[TrafficState, LoopState]:
        """Reset the traffic and run the warm-up; the state and the memory at frame 0.

        The warm-up (:attr:`warmup_frames`, frames -W to -1): the oracle drives,
        the ego's actuator applies its commands, and in the last
        :data:`WARMUP_SENSING_S` the whole stack runs beside it (its own
        commands unused), so that at frame 0 the traffic has settled and the
        tracker holds confirmed tracks. Nothing of it is counted, and the stage
        timings restart at frame 0.
        """
        with self.timed("traffic"):
            state = self.traffic.reset(self.traffic_seed)
        memory = LoopState()
        sensing = round(WARMUP_SENSING_S / FRAME_PERIOD_S)
        if (
            not self.closed_loop
            or self.oracle_only
            or not isinstance(self.detector, DensityDetector)
        ):
            sensing = 0  # nothing to warm up, or no files before frame 0
        for index in range(-self.warmup_frames, 0):
            if index >= -sensing:
                frame, memory = self.step(index, state, memory, oracle_drives=True)
                accel = frame.accel_mps2
            else:
                accel, memory = self.shadow_step(state, memory)
            state = self.traffic.step(accel)
        self.timings_ms.clear()
        return state, memory

    def frames(self) -> Iterator[Frame]:
        """Every counted frame of the episode (after :meth:`start`), the loop closed when
        ``closed_loop``."""
        state, memory = self.start()
        for index in range(self.spec.frames):
            frame, memory = self.step(index, state, memory)
            yield frame
            with self.timed("traffic"):
                state = self.traffic.step(frame.accel_mps2)

    def sweeps(self) -> Iterator[SensedFrame]:
        """Every sweep of the oracle-driven episode, after the warm-up (``adathresh scan``):
        the sweeps a run's oracle row sees, without detection."""
        state, memory = self.start()
        for index in range(self.spec.frames):
            yield self.sense(index, state)
            accel, memory = self.shadow_step(state, memory)
            with self.timed("traffic"):
                state = self.traffic.step(accel)

    def step(self, index: int, state: TrafficState, memory: LoopState, oracle_drives=False):
        """One frame at ``state``; returns the frame and what the next frame remembers.

        With ``oracle_drives`` (the warm-up) the oracle's command is applied
        instead of the ego's.
        """
        frame, memory = self.perceive(index, state, memory)
        if not self.closed_loop:
            accel, memory = self.shadow_step(state, memory, frame.truth)
            return replace(frame, accel_mps2=accel), memory
        speed = state.ego.speed_mps
        with self.timed("plan"):
            ego_plan, planner = plan(frame.obstacles, speed, self.planner, memory.planner)
            oracle_plan, oracle_planner = plan(
                frame.truth, speed, self.planner, memory.oracle_planner
            )
        oracle_actuator = actuate(
            memory.oracle_actuator,
            oracle_plan.accel_mps2,
            self.planner.limits,
            FRAME_PERIOD_S,
            oracle_plan.emergency,
        )
        memory = replace(
            memory,
            planner=planner,
            oracle_planner=oracle_planner,
            oracle_actuator=oracle_actuator,
        )
        accel, memory = self.act(oracle_plan if oracle_drives else ego_plan, memory)
        truth = frame.truth
        frame = replace(
            frame,
            plan=ego_plan,
            oracle=oracle_plan,
            accel_mps2=accel,
            oracle_accel_mps2=oracle_actuator.accel_mps2,
            oracle_path=frozenset(truth.ids[in_path(truth, self.planner, speed)[0]].tolist()),
            follower_ttc_s=follower_ttc(truth, self.planner, self.rig.vehicle_length_m, speed),
        )
        return frame, memory

    def shadow_step(
        self, state: TrafficState, memory: LoopState, truth: Obstacles | None = None
    ) -> tuple[float, LoopState]:
        """The oracle plans on the truth (``truth``, or the true obstacles at ``state``) and
        drives: a warm-up frame, or a frame of an open-loop pipeline."""
        if truth is None:
            truth = self.true_obstacles(state, self.vehicle_to_world(state), self.near(state))
        oracle_plan, oracle_planner = plan(
            truth, state.ego.speed_mps, self.planner, memory.oracle_planner
        )
        oracle_actuator = actuate(
            memory.oracle_actuator,
            oracle_plan.accel_mps2,
            self.planner.limits,
            FRAME_PERIOD_S,
            oracle_plan.emergency,
        )
        memory = replace(memory, oracle_planner=oracle_planner, oracle_actuator=oracle_actuator)
        return self.act(oracle_plan, memory)

    def sense(self, index: int, state: TrafficState) -> SensedFrame:
        """Scene, raycast, weather and points at ``state``, and the ground truth."""
        pose = self.vehicle_to_world(state)
        with self.timed("scene"):
            scene, near = self.scene(state)
        with self.timed("raycast"):
            images = self.raycast(scene, pose, state) if scene else []
        with self.timed("weather"):
            images = self.apply_weather(images, pose, state, index)
        with self.timed("points"):
            cloud = merged_cloud(images)
        objects, object_ids = self.ground_truth(state, pose, near)
        return SensedFrame(
            index, state, pose, scene, images, cloud, objects, object_ids, tuple(near)
        )

    def perceive(self, index: int, state: TrafficState, memory: LoopState):
        """Everything up to the planner: the sweep, then detect, filter and track; beside it,
        what only the evaluation reads (:meth:`evaluation`)."""
        sweep = self.sense(index, state)
        truth = self.true_obstacles(state, sweep.vehicle_to_world, sweep.actors)
        if sweep.scene is None:  # the oracle filter: perception is the ground truth
            detections, kept, obstacles, tracks = None, np.zeros(0, bool), truth, None
        else:
            with self.timed("detect"):
                detections = self.detect(sweep.cloud, index)
            with self.timed("filter"):
                kept = self.keep(detections)
            with self.timed("track"):
                tracker, tracks = self.track(
                    detections, kept, sweep.vehicle_to_world, state, memory.tracker
                )
            obstacles = track_obstacles(tracks, sweep.vehicle_to_world)
            memory = replace(memory, tracker=tracker)
        evaluation, memory = self.evaluation(sweep, truth, detections, kept, tracks, memory)
        frame = Frame(
            **vars(sweep),
            detections=detections,
            kept=kept,
            obstacles=obstacles,
            truth=truth,
            **evaluation,
        )
        return frame, memory

    def evaluation(self, sweep, truth, detections, kept, tracks, memory):
        """The frame's fields that only the evaluation reads, never the ego: each obstacle's
        ground-truth sources and labelled vehicle (remembered while its track coasts), and
        whether the ego touches a vehicle, and from behind; with the memory updated.

        ``tracks`` is None for the oracle filter, whose obstacles are the truth.
        """
        if tracks is None:
            ids = truth.ids.tolist()
            track_truth = {i: (("VEHICLE",), i) for i in ids}
        else:
            ids = tracks.track_ids.tolist()
            track_truth = _track_truth(tracks, detections, kept, sweep.cloud, memory.track_truth)
            memory = replace(memory, track_truth=track_truth)
        fields = {
            "obstacle_sources": {i: track_truth.get(i, ((), -1))[0] for i in ids},
            "obstacle_actors": {i: track_truth.get(i, ((), -1))[1] for i in ids},
            "collision": self.collides(sweep.state, truth),
            "rear_collision": self.hit_from_behind(truth),
        }
        return fields, memory

    def act(self, command: Plan, memory: LoopState) -> tuple[float, LoopState]:
        """The actuator (dead time, jerk limits) on a plan; the acceleration to apply."""
        with self.timed("act"):
            actuator = actuate(
                memory.actuator,
                command.accel_mps2,
                self.planner.limits,
                FRAME_PERIOD_S,
                command.emergency,
            )
        return actuator.accel_mps2, replace(memory, actuator=actuator)

    # ------------------------------------------------------------- stages
    def vehicle_to_world(self, state: TrafficState) -> np.ndarray:
        """Pose of the ego's vehicle frame: the rear axle under the body centre's line."""
        ego = state.ego
        back = self.rig.reference_x_m
        return level_pose(
            ego.x_m + back * np.cos(ego.yaw_rad),
            ego.y_m + back * np.sin(ego.yaw_rad),
            0.0,
            ego.yaw_rad,
        )

    def scene(self, state: TrafficState) -> tuple[Scene | None, list]:
        """The vehicles within the sensors' reach, placed in the static scene."""
        ego = state.ego
        near = self.near(state)
        if self.oracle_only:
            return None, near
        vehicles = [_vehicle_box(a, self._reflectivity(a.actor_id)) for a in near]
        window = (ego.x_m - self.reach_m, ego.x_m + self.reach_m)
        return assemble(self.static, vehicles, self.ego_body(state), window), near

    def near(self, state: TrafficState) -> list:
        """The other vehicles within the sensors' reach of the ego (along the road)."""
        ego_x = state.ego.x_m
        return [a for a in state.actors if abs(a.x_m - ego_x) <= self.reach_m]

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
            seed = seed_sequence(self.spec.seed, "weather", i, self.warmup_frames + index)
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
        """The detector on what a detector may see of the cloud, from its stream per frame,
        each object's appearance changing smoothly over the episode (:func:`object_appearance`)."""
        frame = self.warmup_frames + index
        rng = stream(self.spec.seed, "detector", frame)
        appearance = object_appearance(self.spec.seed, cloud.object_id, frame * FRAME_PERIOD_S)
        return self.detector.detect(cloud.observed(self.poses), rng, index, appearance)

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

    def hit_from_behind(self, truth: Obstacles) -> bool:
        """A vehicle whose centre is behind the ego's touches it."""
        touching = touches_ego(truth, self.planner, self.rig.vehicle_length_m)
        centre = self.planner.ego_front_m - self.rig.vehicle_length_m / 2
        return bool((touching & (truth.x_m < centre)).any())

    def track(self, detections, kept, pose, state, tracker):
        """The tracker on the kept detections in the world frame: (state, confirmed tracks).

        The tracker looks from the rig's export origin (the roof sensor of
        the car, a rig's virtual Velodyne) and takes the ego's speed along
        the road as its prior's fallback.
        """
        world = _transformed(detections.boxes.subset(kept), pose)
        observer = (pose @ self.rig.export_to_vehicle)[:2, 3]
        ego = state.ego
        speed = ego.speed_mps * math.cos(ego.yaw_rad)
        return self.tracker.step(tracker, world, state.time_s, observer, speed)

    def true_obstacles(self, state: TrafficState, pose: np.ndarray, near) -> Obstacles:
        """Every vehicle in reach with its true box, velocity and acceleration (the oracle's
        perception)."""
        return Obstacles.from_world(
            [a.x_m for a in near],
            [a.y_m for a in near],
            [a.length_m for a in near],
            [a.width_m for a in near],
            [a.yaw_rad for a in near],
            np.array([[a.vx_mps, a.vy_mps] for a in near]).reshape(-1, 2),
            np.array([a.actor_id for a in near], dtype=np.int64),
            pose,
            acceleration_mps2=np.array(
                [
                    [a.accel_mps2 * math.cos(a.yaw_rad), a.accel_mps2 * math.sin(a.yaw_rad)]
                    for a in near
                ]
            ).reshape(-1, 2),
        )

    # ------------------------------------------------------------ helpers
    def _reflectivity(self, actor_id: int) -> float:
        if actor_id not in self._paint:
            self._paint[actor_id] = float(paint_reflectivity(self._paint_rng, 1)[0])
        return self._paint[actor_id]

    @contextmanager
    def timed(self, stage: str):
        """Add the wall time of the ``with`` block to ``timings_ms[stage]``, ms."""
        start = time.perf_counter()
        try:
            yield
        finally:
            elapsed_ms = 1e3 * (time.perf_counter() - start)
            self.timings_ms[stage] = self.timings_ms.get(stage, 0.0) + elapsed_ms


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


def track_obstacles(tracks: Tracks, pose: np.ndarray) -> Obstacles:
    """Confirmed tracks as the planner's obstacles in the vehicle frame (ids are track ids)."""
    centre, box = tracks.center_xy_m, tracks.box_m
    return Obstacles.from_world(
        centre[:, 0],
        centre[:, 1],
        box[:, 0],
        box[:, 1],
        box[:, 2],
        tracks.velocity_mps,
        tracks.track_ids,
        pose,
        tracks.velocity_sigma_mps,
        tracks.acceleration_mps2,
        tracks.acceleration_sigma_mps2,
    )


def _track_truth(tracks: Tracks, detections, kept, cloud, before: dict) -> dict:
    """Per reported track, the ground-truth sources and actor of the detection it took this
    frame, or what ``before`` remembered of it while it coasts (evaluation only)."""
    rows = np.flatnonzero(kept)
    sources = detection_sources(detections, cloud)
    actors = detection_objects(detections, cloud)
    out = {}
    for track_id, row in zip(tracks.track_ids.tolist(), tracks.detection.tolist(), strict=True):
        if row >= 0:
            out[track_id] = (sources[rows[row]], int(actors[rows[row]]))
        else:
            out[track_id] = before.get(track_id, ((), -1))
    return out


def detection_sources(detections: Detections, cloud: PointCloud) -> list[tuple[str, ...]]:
    """Per detection, the ground-truth sources of at least :data:`SOURCE_SHARE` of its points."""
    m, n_sources = len(detections), len(SOURCE_NAMES)
    member = detections.point_detection >= 0
    pair = detections.point_detection[member].astype(np.int64) * n_sources + cloud.source[member]
    table = np.bincount(pair, minlength=m * n_sources).reshape(m, n_sources)
    table = table[detections.owner]  # a duplicate box shows its owner's points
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
    return out[detections.owner]  # a duplicate box is on its owner's object

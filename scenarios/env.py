"""A gymnasium environment: drive the ego on what survives the threshold filter.

``AdaThreshLidar-v0`` wraps :class:`scenarios.pipeline.Pipeline` with the
planner replaced by the agent: each step, the agent's longitudinal
acceleration goes through the ego's actuator (dead time, jerk limits) into
the traffic, then the next LiDAR frame is simulated, detected and filtered.

* Observation (``observation="detections"``, the default): a dict with
  ``detections``, a (``max_detections``, 8) float32 array of the kept
  detections nearest first, ``x, y, z, length, width, height, yaw, score``
  in the vehicle frame (metres, radians), zeros beyond ``count``, and
  ``mask`` (``max_detections``,) int8 marking the valid rows, plus
  ``ego_speed_mps`` (1,). ``observation="points"`` gives the merged point
  cloud instead: ``points`` (``max_points``, 4) x, y, z, intensity with
  its ``mask`` (the nearest ``max_points`` returns).
* Action: a (1,) float32 acceleration in m/s^2, within the ego type's
  limits (:data:`sim.control.EGO_LIMITS`).
* Reward per step: the distance travelled over what the desired speed
  would cover (1 at the desired speed), minus ``collision_penalty`` on a
  collision (which ends the episode) and ``hard_brake_penalty`` for every
  step whose applied deceleration reaches the ego type's hard-brake level.
* ``info``: this frame's ``time_s``, ``collision``, ``gap_m`` and ``ttc_s``
  (the true bumper gap to the vehicle ahead in the ego's path and the time to
  collision with it, ``inf`` when there is none or it is not closing), the
  shadow oracle's command for this frame ``oracle_accel_mps2`` (what a
  planner on ground truth would do now), the acceleration applied in the
  step that led here ``accel_mps2`` (0 at reset), and, when the episode ends,
  ``safety``: the episode's metrics
  (:func:`scenarios.safety.episode_safety`) as a dict.
* Episode length: ``duration_s`` at 10 Hz, ``duration_s / 0.1 - 1`` steps,
  after which the environment truncates itself. It is registered with the
  default's ``max_episode_steps`` (:data:`MAX_EPISODE_STEPS`, 199); with
  another ``duration_s``, pass ``max_episode_steps`` to ``gymnasium.make``
  too, or the shorter of the two ends the episode.

Registered on import as ``AdaThreshLidar-v0``; ``gymnasium.make
("scenarios.env:AdaThreshLidar-v0")`` imports it. Every argument is
checked when the environment is made (an unknown weather, filter or
situation raises :class:`adathresh.types.InputError` from ``make``, not
from ``reset``). The environment is deterministic for a seed: :meth:`reset`
with the same seed gives the same episode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import gymnasium
import numpy as np
from gymnasium import spaces

from adathresh.types import InputError
from scenarios.pipeline import RIG_EGO_TYPE, EpisodeSpec, Frame, Pipeline
from scenarios.safety import Trace, TraceFrame, episode_safety
from scenarios.scoring import trace_frame
from sim.control import FRAME_PERIOD_S, Plan, ego_limits, plan
from sim.traffic import TrafficConfig

ENV_ID = "AdaThreshLidar-v0"

_DETECTION_COLUMNS = 8

#: Bound of every observation value (metres, m/s): far beyond any sensor's range.
OBS_LIMIT = 1e4

DEFAULT_DURATION_S = 20.0

MAX_EPISODE_STEPS = round(DEFAULT_DURATION_S / FRAME_PERIOD_S) - 1
"""Steps of an episode of the default duration (the registered ``max_episode_steps``)."""


class AdaThreshLidarEnv(gymnasium.Env):
    """The closed loop with the agent as the planner (see the module docstring).

    Parameters
    ----------
    situation : str
        Traffic situation (:data:`sim.traffic.SCENARIO_NAMES`).
    situation_params : dict, optional
    weather : str
    rig : str
    filter : str
        ``paper``, ``single:X`` or a parameter file (not ``oracle``).
    duration_s : float
        Episode length (truncation).
    speed_mps : float
        The ego's start and desired speed.
    observation : {"detections", "points"}
    max_detections, max_points : int
        Rows of the observation arrays.
    collision_penalty, hard_brake_penalty : float
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        situation: str = "highway-traffic",
        situation_params: dict | None = None,
        weather: str = "clear",
        rig: str = "car_1x32",
        filter: str = "paper",
        duration_s: float = DEFAULT_DURATION_S,
        speed_mps: float = 25.0,
        observation: str = "detections",
        max_detections: int = 32,
        max_points: int = 100_000,
        collision_penalty: float = 100.0,
        hard_brake_penalty: float = 1.0,
    ):
        if observation not in ("detections", "points"):
            raise InputError(f"observation: must be 'detections' or 'points', got {observation!r}")
        if filter == "oracle":
            raise InputError("filter: the oracle needs no agent; use paper, single:X or a file")
        self.episode = EpisodeSpec(
            scenario=situation,
            situation=situation,
            situation_params=tuple(sorted((situation_params or {}).items())),
            rig=rig,
            weather=weather,
            filter=filter,
            duration_s=duration_s,
            traffic=TrafficConfig(ego_speed_mps=speed_mps, duration_s=duration_s),
        )
        self.observation_kind = observation
        self.max_detections, self.max_points = int(max_detections), int(max_points)
        self.collision_penalty, self.hard_brake_penalty = collision_penalty, hard_brake_penalty
        self.limits = ego_limits(RIG_EGO_TYPE[rig])
        self.speed_mps = speed_mps
        self.action_space = spaces.Box(
            -self.limits.max_decel_mps2, self.limits.max_accel_mps2, (1,), np.float32
        )
        rows = self.max_detections if observation == "detections" else self.max_points
        columns = _DETECTION_COLUMNS if observation == "detections" else 4
        self.observation_space = spaces.Dict(
            {
                observation: spaces.Box(-OBS_LIMIT, OBS_LIMIT, (rows, columns), np.float32),
                "mask": spaces.Box(0, 1, (rows,), np.int8),
                "ego_speed_mps": spaces.Box(0.0, OBS_LIMIT, (1,), np.float32),
            }
        )
        self._pipeline: Pipeline | None = None

    # ---------------------------------------------------------------- API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else seed
        self._pipeline = Pipeline(dataclasses.replace(self.episode, seed=episode_seed))
        self._frames = self._pipeline.spec.frames
        self._index = 0
        self._trace: list[TraceFrame] = []
        self._state, self._memory = self._pipeline.start()
        self._frame, self._memory = self._pipeline.perceive(0, self._state, self._memory)
        self._truth_plan, self._memory = self._oracle(self._frame)
        return self._observation(self._frame), self._info(self._frame, 0.0)

    def step(self, action):
        if self._pipeline is None:
            raise RuntimeError("AdaThreshLidarEnv: call reset() first")
        command = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0],
                                self.action_space.low[0], self.action_space.high[0]))  # fmt: skip
        p, frame, oracle = self._pipeline, self._frame, self._truth_plan
        agent = Plan(command, False, -1, math.inf, math.inf)  # the agent's command, no cause
        accel, self._memory = p.act(agent, self._memory)
        self._trace.append(trace_frame(replace(frame, plan=agent, oracle=oracle, accel_mps2=accel)))
        self._state = p.traffic.step(accel)
        self._index += 1
        self._frame, self._memory = p.perceive(self._index, self._state, self._memory)
        self._truth_plan, self._memory = self._oracle(self._frame)
        moved = max(self._state.ego.speed_mps, 0.0) * FRAME_PERIOD_S
        reward = moved / (self.speed_mps * FRAME_PERIOD_S) if self.speed_mps > 0 else 0.0
        if accel <= -self.limits.hard_brake_decel_mps2:
            reward -= self.hard_brake_penalty
        terminated = self._frame.collision
        if terminated:
            reward -= self.collision_penalty
        truncated = not terminated and self._index >= self._frames - 1
        info = self._info(self._frame, accel)
        if terminated or truncated:
            info["safety"] = self._safety()
        return self._observation(self._frame), float(reward), terminated, truncated, info

    # ------------------------------------------------------------ helpers
    def _oracle(self, frame: Frame):
        p, memory = self._pipeline, self._memory
        oracle, planner = plan(
            frame.truth, frame.state.ego.speed_mps, p.planner, memory.oracle_planner
        )
        return oracle, dataclasses.replace(memory, oracle_planner=planner)

    def _observation(self, frame: Frame) -> dict:
        speed = np.array([max(frame.state.ego.speed_mps, 0.0)], np.float32)
        if self.observation_kind == "points":
            xyz, intensity = frame.cloud.xyz_m, frame.cloud.intensity
            order = np.argsort(np.hypot(xyz[:, 0], xyz[:, 1]), kind="stable")[: self.max_points]
            rows = np.column_stack([xyz[order], intensity[order]])
            return _padded("points", rows, self.max_points, speed)
        d = frame.detections
        if d is None or not frame.kept.any():
            return _padded("detections", np.zeros((0, _DETECTION_COLUMNS)), self.max_detections,
                           speed)  # fmt: skip
        b = d.boxes.subset(frame.kept)
        order = np.argsort(np.hypot(b.centers[:, 0], b.centers[:, 1]), kind="stable")
        rows = np.column_stack([b.centers, b.sizes, b.yaw, b.scores])[order]
        return _padded("detections", rows[: self.max_detections], self.max_detections, speed)

    def _info(self, frame: Frame, accel: float) -> dict:
        truth = self._truth_plan  # the oracle's plan on this frame's ground truth
        return {
            "collision": frame.collision,
            "time_s": frame.state.time_s,
            "gap_m": truth.gap_m,
            "ttc_s": truth.ttc_s,
            "accel_mps2": accel,
            "oracle_accel_mps2": truth.accel_mps2,
        }

    def _safety(self) -> dict:
        safety = episode_safety(Trace.from_frames(FRAME_PERIOD_S, self._trace), self.limits)
        out = dataclasses.asdict(safety)
        out["phantom_brake_sources"] = safety.phantom_brake_sources
        return {k: v for k, v in out.items() if not isinstance(v, float) or math.isfinite(v)}


def _padded(name: str, rows: np.ndarray, size: int, speed: np.ndarray) -> dict:
    out = np.zeros((size, rows.shape[1] if rows.ndim == 2 else 0), np.float32)
    mask = np.zeros(size, np.int8)
    out[: len(rows)] = rows
    mask[: len(rows)] = 1
    return {name: out, "mask": mask, "ego_speed_mps": speed}


gymnasium.register(ENV_ID, entry_point=AdaThreshLidarEnv, max_episode_steps=MAX_EPISODE_STEPS)

"""Safety metrics of closed-loop episodes, with exact intervals, and their records.

A :class:`Trace` holds one episode frame by frame: what the ego did (its
applied and commanded acceleration, speed, gap, TTC, collisions, distance)
beside what the *oracle* would have commanded at the same state (the same
planner run on every labelled vehicle's true box, a shadow that never drives),
and which detection set the ego's command, with the ground-truth sources of
its points. :func:`episode_safety` turns it into counts; :class:`EpisodeRecord`
is one line of ``records.jsonl``; :func:`aggregate` pools records per
scenario, weather, rig and filter with exact intervals.

Definitions (``comfort`` and ``hard`` are the ego type's
``comfort_decel_mps2`` and ``hard_brake_decel_mps2``, :mod:`sim.control`;
a frame *brakes beyond comfort* when its acceleration is below -comfort):

* **hard brake**: a maximal run of frames whose applied acceleration is at
  or below -hard lasting at least ``hard_brake_min_s`` (0.3 s: three 10 Hz
  frames); one event per run. A run cut off by the episode's end counts only
  if it already lasted that long.
* **brake event**: a maximal run of frames whose *applied* acceleration
  brakes beyond comfort (what passengers feel; a one-frame phantom command
  that the actuator never turns into a real brake is not one).
* **phantom brake**: a brake event while the oracle's command brakes beyond
  comfort in none of the frames from ``oracle_window_s`` before the event's
  first frame to ``oracle_window_s`` after its last. It is attributed to the
  ground-truth sources (``cause_sources``) of the detections that set the
  ego's command in the frames whose command braked beyond comfort, from
  ``attribution_lookback_s`` before the event (the command leads the applied
  brake by the dead time and the jerk ramp) to its end: VEGETATION, FOG,
  RAIN, SNOW, NOISE, or VEHICLE for a real vehicle the oracle does not follow
  (outside the path, or misplaced by the detector); ``unknown`` when none was
  recorded. A phantom brake with two sources counts once for each in
  ``phantom_brake_sources``.
* **missed or late brake**: an *oracle brake*, a maximal run of frames whose
  oracle command brakes beyond comfort, such that the ego's command brakes
  beyond comfort in none of the frames within ``reaction_window_s`` of the
  run's first frame (before or after it). Both commands come from the same
  planner at the same state, so the window only absorbs perception lag
  (track confirmation, a detection that comes a frame late).
* **collisions**: the onsets of the trace's ``collision`` flag (False to
  True, or True in the first frame). The closed loop sets it
  (:meth:`scenarios.pipeline.Pipeline.collides`) when our own box overlap,
  :func:`sim.control.touches_ego` on every true vehicle box, or highway-env's
  ``crashed`` flag says the ego touched another vehicle: whoever hit whom,
  being rear-ended or hit from the side included. highway-env pushes
  colliding bodies apart within its sub-steps, so its flag catches contacts
  the box test no longer sees; it is sticky, and counting onsets counts it
  once.
* **minimum TTC** over the frames; **minimum time headway**, gap / ego speed
  over the frames with an in-path obstacle and a speed above 0.1 m/s;
  **peak deceleration** (applied); **peak jerk**, the largest change of the
  applied acceleration between consecutive frames over ``dt_s``.

Intervals: an event count k over an exposure (1000 km, or hours) gets the
exact Poisson interval of Garwood (1936): [chi2(alpha/2; 2k) / 2,
chi2(1 - alpha/2; 2k + 2) / 2] divided by the exposure, so 0 events at 95 %
give the upper bound 3.689 per exposure, not a rate of zero. A proportion k
of n gets the exact binomial interval of Clopper and Pearson (1934), from
beta quantiles. Both come from :mod:`scipy.stats`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from adathresh.types import InputError, frozen_array
from scenarios.report import table
from sim.checks import Range, count, number, validate
from sim.control import EgoLimits

UNKNOWN_SOURCE = "unknown"
"""Attributed to a phantom brake whose triggering detection carried no source."""


# -------------------------------------------------------------------- trace
class TraceFrame(NamedTuple):
    """One frame of a :class:`Trace`, as the closed loop appends it."""

    time_s: float
    ego_speed_mps: float
    ego_accel_mps2: float
    command_mps2: float
    oracle_command_mps2: float
    emergency: bool
    oracle_emergency: bool
    gap_m: float
    ttc_s: float
    collision: bool
    distance_m: float
    cause_id: int = -1
    cause_sources: tuple[str, ...] = ()


_FLOATS = (
    "time_s",
    "ego_speed_mps",
    "ego_accel_mps2",
    "command_mps2",
    "oracle_command_mps2",
    "distance_m",
)
_FLAGS = ("emergency", "oracle_emergency", "collision")


@dataclass(frozen=True)
class Trace:
    """One episode, frame by frame (n frames, ``dt_s`` apart).

    Attributes
    ----------
    dt_s : float
        Frame period, s.
    time_s : ndarray, shape (n,)
        Frame times, increasing.
    ego_speed_mps : ndarray, shape (n,)
        Ego speed at the frame, >= 0.
    ego_accel_mps2 : ndarray, shape (n,)
        Acceleration applied during the frame (after the actuator).
    command_mps2, oracle_command_mps2 : ndarray, shape (n,)
        The ego planner's command, and the oracle's at the same state.
    emergency, oracle_emergency : ndarray of bool, shape (n,)
        Those commands are emergency brakes.
    gap_m, ttc_s : ndarray, shape (n,)
        Bumper gap and time to collision to the nearest real vehicle in the
        ego's path (the oracle's plan, on ground truth); inf = none.
    collision : ndarray of bool, shape (n,)
        The ego's box overlaps another vehicle's in this frame.
    distance_m : ndarray, shape (n,)
        Distance travelled during the frame, >= 0.
    cause_id : ndarray of int64, shape (n,)
        Id of the detection that set the ego's command, -1 for none.
    cause_sources : tuple of tuple of str, length n
        Ground-truth sources of that detection's points (``VEGETATION``, ...).
    """

    dt_s: float
    time_s: np.ndarray
    ego_speed_mps: np.ndarray
    ego_accel_mps2: np.ndarray
    command_mps2: np.ndarray
    oracle_command_mps2: np.ndarray
    emergency: np.ndarray
    oracle_emergency: np.ndarray
    gap_m: np.ndarray
    ttc_s: np.ndarray
    collision: np.ndarray
    distance_m: np.ndarray
    cause_id: np.ndarray
    cause_sources: tuple[tuple[str, ...], ...]

    def __post_init__(self):
        validate(self, {"dt_s": Range(0.0, 10.0, open_low=True)})
        n = len(np.atleast_1d(self.time_s))
        for name in _FLOATS:
            object.__setattr__(
                self, name, frozen_array(getattr(self, name), f"Trace.{name}", np.float64, (n,))
            )
        for name in ("gap_m", "ttc_s"):
            arr = frozen_array(getattr(self, name), f"Trace.{name}", np.float64, (n,), False)
            if np.isnan(arr).any() or (arr < 0).any():
                raise InputError(f"Trace.{name}: must be >= 0 or inf, got NaN or a negative")
            object.__setattr__(self, name, arr)
        for name in _FLAGS:
            object.__setattr__(
                self, name, frozen_array(getattr(self, name), f"Trace.{name}", np.bool_, (n,))
            )
        ids = frozen_array(self.cause_id, "Trace.cause_id", np.int64, (n,))
        object.__setattr__(self, "cause_id", ids)
        sources = tuple(tuple(str(s) for s in frame) for frame in self.cause_sources)
        if len(sources) != n:
            raise InputError(f"Trace.cause_sources: expected {n} frames, got {len(sources)}")
        object.__setattr__(self, "cause_sources", sources)
        if (np.diff(self.time_s) <= 0).any():
            raise InputError("Trace.time_s: must increase from frame to frame")
        if (self.ego_speed_mps < 0).any() or (self.distance_m < 0).any():
            raise InputError("Trace.ego_speed_mps, distance_m: must be >= 0")

    def __len__(self) -> int:
        return len(self.time_s)

    @classmethod
    def from_frames(cls, dt_s: float, frames: Sequence[TraceFrame]) -> Trace:
        """A trace from the frames the closed loop appended, in order."""
        columns = {name: [getattr(f, name) for f in frames] for name in TraceFrame._fields}
        return cls(dt_s, **columns)


# ------------------------------------------------------------------ metrics
@dataclass(frozen=True)
class SafetyConfig:
    """Windows of the event definitions (see the module docstring), validated.

    Attributes
    ----------
    hard_brake_min_s : float
        Shortest run that is a hard brake, s.
    oracle_window_s : float
        How far around a brake event an oracle brake makes it justified, s.
    reaction_window_s : float
        How far from an oracle brake's start the ego's brake may come, s.
    attribution_lookback_s : float
        How far before a brake event its triggering commands are looked for, s.
    confidence : float
        Coverage of the intervals.
    """

    hard_brake_min_s: float = 0.3
    oracle_window_s: float = 1.0
    reaction_window_s: float = 0.5
    attribution_lookback_s: float = 1.0
    confidence: float = 0.95

    def __post_init__(self):
        window = Range(0.0, 60.0)
        validate(
            self,
            {
                "hard_brake_min_s": window,
                "oracle_window_s": window,
                "reaction_window_s": window,
                "attribution_lookback_s": window,
                "confidence": Range(0.0, 1.0, open_low=True, open_high=True),
            },
        )


@dataclass(frozen=True)
class PhantomBrake:
    """One phantom brake.

    Attributes
    ----------
    time_s, duration_s : float
        Start (first frame's time) and length of the brake event.
    peak_decel_mps2 : float
    sources : tuple of str
        Ground-truth sources of the triggering detections, sorted.
    cause_ids : tuple of int
        Ids of the triggering detections, sorted.
    """

    time_s: float
    duration_s: float
    peak_decel_mps2: float
    sources: tuple[str, ...]
    cause_ids: tuple[int, ...]


@dataclass(frozen=True)
class EpisodeSafety:
    """The safety metrics of one trace (definitions in the module docstring).

    ``min_ttc_s`` and ``min_headway_s`` are None when no frame defines them.
    """

    frames: int
    duration_s: float
    distance_m: float
    hard_brakes: int
    brake_events: int
    phantom_brakes: tuple[PhantomBrake, ...]
    missed_brake_times_s: tuple[float, ...]
    oracle_brakes: int
    emergency_brakes: int
    collisions: int
    min_ttc_s: float | None
    min_headway_s: float | None
    peak_decel_mps2: float
    peak_jerk_mps3: float

    @property
    def phantom_brake_sources(self) -> dict[str, int]:
        """How many phantom brakes each source took part in."""
        counts: dict[str, int] = {}
        for brake in self.phantom_brakes:
            for source in brake.sources:
                counts[source] = counts.get(source, 0) + 1
        return dict(sorted(counts.items()))


def runs(mask: np.ndarray) -> np.ndarray:
    """Maximal runs of True: an (r, 2) array of [start, stop) frame indices."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, np.int8), [0]]))
    return np.column_stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)])


def _frames(seconds: float, dt_s: float) -> int:
    """A window in whole frames (rounded to the nearest; a hair's rounding error is no frame)."""
    return round(seconds / dt_s + 1e-9)


def _any_in(mask: np.ndarray, start: int, stop: int) -> bool:
    """Whether ``mask`` has a True in [start, stop), clipped to the trace."""
    return bool(mask[max(start, 0) : max(stop, 0)].any())


def episode_safety(
    trace: Trace, limits: EgoLimits, config: SafetyConfig | None = None
) -> EpisodeSafety:
    """Count the events of one episode.

    Parameters
    ----------
    trace : Trace
    limits : EgoLimits
        The ego type's limits: its comfort and hard-brake levels.
    config : SafetyConfig, optional

    Returns
    -------
    EpisodeSafety
    """
    config = config or SafetyConfig()
    dt, n = trace.dt_s, len(trace)
    comfort = -limits.comfort_decel_mps2
    accel = trace.ego_accel_mps2
    ego_brakes = trace.command_mps2 < comfort
    oracle_brakes = trace.oracle_command_mps2 < comfort

    hard = runs(accel <= -limits.hard_brake_decel_mps2)
    hard_count = int(((hard[:, 1] - hard[:, 0]) >= _frames(config.hard_brake_min_s, dt)).sum())

    window = _frames(config.oracle_window_s, dt)
    lookback = _frames(config.attribution_lookback_s, dt)
    events = runs(accel < comfort)
    phantoms = []
    for start, stop in events:
        if _any_in(oracle_brakes, start - window, stop + window):
            continue
        span = np.arange(max(start - lookback, 0), stop)
        triggering = span[ego_brakes[span]]
        sources = sorted({s for f in triggering for s in trace.cause_sources[f]})
        ids = sorted({int(trace.cause_id[f]) for f in triggering} - {-1})
        phantoms.append(
            PhantomBrake(
                float(trace.time_s[start]),
                (stop - start) * dt,
                float(-accel[start:stop].min()),
                tuple(sources or [UNKNOWN_SOURCE]),
                tuple(ids),
            )
        )

    reaction = _frames(config.reaction_window_s, dt)
    oracle_events = runs(oracle_brakes)
    missed = tuple(
        float(trace.time_s[start])
        for start, _ in oracle_events
        if not _any_in(ego_brakes, start - reaction, start + reaction + 1)
    )

    with np.errstate(divide="ignore", invalid="ignore"):
        headway = np.where(
            np.isfinite(trace.gap_m) & (trace.ego_speed_mps > 0.1),
            trace.gap_m / trace.ego_speed_mps,
            np.inf,
        )
    min_ttc = float(trace.ttc_s.min()) if n else math.inf
    min_headway = float(headway.min()) if n else math.inf
    return EpisodeSafety(
        frames=n,
        duration_s=n * dt,
        distance_m=float(trace.distance_m.sum()),
        hard_brakes=hard_count,
        brake_events=len(events),
        phantom_brakes=tuple(phantoms),
        missed_brake_times_s=missed,
        oracle_brakes=len(oracle_events),
        emergency_brakes=len(runs(trace.emergency)),
        collisions=len(runs(trace.collision)),
        min_ttc_s=min_ttc if math.isfinite(min_ttc) else None,
        min_headway_s=min_headway if math.isfinite(min_headway) else None,
        peak_decel_mps2=float(max(0.0, -accel.min())) if n else 0.0,
        peak_jerk_mps3=float(np.abs(np.diff(accel)).max() / dt) if n > 1 else 0.0,
    )


# ---------------------------------------------------------------- intervals
def garwood(k: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Garwood) interval for the mean of a Poisson count ``k``.

    Parameters
    ----------
    k : int
        Observed events, >= 0.
    confidence : float
        Two-sided coverage.

    Returns
    -------
    low, high : float
        ``chi2.ppf(alpha/2, 2k) / 2`` (0 for k = 0) and ``chi2.ppf(1 - alpha/2, 2k + 2) / 2``.
    """
    from scipy import stats  # here, not at import: episode workers never need it (0.4 s)

    k = count("count", k)
    alpha = 1.0 - confidence
    low = stats.chi2.ppf(alpha / 2, 2 * k) / 2 if k else 0.0
    return float(low), float(stats.chi2.ppf(1 - alpha / 2, 2 * k + 2) / 2)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval for a proportion ``k`` of ``n`` (n >= 1)."""
    from scipy import stats  # here, not at import: episode workers never need it (0.4 s)

    n = count("n", n, 1)
    k = count("k", k, 0, n)
    alpha = 1.0 - confidence
    low = stats.beta.ppf(alpha / 2, k, n - k + 1) if k else 0.0
    high = stats.beta.ppf(1 - alpha / 2, k + 1, n - k) if k < n else 1.0
    return float(low), float(high)


def _figure(value: float) -> str:
    """Three significant figures, without an exponent above 100 (1844, 184, 18.4, 0.184)."""
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


@dataclass(frozen=True)
class Rate:
    """Events per unit of exposure, with the Garwood interval.

    ``rate``, ``low`` and ``high`` are None when the exposure is 0.
    """

    count: int
    exposure: float
    unit: str
    rate: float | None
    low: float | None
    high: float | None

    @classmethod
    def of(cls, k: int, exposure: float, unit: str, confidence: float = 0.95) -> Rate:
        """``k`` events over ``exposure`` units (1000 km, hours)."""
        if exposure <= 0:
            return cls(k, 0.0, unit, None, None, None)
        low, high = garwood(k, confidence)
        return cls(k, exposure, unit, k / exposure, low / exposure, high / exposure)

    def text(self) -> str:
        """``rate [low, high]``, or ``<= high`` when nothing was seen."""
        if self.rate is None:
            return "-"
        if self.count == 0:
            return f"<= {_figure(self.high)}"
        return f"{_figure(self.rate)} [{_figure(self.low)}, {_figure(self.high)}]"


@dataclass(frozen=True)
class Proportion:
    """``k`` of ``n``, with the Clopper-Pearson interval (None when n is 0)."""

    k: int
    n: int
    p: float | None
    low: float | None
    high: float | None

    @classmethod
    def of(cls, k: int, n: int, confidence: float = 0.95) -> Proportion:
        if n == 0:
            return cls(k, 0, None, None, None)
        low, high = clopper_pearson(k, n, confidence)
        return cls(k, n, k / n, low, high)

    def text(self) -> str:
        """``k/n [low, high]``."""
        if self.p is None:
            return "-"
        return f"{self.k}/{self.n} [{self.low:.2f}, {self.high:.2f}]"


# ------------------------------------------------------------------ records
def _pairs(name: str, value, kind) -> tuple[tuple[str, float], ...]:
    """A {name: number} mapping (or its pairs) as sorted pairs: picklable and frozen."""
    try:
        items = dict(value).items()
    except (TypeError, ValueError):
        raise InputError(
            f"EpisodeRecord.{name}: expected an object of numbers, got {value!r}"
        ) from None
    out = []
    for key, v in sorted(items):
        where = f"EpisodeRecord.{name}[{key!r}]"
        out.append((str(key), count(where, v) if kind is int else number(where, v, 0.0)))
    return tuple(out)


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode's line in ``records.jsonl``.

    Identity: ``scenario``, ``weather``, ``rig``, ``filter``, ``seed``,
    ``code_version``. Metrics (None when the episode failed, then ``error``
    holds the message): ``distance_km``, ``duration_s``, ``frames``,
    ``hard_brakes``, ``phantom_brakes``, ``phantom_brake_sources`` (source ->
    count), ``missed_brakes``, ``oracle_brakes``, ``emergency_brakes``,
    ``collisions``, ``min_ttc_s`` and ``min_headway_s`` (None where no frame
    defines them), ``peak_decel_mps2``, ``peak_jerk_mps3``, and the detection
    scores against ground truth ``fp_per_frame``, ``recall``, ``precision`` with
    the counts they come from (``detectable`` vehicles, ``found`` ones, ``kept``
    detections, ``false_positives``).
    Wall-clock figures: ``wall_s`` (the episode) and ``wall_stage_ms`` (mean
    milliseconds per frame by stage); no other key contains "wall".
    """

    scenario: str
    weather: str
    rig: str
    filter: str
    seed: int
    code_version: str
    distance_km: float | None = None
    duration_s: float | None = None
    frames: int | None = None
    hard_brakes: int | None = None
    phantom_brakes: int | None = None
    phantom_brake_sources: tuple[tuple[str, int], ...] = ()
    missed_brakes: int | None = None
    oracle_brakes: int | None = None
    emergency_brakes: int | None = None
    collisions: int | None = None
    min_ttc_s: float | None = None
    min_headway_s: float | None = None
    peak_decel_mps2: float | None = None
    peak_jerk_mps3: float | None = None
    fp_per_frame: float | None = None
    recall: float | None = None
    precision: float | None = None
    detectable: int | None = None
    found: int | None = None
    kept: int | None = None
    false_positives: int | None = None
    error: str | None = None
    wall_s: float = 0.0
    wall_stage_ms: tuple[tuple[str, float], ...] = field(default=())

    def __post_init__(self):
        for name in ("scenario", "weather", "rig", "filter", "code_version"):
            value = getattr(self, name)
            if not isinstance(value, str):
                raise InputError(f"EpisodeRecord.{name}: must be a string, got {value!r}")
        if self.error is not None and not isinstance(self.error, str):
            raise InputError(f"EpisodeRecord.error: must be a string or null, got {self.error!r}")
        validate(self, {"seed": Range(0, 2**63, integer=True), "wall_s": Range(0.0)})
        optional = {name: Range(0, 2**63, integer=True) for name in _COUNTS}
        optional |= {name: Range(0.0) for name in _AMOUNTS}
        optional |= {name: Range(0.0, 1.0) for name in ("recall", "precision")}
        validate(self, {k: r for k, r in optional.items() if getattr(self, k) is not None})
        for name, kind in (("phantom_brake_sources", int), ("wall_stage_ms", float)):
            object.__setattr__(self, name, _pairs(name, getattr(self, name), kind))

    @classmethod
    def from_safety(
        cls,
        safety: EpisodeSafety,
        *,
        scenario: str,
        weather: str,
        rig: str,
        filter: str,
        seed: int,
        code_version: str,
        fp_per_frame: float | None = None,
        recall: float | None = None,
        precision: float | None = None,
        detectable: int | None = None,
        found: int | None = None,
        kept: int | None = None,
        false_positives: int | None = None,
        wall_s: float = 0.0,
        wall_stage_ms: Mapping[str, float] | None = None,
    ) -> EpisodeRecord:
        """The record of an episode that ran."""
        return cls(
            scenario,
            weather,
            rig,
            filter,
            seed,
            code_version,
            distance_km=safety.distance_m / 1000.0,
            duration_s=safety.duration_s,
            frames=safety.frames,
            hard_brakes=safety.hard_brakes,
            phantom_brakes=len(safety.phantom_brakes),
            phantom_brake_sources=safety.phantom_brake_sources,
            missed_brakes=len(safety.missed_brake_times_s),
            oracle_brakes=safety.oracle_brakes,
            emergency_brakes=safety.emergency_brakes,
            collisions=safety.collisions,
            min_ttc_s=safety.min_ttc_s,
            min_headway_s=safety.min_headway_s,
            peak_decel_mps2=safety.peak_decel_mps2,
            peak_jerk_mps3=safety.peak_jerk_mps3,
            fp_per_frame=fp_per_frame,
            recall=recall,
            precision=precision,
            detectable=detectable,
            found=found,
            kept=kept,
            false_positives=false_positives,
            wall_s=wall_s,
            wall_stage_ms=dict(wall_stage_ms or {}),
        )

    @property
    def ran(self) -> bool:
        return self.error is None

    def to_dict(self) -> dict:
        """The record as JSON-ready values (mappings as objects)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["phantom_brake_sources"] = dict(self.phantom_brake_sources)
        out["wall_stage_ms"] = dict(self.wall_stage_ms)
        return out

    def to_json(self) -> str:
        """One line of JSON (no NaN or infinity: undefined values are null)."""
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, line: str) -> EpisodeRecord:
        """Parse one line of ``records.jsonl``; unknown or missing keys are errors."""
        try:
            data = json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(f"records: not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise InputError(f"records: expected a JSON object, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        missing = [name for name in names if name not in data]
        if unknown or missing:
            problem = f"unknown keys {unknown}" if unknown else f"missing keys {missing}"
            raise InputError(f"records: {problem}; a record has {', '.join(names)}")
        return cls(**data)


_COUNTS = (
    "frames",
    "hard_brakes",
    "phantom_brakes",
    "missed_brakes",
    "oracle_brakes",
    "emergency_brakes",
    "collisions",
    "detectable",
    "found",
    "kept",
    "false_positives",
)
_AMOUNTS = (
    "distance_km",
    "duration_s",
    "min_ttc_s",
    "min_headway_s",
    "peak_decel_mps2",
    "peak_jerk_mps3",
    "fp_per_frame",
)


# -------------------------------------------------------------- aggregation
@dataclass(frozen=True)
class EventRates:
    """An event count per 1000 km and per hour, with Garwood intervals."""

    count: int
    per_1000_km: Rate
    per_hour: Rate

    @classmethod
    def of(cls, k: int, distance_km: float, hours: float, confidence: float) -> EventRates:
        return cls(
            k,
            Rate.of(k, distance_km / 1000.0, "1000 km", confidence),
            Rate.of(k, hours, "h", confidence),
        )


@dataclass(frozen=True)
class GroupSummary:
    """The episodes of one (scenario, weather, rig, filter) pooled.

    Attributes
    ----------
    scenario, weather, rig, filter : str
    episodes, errors : int
        Records in the group, and those that failed (excluded below).
    frames : int
    distance_km, duration_h : float
    hard_brakes, phantom_brakes, missed_brakes, collisions : EventRates
    phantom_brake_sources : tuple of (str, int)
    missed_fraction : Proportion
        Missed or late brakes of all oracle brakes.
    collision_episodes : Proportion
        Episodes with at least one collision.
    min_ttc_s : float or None
        Smallest over the episodes.
    fp_per_frame, recall, precision : float or None
        Frame-weighted means over the episodes that report them.
    """

    scenario: str
    weather: str
    rig: str
    filter: str
    episodes: int
    errors: int
    frames: int
    distance_km: float
    duration_h: float
    hard_brakes: EventRates
    phantom_brakes: EventRates
    missed_brakes: EventRates
    collisions: EventRates
    phantom_brake_sources: tuple[tuple[str, int], ...]
    missed_fraction: Proportion
    collision_episodes: Proportion
    min_ttc_s: float | None
    fp_per_frame: float | None
    recall: float | None
    precision: float | None

    def to_dict(self) -> dict:
        """JSON-ready nested values for ``summary.json``."""

        def plain(value):
            if isinstance(value, EventRates | Rate | Proportion):
                return {f.name: plain(getattr(value, f.name)) for f in fields(value)}
            return value

        out = {f.name: plain(getattr(self, f.name)) for f in fields(self)}
        out["phantom_brake_sources"] = dict(self.phantom_brake_sources)
        return out


def _weighted_mean(records: Sequence[EpisodeRecord], name: str) -> float | None:
    pairs = [(getattr(r, name), r.frames) for r in records if getattr(r, name) is not None]
    weight = sum(frames for _, frames in pairs)
    return sum(v * frames for v, frames in pairs) / weight if weight else None


def summarise(records: Sequence[EpisodeRecord], confidence: float = 0.95) -> GroupSummary:
    """Pool the records of one group (they must share scenario, weather, rig, filter)."""
    if not records:
        raise InputError("records: a group needs at least one record")
    keys = {(r.scenario, r.weather, r.rig, r.filter) for r in records}
    if len(keys) != 1:
        raise InputError(f"records: one group has several keys {sorted(keys)}")
    ran = [r for r in records if r.ran]
    distance = sum(r.distance_km for r in ran)
    hours = sum(r.duration_s for r in ran) / 3600.0

    def rates(name):
        return EventRates.of(sum(getattr(r, name) for r in ran), distance, hours, confidence)

    sources: dict[str, int] = {}
    for r in ran:
        for source, k in r.phantom_brake_sources:
            sources[source] = sources.get(source, 0) + k
    ttcs = [r.min_ttc_s for r in ran if r.min_ttc_s is not None]
    return GroupSummary(
        *next(iter(keys)),
        episodes=len(records),
        errors=len(records) - len(ran),
        frames=sum(r.frames for r in ran),
        distance_km=distance,
        duration_h=hours,
        hard_brakes=rates("hard_brakes"),
        phantom_brakes=rates("phantom_brakes"),
        missed_brakes=rates("missed_brakes"),
        collisions=rates("collisions"),
        phantom_brake_sources=tuple(sorted(sources.items())),
        missed_fraction=Proportion.of(
            sum(r.missed_brakes for r in ran), sum(r.oracle_brakes for r in ran), confidence
        ),
        collision_episodes=Proportion.of(sum(r.collisions > 0 for r in ran), len(ran), confidence),
        min_ttc_s=min(ttcs) if ttcs else None,
        fp_per_frame=_weighted_mean(ran, "fp_per_frame"),
        recall=_weighted_mean(ran, "recall"),
        precision=_weighted_mean(ran, "precision"),
    )


def aggregate(records: Iterable[EpisodeRecord], confidence: float = 0.95) -> list[GroupSummary]:
    """One :class:`GroupSummary` per (scenario, weather, rig, filter), sorted by that key.

    The rig is part of the key so that runs on two rigs never pool; with one
    rig per run (``adathresh run --rig``) the groups are those of scenario,
    weather and filter.
    """
    groups: dict[tuple[str, str, str, str], list[EpisodeRecord]] = {}
    for r in records:
        groups.setdefault((r.scenario, r.weather, r.rig, r.filter), []).append(r)
    return [summarise(groups[key], confidence) for key in sorted(groups)]


def format_summary(groups: Sequence[GroupSummary]) -> str:
    """The plain-text table of phantom, hard and missed brakes and collisions.

    Rates carry their 95 % (or configured) interval; a count of zero shows as
    an upper bound (``<= 184``), never as a rate of zero.
    """
    header = [
        "scenario",
        "weather",
        "rig",
        "filter",
        "km",
        "phantom /1000 km",
        "phantom /h",
        "hard /1000 km",
        "missed / oracle brakes",
        "collisions / episodes",
        "min TTC [s]",
    ]
    rows = [
        [
            g.scenario,
            g.weather,
            g.rig,
            g.filter,
            f"{g.distance_km:.2f}",
            g.phantom_brakes.per_1000_km.text(),
            g.phantom_brakes.per_hour.text(),
            g.hard_brakes.per_1000_km.text(),
            g.missed_fraction.text(),
            g.collision_episodes.text(),
            "-" if g.min_ttc_s is None else f"{g.min_ttc_s:.2f}",
        ]
        for g in groups
    ]
    lines = [table(header, rows, "llllrrrrrrr")]
    errors = sum(g.errors for g in groups)
    if errors:
        lines.append(f"{errors} episode(s) failed and are left out (see their records' error)")
    return "\n".join(lines)

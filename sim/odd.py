"""The speed of the operational design domain: no driver goes faster than it can stop
within what it sees.

Two rules, both the assured clear distance ahead (stop within the distance
you can see clear):

- **Human drivers** (the traffic, and the ego, which keeps the same law)
  need the stopping sight distance within the meteorological visibility:
  ``v t + v^2 / (2 a) <= V`` with AASHTO's design values, a perception and
  reaction time of 2.5 s and a deceleration of 3.4 m/s^2 ("A Policy on
  Geometric Design of Highways and Streets", the Green Book, 7th ed. 2018,
  section 3.3). In 50 m fog that is 11.8 m/s (42 km/h); Germany's StVO
  section 3(1) says 50 km/h below 50 m of visibility.
- **The ego's sensors** must see what it stops for: within the range at
  which half the rays on a face-on car of the median paint return under the
  air's extinction (:meth:`sim.lidar_data.SensorCalibration.range_at_margin`
  at margin 1), less the sensor's setback from the front bumper and the
  standstill gap, the ego stops at its maximum deceleration after its
  actuator's dead time, the frames its stack takes to confirm a track and
  engage the brake, and its brake's build-up. In clear air neither rig is
  held below 25 m/s; in 50 m fog the car's HDL-32E sees such a car to 18 m
  ahead of its bumper.

Not yet counted: the sensor's vertical resolution. The detector scores a car
above 0.5 only on two rings of points (:data:`DETECTION_RINGS`), which the car
rig's HDL-32E keeps on a car's rear face only to 35 m ahead of its bumper
(:func:`ring_range_m`); counting it would hold that rig to 17 m/s in clear air.

Both are pure functions of the weather's extinction, the rig and its stack,
so the production stack and its oracle row drive the same speeds on the
same episode: a filter is judged inside the domain its stack may drive in.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from adathresh.types import InputError
from sim.control import LEAD_REAR_HEIGHT_M
from sim.detector import GroundConfig
from sim.scene import PAINT_COLOURS

#: AASHTO's perception and reaction time for the stopping sight distance (Green Book 2018), s.
HUMAN_REACTION_S = 2.5
#: AASHTO's deceleration for the stopping sight distance (Green Book 2018), m/s^2.
HUMAN_DECEL_MPS2 = 3.4
#: Rings of points a car's rear face needs before the detector scores it above 0.5. Traced
#: (stopped-car-car, seed 12, a white car in clear air, HDL-32E): on one ring, 8-12 points
#: at a 35-53 m gap, it scored 0.12-0.37; on two, 27-31 points at 31-33 m, 0.58-0.63.
DETECTION_RINGS = 2


def median_paint_reflectivity() -> float:
    """The median of the traffic's paint reflectivity at 905 nm (:data:`sim.scene.PAINT_COLOURS`),
    weighted by the colours' shares: 0.35, the coloured cars."""
    shares = np.array([c[1] for c in PAINT_COLOURS])
    values = np.array([c[2] for c in PAINT_COLOURS])
    order = np.argsort(values)
    cumulative = np.cumsum(shares[order]) / shares.sum()
    return float(values[order][np.searchsorted(cumulative, 0.5)])


def stopping_distance_m(speed_mps, reaction_s: float, decel_mps2: float):
    """Distance to stop from ``speed_mps``: ``v t + v^2 / (2 a)``, metres."""
    speed = np.asarray(speed_mps, dtype=float)
    return speed * reaction_s + speed**2 / (2.0 * decel_mps2)


def assured_speed_mps(distance_m, reaction_s: float, decel_mps2: float):
    """The speed whose stopping distance is ``distance_m``, the inverse of
    :func:`stopping_distance_m`: ``a (sqrt(t^2 + 2 d / a) - t)``, m/s (0 for d <= 0,
    infinite for infinite d).

    Parameters
    ----------
    distance_m : float or ndarray
        The clear distance ahead, metres.
    reaction_s : float
        Time before the brake acts, s (>= 0).
    decel_mps2 : float
        Deceleration once it does, m/s^2 (> 0).
    """
    if not reaction_s >= 0 or not decel_mps2 > 0:
        raise InputError(
            f"assured_speed_mps: reaction_s must be >= 0 and decel_mps2 > 0, "
            f"got {reaction_s!r} and {decel_mps2!r}"
        )
    distance = np.maximum(np.asarray(distance_m, dtype=float), 0.0)
    with np.errstate(invalid="ignore"):
        speed = decel_mps2 * (np.sqrt(reaction_s**2 + 2.0 * distance / decel_mps2) - reaction_s)
    return np.where(np.isinf(distance), np.inf, speed)


def human_speed_mps(visibility_m: float) -> float:
    """The fastest a human driver may go in air of this meteorological visibility (m): the
    stopping sight distance within it (AASHTO's 2.5 s and 3.4 m/s^2), m/s; infinite in
    clear air."""
    return float(assured_speed_mps(visibility_m, HUMAN_REACTION_S, HUMAN_DECEL_MPS2))


def sensing_range_m(rig, extinction_per_m: float, signal: float | None = None) -> float:
    """How far ahead of the front bumper the rig sees a face-on car of the median paint, m.

    Per sensor the range where the mean margin of that signal falls to 1 (half its
    rays return), within the sensor's maximum range, less the sensor's setback
    behind the bumper; the best sensor's.

    Parameters
    ----------
    rig : sim.lidar.Rig
    extinction_per_m : float
        The air's extinction at the sensors' wavelength (fog, rain, snow), 1/m.
    signal : float, optional
        The target's reflectivity x backscatter (default :func:`median_paint_reflectivity`).
    """
    signal = median_paint_reflectivity() if signal is None else signal
    reach = [
        min(float(s.calibration.range_at_margin(signal, extinction_per_m)), s.max_range_m)
        - (rig.front_bumper_x_m - pose[0, 3])
        for s, pose in zip(rig.sensors, rig.poses, strict=True)
    ]
    return max(0.0, max(reach))


def rings_on_face(rig, gap_m, low_m: float, high_m: float) -> np.ndarray:
    """How many beams of the rig's front sensors cross a face from ``low_m`` to ``high_m``
    above a flat road, ``gap_m`` ahead of the front bumper (the sensors are level, so a
    beam's elevation is the same at every azimuth).

    Parameters
    ----------
    rig : sim.lidar.Rig
    gap_m : float or ndarray, shape (n,)
        Distance of the face ahead of the front bumper, m.
    low_m, high_m : float
        The face's lower and upper edges above the road, m.

    Returns
    -------
    ndarray of int, shape of ``gap_m``
    """
    gap = np.asarray(gap_m, dtype=float)
    count = np.zeros(gap.shape, np.int64)
    for sensor, pose in rig.front_sensors():
        reach = gap + (rig.front_bumper_x_m - pose[0, 3])
        low = np.degrees(np.arctan2(low_m - pose[2, 3], reach))[..., None]
        high = np.degrees(np.arctan2(high_m - pose[2, 3], reach))[..., None]
        elevation = sensor.elevation_deg
        count += ((elevation >= low) & (elevation <= high)).sum(axis=-1)
    return count


def ring_range_m(rig, rings: int = DETECTION_RINGS, step_m: float = 0.1) -> float:
    """How far ahead of the front bumper a car's rear face keeps at least ``rings`` beams
    of the rig's front sensors on it (:func:`rings_on_face`), m: from where it first does
    (beyond the blind zone at the bumper) to the first gap where it does not.

    The face runs from the detector's ground cut (:class:`sim.detector.GroundConfig`:
    lower points are ground) to a car's body height (1.5 m). A vertical resolution
    limit, independent of the air: on the HDL-32E's 1.33 deg beams the second ring
    leaves a car's rear face 35 m ahead of the bumper, while half of its rays would
    return from a car of the median paint to 68 m (:func:`sensing_range_m`).
    """
    if int(rings) != rings or rings < 1:
        raise InputError(f"ring_range_m: rings must be a positive integer, got {rings!r}")
    far = max(s.max_range_m for s, _ in rig.front_sensors())
    gaps = np.arange(0.0, far, step_m)
    enough = rings_on_face(rig, gaps, GroundConfig().height_m, LEAD_REAR_HEIGHT_M) >= rings
    if not enough.any():
        return 0.0
    first = int(np.argmax(enough))
    lost = np.flatnonzero(~enough[first:])
    return float(gaps[first + lost[0]] if len(lost) else far)


def brake_buildup_s(limits) -> float:
    """The dead time a brake's build-up is worth: ``a / (2 j)`` for a ramp to the maximum
    deceleration a at the brake system's jerk j, s.

    A ramp lasting ``T = a / j`` then the full brake stops
    ``a T^2 / 24 = a^3 / (24 j^2)`` short of a step to the full brake after
    ``T / 2`` (0.05 m for the car, 0.04 m for the bus): counting the ramp as that
    dead time is exact up to that margin, on the safe side.
    """
    return limits.max_decel_mps2 / (2.0 * limits.brake_jerk_mps3)


def ego_speed_mps(
    rig, limits, reaction_s: float, standstill_gap_m: float, extinction_per_m: float
) -> float:
    """The fastest the ego's sensors let it go in this air: it stops, at its maximum
    deceleration after ``reaction_s`` and its brake's build-up (:func:`brake_buildup_s`),
    ``standstill_gap_m`` short of the edge of what its sensors see
    (:func:`sensing_range_m`), m/s. The ego also keeps the human drivers' limit
    (:func:`human_speed_mps`); :func:`scenarios.pipeline.domain_speeds` takes the lesser.

    Parameters
    ----------
    rig : sim.lidar.Rig
    limits : sim.control.EgoLimits
    reaction_s : float
        Dead time plus the frames the stack takes to confirm a track and brake, s.
    standstill_gap_m : float
        The planner's standstill gap, m.
    extinction_per_m : float
        The air's extinction, 1/m.
    """
    clear = sensing_range_m(rig, extinction_per_m) - standstill_gap_m
    delay = reaction_s + brake_buildup_s(limits)
    return float(assured_speed_mps(clear, delay, limits.max_decel_mps2))


def traffic_within(config, human_mps: float, ego_mps: float):
    """A traffic configuration that drives within the domain's speeds.

    The other vehicles' speeds (and so their drivers' target speeds) are
    scaled down together until the fastest is ``human_mps``, the lane speed
    limit is at most ``human_mps``, and the ego starts at no more than
    ``ego_mps``; unchanged where the limits do not bind.

    Parameters
    ----------
    config : sim.traffic.TrafficConfig
    human_mps, ego_mps : float
        :func:`human_speed_mps` and :func:`ego_speed_mps`, m/s (may be infinite).
    """
    low, high = config.other_speed_range_mps
    limit = min(config.speed_limit_mps, human_mps)
    scale = min(1.0, human_mps / high) if high > 0 else 1.0
    return replace(
        config,
        speed_limit_mps=limit,
        other_speed_range_mps=(min(low * scale, limit), min(high * scale, limit)),
        ego_speed_mps=min(config.ego_speed_mps, ego_mps),
    )

"""What the weather models know about the sensor and the world.

weather/ sees only range images (DESIGN.md section 2), so everything else a
model needs arrives in the range image or here as plain numbers and arrays.

The range image carries the sensor's :class:`sim.lidar_data.SensorCalibration`
(detection threshold, fluctuation, intensity response, range limits, beam
divergence), each return's realised detection margin and each ray's hard
range (where its open part ends). Every model uses them alike: a weather
return is placed only on the open part of its ray, is detected when its
realised power reaches the sensor's threshold and gets its intensity from
the sensor's response to its power, so clutter and hard targets share one
intensity scale; a hard return survives an attenuation L when its realised
margin times L is still >= 1.

The context adds the sensor's pose in the world (vegetation stays fixed in
the world), the placed vegetation volumes and the vehicles that throw up
spray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.lidar_data import InputError, frozen_array
from weather.porous import Volumes

#: Per-ray probabilities below this are neglected (fewer than 0.1 rays per
#: 70,000-ray sweep), so that rays far from any decision skip the arithmetic.
NEGLIGIBLE_PROBABILITY = 1e-6


@dataclass(frozen=True)
class Vehicles:
    """Moving vehicles in the world frame, for road spray.

    Attributes
    ----------
    center_m : ndarray, shape (n, 3)
        Box centres (world frame, metres).
    size_m : ndarray, shape (n, 3)
        Length, width, height in metres.
    yaw_rad : ndarray, shape (n,)
        Heading about +z from +x.
    speed_mps : ndarray, shape (n,)
        Ground speed (>= 0).
    """

    center_m: np.ndarray
    size_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray

    def __post_init__(self):
        center = frozen_array(self.center_m, "vehicles.center_m", np.float64, (None, 3))
        n = len(center)
        size = frozen_array(self.size_m, "vehicles.size_m", np.float64, (n, 3))
        speed = frozen_array(self.speed_mps, "vehicles.speed_mps", np.float64, (n,))
        if (size <= 0).any() or (speed < 0).any():
            raise InputError("vehicles: sizes must be > 0 and speeds >= 0")
        object.__setattr__(self, "center_m", center)
        object.__setattr__(self, "size_m", size)
        object.__setattr__(
            self, "yaw_rad", frozen_array(self.yaw_rad, "vehicles.yaw_rad", np.float64, (n,))
        )
        object.__setattr__(self, "speed_mps", speed)

    def __len__(self) -> int:
        return len(self.center_m)


@dataclass(frozen=True)
class WeatherContext:
    """Everything besides the range image that the models use.

    Attributes
    ----------
    world_to_sensor : ndarray, shape (4, 4)
        Pose of the world in the sensor frame for this sweep.
    vegetation : Volumes or None
        Roadside vegetation placed once per scene with
        :func:`weather.vegetation.place_volumes` (world frame).
    vehicles : Vehicles or None
        Vehicles that throw up spray when the rain spec asks for it.
    """

    world_to_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    vegetation: Volumes | None = None
    vehicles: Vehicles | None = None

    def __post_init__(self):
        pose = frozen_array(self.world_to_sensor, "context.world_to_sensor", np.float64, (4, 4))
        rot = pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or not math.isclose(pose[3, 3], 1.0):
            raise InputError("context.world_to_sensor: must be a rigid transform")
        object.__setattr__(self, "world_to_sensor", pose)
        if self.vegetation is not None and not isinstance(self.vegetation, Volumes):
            raise InputError("context.vegetation: expected weather.porous.Volumes or None")
        if self.vehicles is not None and not isinstance(self.vehicles, Vehicles):
            raise InputError("context.vehicles: expected weather.context.Vehicles or None")

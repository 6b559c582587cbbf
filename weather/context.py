"""What the weather models know about the sensor and the world.

weather/ sees only range images (DESIGN.md section 2), so everything else a
model needs arrives here as plain numbers and arrays: the sensor's detection
calibration, its pose in the world (vegetation stays fixed in the world),
the placed vegetation volumes and the vehicles that throw up spray.

Intensity and power convention
------------------------------
A return's ``intensity`` is the surface reflectivity times the cosine of the
incidence angle, range-compensated as Velodyne sensors report it (the sensor
model's ``intensity_falloff`` is 0). The received power of a hard target is
therefore proportional to ``intensity * T^2 / R^2`` (``T`` the one-way
transmittance of the air), and every model works in these units of m^-2.

The detection threshold is calibrated by one pair of numbers:
a target of intensity ``calibration_reflectivity`` at range ``max_range_m`` in
clear air is just detectable, so ``P_min = calibration_reflectivity /
max_range_m^2``. The defaults (0.1 at 100 m: a 10 % target at the HDL-32E's
rated 100 m, the way datasheets quote range) keep every car-like return the
sensor model produces inside 100 m above threshold in clear air. A return's
*margin* is its power over ``P_min``; it is detected when the margin is >= 1.

The sensor model cuts returns only at its maximum range, so it also reports
returns the calibration would call too weak (grazing ground far away has
intensity ~ 0.01). Those were detected, so their clear-air margin is raised to
1: they are the first returns weather removes. Near the threshold, loss is
gradual: a return's power fluctuates (``detection_sigma``), see
:meth:`SensorCalibration.survives`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import lambertw

from sim.scan import InputError, frozen_array
from weather.params import ModelParams, param
from weather.porous import Volumes

#: Per-ray probabilities below this are neglected (fewer than 0.1 rays per
#: 70,000-ray sweep), so that rays far from any decision skip the arithmetic.
NEGLIGIBLE_PROBABILITY = 1e-6


@dataclass(frozen=True)
class SensorCalibration(ModelParams):
    """Detection calibration and beam geometry of one sensor (defaults: HDL-32E)."""

    model = "sensor"
    summary = "detection threshold calibration and beam geometry"

    max_range_m: float = param(
        100.0,
        "m",
        "clear-air range at which a target of calibration_reflectivity is just detectable",
        low=0,
        low_open=True,
        high=10_000,
    )
    calibration_reflectivity: float = param(
        0.1,
        "1",
        "intensity of the target that is just detectable at max_range_m",
        low=0,
        low_open=True,
        high=1,
    )
    min_range_m: float = param(
        0.5, "m", "returns closer than this are not reported", low=0, high=100
    )
    beam_divergence_rad: float = param(
        3e-3,
        "rad",
        "full-angle beam divergence (footprint diameter per metre)",
        low=0,
        low_open=True,
        high=0.1,
    )
    detection_sigma: float = param(
        0.3,
        "1",
        "std of ln(power) of a return around its mean (log-logistic; speckle, noise)",
        low=0,
        high=3,
    )
    range_accuracy_m: float = param(
        0.02,
        "m",
        "range accuracy dR: a return at margin q has sigma dR / sqrt(2 q) (LISA)",
        low=0,
        high=1,
    )

    def check(self) -> None:
        if self.min_range_m >= self.max_range_m:
            raise InputError("sensor.min_range_m: must be smaller than sensor.max_range_m")

    @property
    def threshold_power_m2(self) -> float:
        """Detection threshold ``P_min`` in intensity / R^2 units (m^-2)."""
        return self.calibration_reflectivity / self.max_range_m**2

    @property
    def margin_scale(self) -> np.float32:
        """``R_cal^2 / rho_cal``: a return's margin is ``intensity * margin_scale / R^2``."""
        return np.float32(self.max_range_m**2 / self.calibration_reflectivity)

    def margin(self, intensity: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Clear-air detection margin ``(i / rho_cal) (R_cal / R)^2`` of returns.

        Parameters
        ----------
        intensity, range_m : ndarray, shape (...), float32
            Intensity in [0, 1] and range in metres (inf gives 0).

        Returns
        -------
        ndarray, shape (...), float32
        """
        return intensity * self.margin_scale / (range_m * range_m)

    def clear_margin(self, intensity: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """:meth:`margin` raised to at least 1: the sensor model reported these returns."""
        return np.maximum(self.margin(intensity, range_m), np.float32(1.0))

    def survives(self, clear_margin: np.ndarray, loss: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Whether returns detected in clear air are still detected after a power loss.

        A return's power fluctuates around its mean (speckle, noise) by a
        log-logistic factor S whose log has standard deviation
        ``detection_sigma`` (scale ``s = sigma sqrt(3) / pi``), so a return of
        mean margin q is detected with probability ``D(q) = 1 / (1 + q^(-1/s))``.
        The sensor model reported the return, so its fluctuation was large
        enough in clear air; with the same fluctuation it is still detected
        after the loss L with probability ``D(q0 L) / D(q0)``: 1 without loss,
        falling smoothly for returns near the threshold. ``sigma = 0`` gives
        the sharp threshold ``q0 L >= 1``. Probabilities within
        ``NEGLIGIBLE_PROBABILITY`` of 1 are taken as 1.

        Parameters
        ----------
        clear_margin : ndarray, shape (n,)
            Clear-air margin q0 (>= 1, from :meth:`clear_margin`).
        loss : ndarray, shape (n,)
            Power factor L in [0, 1] (two-way transmittance).
        u : ndarray, shape (n,)
            Uniform draws on [0, 1), one per return.

        Returns
        -------
        ndarray, shape (n,), bool
        """
        margin = clear_margin * loss
        if self.detection_sigma == 0:
            return margin >= 1.0
        out = margin >= self.sure_margin
        near = np.flatnonzero((margin > 0) & ~out)
        out[near] = u[near] < self.survival_probability(margin[near], clear_margin[near])
        return out

    def survival_probability(self, margin: np.ndarray, clear_margin: np.ndarray) -> np.ndarray:
        """``D(margin) / D(clear_margin)``, the probability in :meth:`survives` (sigma > 0).

        Parameters
        ----------
        margin, clear_margin : ndarray, shape (n,), float32
            Margin after the loss (> 0) and in clear air.

        Returns
        -------
        ndarray, shape (n,), float32
        """
        k = self.detection_exponent
        with np.errstate(over="ignore"):
            odds_lost = np.exp(-k * np.log(margin))
            odds_lost_clear = np.exp(-k * np.log(clear_margin))
        return (1.0 + odds_lost_clear) / (1.0 + odds_lost)

    @property
    def detection_exponent(self) -> np.float32:
        """``k = pi / (sqrt(3) detection_sigma)`` of :meth:`survives` (float32; > 0 sigma only)."""
        return np.float32(math.pi / (math.sqrt(3.0) * self.detection_sigma))

    @property
    def sure_margin(self) -> np.float32:
        """Margin from which :meth:`survives` takes detection as certain (> 0 sigma only).

        D(q0 L) / D(q0) > 1 - eps once (q0 L)^(-k) < eps, eps = ``NEGLIGIBLE_PROBABILITY``.
        """
        return np.float32(NEGLIGIBLE_PROBABILITY ** (-1.0 / self.detection_exponent))

    def range_at_margin(self, intensity, extinction_per_m: float, margin=1.0) -> np.ndarray:
        """Range where a hard target's margin falls to ``margin`` under extinction.

        Solves ``(i / rho_cal) (R_cal / R)^2 exp(-2 alpha R) = margin`` in closed
        form: ``R = W(alpha R_cal sqrt(i / (rho_cal margin))) / alpha`` with the
        Lambert W function (``R_cal sqrt(i / (rho_cal margin))`` at alpha = 0).

        Parameters
        ----------
        intensity : array_like
            Clear-air intensity of the target (reflectivity x cos(incidence)).
        extinction_per_m : float
            One-way extinction coefficient alpha (1/m).
        margin : array_like
            Margin to reach: 1 gives the detection range.

        Returns
        -------
        ndarray
            Range in metres.
        """
        clear = self.max_range_m * np.sqrt(
            np.asarray(intensity, dtype=float) / (self.calibration_reflectivity * margin)
        )
        if extinction_per_m == 0:
            return clear
        return lambertw(extinction_per_m * clear).real / extinction_per_m

    def intensity_of(self, power_m2: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Reported (range-compensated) intensity of a return of received power ``power_m2``."""
        return np.minimum(power_m2 * range_m * range_m, np.float32(1.0)).astype(np.float32)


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
    sensor : SensorCalibration
        The sensor's detection calibration (map it from the sensor model:
        ``max_range_m``, ``min_range_m``, ``beam_divergence_rad`` and
        ``range_noise_m`` as ``range_accuracy_m``).
    world_to_sensor : ndarray, shape (4, 4)
        Pose of the world in the sensor frame for this sweep.
    vegetation : Volumes or None
        Roadside vegetation placed once per scene with
        :func:`weather.vegetation.place_volumes` (world frame).
    vehicles : Vehicles or None
        Vehicles that throw up spray when the rain spec asks for it.
    """

    sensor: SensorCalibration = field(default_factory=SensorCalibration)
    world_to_sensor: np.ndarray = field(default_factory=lambda: np.eye(4))
    vegetation: Volumes | None = None
    vehicles: Vehicles | None = None

    def __post_init__(self):
        if not isinstance(self.sensor, SensorCalibration):
            raise InputError("context.sensor: expected a SensorCalibration")
        pose = frozen_array(self.world_to_sensor, "context.world_to_sensor", np.float64, (4, 4))
        rot = pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or not math.isclose(pose[3, 3], 1.0):
            raise InputError("context.world_to_sensor: must be a rigid transform")
        object.__setattr__(self, "world_to_sensor", pose)
        if self.vegetation is not None and not isinstance(self.vegetation, Volumes):
            raise InputError("context.vegetation: expected weather.porous.Volumes or None")
        if self.vehicles is not None and not isinstance(self.vehicles, Vehicles):
            raise InputError("context.vehicles: expected weather.context.Vehicles or None")

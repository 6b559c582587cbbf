"""Rain: attenuation, drop returns near the sensor, range noise and road spray.

Drops (LISA: Kilic et al., "Lidar Light Scattering Augmentation (LISA):
Physics-based Simulation of Adverse Weather Conditions for 3D Object
Detection", arXiv:2107.07004, 2021; repository velatkilic/LISA,
``pylisa/lisa.py``, ``pylisa/atmos_models.py``):

* Marshall-Palmer drop sizes ``N(D) = N0 exp(-Lambda D)``, N0 = 8000
  m^-3 mm^-1, ``Lambda = 4.1 R^-0.21`` mm^-1 for rain rate R in mm/h, drops
  from ``min_diameter_mm`` = 0.05 mm (number density
  ``N0 exp(-Lambda D_min) / Lambda``: 1997, 2789, 4055 m^-3 at 2.5, 10, 50 mm/h);
* drops reflect like the Fresnel reflectance of water at normal incidence,
  ``((m - 1) / (m + 1))^2 = 0.0199`` for m = 1.328, over the fraction of the
  beam they block; not seen closer than 1.5 m (bistatic blind zone);
* extinction, by default from the same drops with the geometric-optics
  efficiency Q_ext = 2: ``alpha = (pi / 4) * 2 * integral D^2 N(D) dD``
  (6.5e-4, 1.6e-3, 4.3e-3 1/m at 2.5, 10, 50 mm/h). Alternatively
  ``extinction=goodin``: Goodin et al., "Predicting the Influence of Rain on
  LIDAR in ADAS", Electronics 8(1):89, 2019, ``alpha = 0.01 R^0.6``
  (0.0173, 0.0398, 0.105 1/m), an empirical effective value about 25 times
  the drop physics, with Goodin's range noise ``0.02 R0 (1 - exp(-R))^2``;
* the strongest-return decision between the target and the drops in front
  (:mod:`weather.particles`): drop returns are dim and lie at 1.5-5 m; distant
  and dark targets near the threshold are lost; surviving returns get LISA's
  SNR-dependent range noise ``dR / sqrt(2 SNR)`` (beyond their clear-air noise),
  which grows with the rain rate as the SNR falls.

Road spray (optional; a heuristic, no published model was used): each moving
vehicle trails a box of droplets ``spray_length_m`` long and
``spray_height_m`` high, as wide as the vehicle plus 0.3 m, whose extinction is
``ln(20) / spray_visibility_m`` at ``spray_reference_speed_mps`` and above,
proportional to speed below. A ray returns from it as from a porous volume
(:mod:`weather.porous`) with the power ``pi / (2 S) / R^2``, the backscatter
of a thick droplet cloud of lidar ratio S = 65 sr (the fog model's), if its
margin reaches the detection threshold (a volume target: no surface
fluctuation), with the sensor's intensity for that power. Spray lies only on
the open part of a ray. Spray returns are labelled RAIN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.lidar_data import InputError, RangeImage, Source
from weather import draws, particles
from weather.context import Vehicles, WeatherContext
from weather.fog import HAHNER_LIDAR_RATIO_SR
from weather.fog import extinction_per_m as extinction_of_visibility
from weather.params import ModelParams, param
from weather.porous import Volumes, first_hits
from weather.returns import Returns, on_image

MARSHALL_PALMER_N0 = 8000.0  # m^-3 mm^-1


@dataclass(frozen=True)
class RainParams(ModelParams):
    """Rain and road-spray parameters (LISA / Goodin et al. defaults)."""

    model = "rain"
    summary = "drop returns near the sensor, attenuation, range noise, road spray"

    rate_mm_h: float = param(10.0, "mm/h", "rain rate", low=0, high=300, aliases=("rate",))
    extinction: str = param(
        "marshall_palmer",
        "",
        "attenuation model: from the drops, or Goodin's empirical fit",
        choices=("marshall_palmer", "goodin"),
    )
    refractive_index: float = param(
        1.328, "1", "refractive index of water at 905 nm", low=1, low_open=True, high=2
    )
    min_diameter_mm: float = param(0.05, "mm", "smallest drop considered", low=0.001, high=1)
    blind_range_m: float = param(
        1.5, "m", "drops closer than this are not seen (bistatic overlap)", low=0.1, high=20
    )
    goodin_coefficient: float = param(0.01, "1/m", "a in Goodin's alpha = a R^b", low=0, high=1)
    goodin_exponent: float = param(0.6, "1", "b in Goodin's alpha = a R^b", low=0, high=2)
    spray_visibility_m: float = param(
        math.inf,
        "m",
        "visibility inside the spray plume at reference speed; inf = no spray",
        low=0,
        low_open=True,
    )
    spray_length_m: float = param(
        8.0, "m", "length of the plume behind a vehicle", low=0.1, high=100
    )
    spray_height_m: float = param(1.2, "m", "height of the plume", low=0.1, high=10)
    spray_reference_speed_mps: float = param(
        25.0, "m/s", "speed at and above which the plume is densest", low=0.1, high=100
    )

    def is_identity(self) -> bool:
        return self.rate_mm_h == 0 and not self.has_spray

    @property
    def has_spray(self) -> bool:
        return not math.isinf(self.spray_visibility_m)

    @property
    def fresnel_reflectance(self) -> float:
        return ((self.refractive_index - 1) / (self.refractive_index + 1)) ** 2

    @property
    def extinction_per_m(self) -> float:
        if self.extinction == "goodin":
            return goodin_extinction_per_m(
                self.rate_mm_h, self.goodin_coefficient, self.goodin_exponent
            )
        return marshall_palmer_extinction_per_m(self.rate_mm_h, self.min_diameter_mm)


def marshall_palmer_slope_per_mm(rate_mm_h: float) -> float:
    """Marshall-Palmer ``Lambda = 4.1 R^-0.21`` (1/mm)."""
    return 4.1 * rate_mm_h**-0.21


def marshall_palmer_number_density_m3(rate_mm_h: float, min_diameter_mm: float = 0.05) -> float:
    """Drops per m^3 with D >= ``min_diameter_mm``: ``N0 exp(-Lambda D_min) / Lambda``."""
    lam = marshall_palmer_slope_per_mm(rate_mm_h)
    return MARSHALL_PALMER_N0 * math.exp(-lam * min_diameter_mm) / lam


def marshall_palmer_extinction_per_m(rate_mm_h: float, min_diameter_mm: float = 0.05) -> float:
    """Extinction of Marshall-Palmer drops with Q_ext = 2 (1/m); 0 at zero rate.

    ``(pi / 2) N0 integral_{D_min}^inf D^2 exp(-Lambda D) dD`` in closed form,
    converted from mm^2 to m^2.
    """
    if rate_mm_h == 0:
        return 0.0
    lam, d = marshall_palmer_slope_per_mm(rate_mm_h), min_diameter_mm
    moment = math.exp(-lam * d) * (d * d / lam + 2 * d / lam**2 + 2 / lam**3)
    return math.pi / 2 * MARSHALL_PALMER_N0 * moment * 1e-6


def goodin_extinction_per_m(rate_mm_h: float, a: float = 0.01, b: float = 0.6) -> float:
    """Goodin et al. (2019) empirical extinction ``a R^b`` (1/m)."""
    return a * rate_mm_h**b


def population(params: RainParams) -> particles.Population:
    """The drops as a particle population for :mod:`weather.particles`."""
    return particles.Population(
        number_density_m3=marshall_palmer_number_density_m3(
            params.rate_mm_h, params.min_diameter_mm
        ),
        min_diameter_mm=params.min_diameter_mm,
        slope_per_mm=marshall_palmer_slope_per_mm(params.rate_mm_h),
        reflectivity=params.fresnel_reflectance,
        extinction_per_m=params.extinction_per_m,
    )


def _goodin_noise(rate_mm_h: float) -> particles.RangeNoise:
    """Goodin's range noise ``0.02 R0 (1 - exp(-R))^2``."""
    return particles.RangeNoise(per_metre=0.02 * (1.0 - math.exp(-rate_mm_h)) ** 2)


def spray_volumes(vehicles: Vehicles, params: RainParams) -> tuple[Volumes, np.ndarray]:
    """Spray plumes behind moving vehicles (world frame) and their extinction (1/m)."""
    moving = vehicles.speed_mps > 0
    heading = np.stack([np.cos(vehicles.yaw_rad), np.sin(vehicles.yaw_rad)], -1)[moving]
    length, width, height = vehicles.size_m[moving].T
    behind = (length + params.spray_length_m) / 2
    center = np.column_stack(
        [
            vehicles.center_m[moving, :2] - heading * behind[:, None],
            vehicles.center_m[moving, 2] - height / 2 + params.spray_height_m / 2,
        ]
    )
    half = np.column_stack(
        [
            np.full(len(center), params.spray_length_m / 2),
            (width + 0.3) / 2,
            np.full(len(center), params.spray_height_m / 2),
        ]
    )
    volumes = Volumes(center, half, vehicles.yaw_rad[moving], np.ones(len(center), dtype=bool))
    speed = np.minimum(vehicles.speed_mps[moving] / params.spray_reference_speed_mps, 1.0)
    return volumes, extinction_of_visibility(params.spray_visibility_m) * speed


def _spray(returns: Returns, image: RangeImage, params: RainParams, rng, context) -> Returns:
    if context.vehicles is None:
        raise InputError(
            "rain.spray_visibility_m: spray needs the moving vehicles in WeatherContext.vehicles"
        )
    volumes, extinction = spray_volumes(context.vehicles, params)
    cal = image.calibration
    stop = np.minimum(returns.range_m, image.open_end_m)
    hits = first_hits(image, volumes, context.world_to_sensor, extinction, stop, rng)
    # A thick droplet cloud backscatters like dense fog: pi / (2 S) times the
    # range-squared power of a reflectivity-1 target, for a volume target
    # without the surfaces' fluctuation.
    power = np.float32(math.pi / (2.0 * HAHNER_LIDAR_RATIO_SR)) / (hits.depth_m * hits.depth_m)
    margin = cal.margin(power).astype(np.float32)
    seen = np.flatnonzero((margin >= 1.0) & (hits.depth_m >= cal.min_range_m))
    intensity = draws.intensity(cal, rng, power[seen], hits.depth_m[seen])
    out = returns.copy()
    out.flat().set(hits.ray[seen], hits.depth_m[seen], intensity, margin[seen], Source.RAIN)
    return out


def transform(
    returns: Returns,
    image: RangeImage,
    params: RainParams,
    rng: np.random.Generator,
    context: WeatherContext,
) -> Returns:
    """Array-level rain, then spray (each from its own child stream of ``rng``)."""
    if params.is_identity():
        return returns
    drops_rng, spray_rng = rng.spawn(2)
    if params.rate_mm_h > 0:
        noise = (
            _goodin_noise(params.rate_mm_h)
            if params.extinction == "goodin"
            else particles.snr_noise_m(image.calibration)
        )
        returns = particles.transform(
            returns,
            population(params),
            Source.RAIN,
            params.blind_range_m,
            noise,
            drops_rng,
            image,
        )
    if params.has_spray:
        returns = _spray(returns, image, params, spray_rng, context)
    return returns


def rain(
    image: RangeImage, params: RainParams, rng: np.random.Generator, context: WeatherContext
) -> RangeImage:
    """Rain (and spray) on one sweep; returns a new range image.

    Parameters
    ----------
    image : RangeImage
    params : RainParams
    rng : numpy.random.Generator
        Must carry a SeedSequence (``numpy.random.default_rng(seed)`` does):
        the drops and the spray draw from two children of it.
    context : WeatherContext
        For spray: ``vehicles`` and ``world_to_sensor``.
    """
    return on_image(transform, image, params, rng, context)

"""Snowfall: flake returns near the sensor and occlusion of what lies behind.

After Hahner et al., "LiDAR Snowfall Simulation for Robust 3D Object
Detection", CVPR 2022 (repository SysCV/LiDAR_snow_sim,
``tools/snowfall/sampling.py``, ``tools/snowfall/simulation.py``), simplified:

* the flake population follows Hahner's sampling: the volume fraction of
  snow (his "occupancy ratio") is ``R / (3.6e6 rho_s v_t)`` for a snowfall
  rate R in mm/h water equivalent, snow density rho_s (g/cm^3, water 1) and
  terminal velocity v_t (m/s): 2.78e-6 for 1 mm/h, 0.1 g/cm^3, 1 m/s;
  diameters are exponential with the Sekhon-Srivastava slope
  ``Lambda = 22.9 R^-0.45`` cm^-1 (= 2.29 R^-0.45 mm^-1), so the number
  density is ``volume fraction * Lambda^3 / pi`` (1.06e4 m^-3 at 1 mm/h);
* instead of Hahner's per-channel 2-D dart throwing and exact angular
  occlusion, flakes are a Poisson process in the 3-D beam cone and the
  strongest return is decided analytically (:mod:`weather.particles`, the
  same machinery as rain): a flake blocking the fraction (D / D_b)^2 of the
  beam returns ``rho_flake (D / D_b)^2 / r^2``;
* occlusion of the target by the flakes in front, on average, is their
  extinction ``alpha = (pi / 4) Q n E[D^2] = 1e3 * volume fraction *
  Lambda[1/mm]`` with Q = 2 (two-way, like rain): 6.4e-3 1/m at 1 mm/h, i.e. a
  visibility ln(20) / alpha of about 470 m; 690, 380 and 280 m at 0.5, 1.5
  and 2.5 mm/h, matching the usual classes (heavy snow below ~400 m);
* the flake reflectivity is exposed. Hahner sets 0.9 (in his intensity
  units); with this package's threshold calibration a reflectivity-0.9
  flake population would make nearly every sky ray return snow at 0.5 mm/h,
  far more than real sensors show, so the default is LISA's choice for
  snow, the Fresnel reflectance of ice (n = 1.3031 at 905 nm): 0.0173.

Noise-floor removal and the HDL-64 focal-distance intensity correction of
Hahner's code are left out (they are specific to the STF recordings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.lidar_data import RangeImage, Source
from weather import particles
from weather.context import WeatherContext
from weather.params import ModelParams, param
from weather.returns import Returns, on_image

#: Fresnel reflectance of ice at normal incidence, n = 1.3031 (LISA, lisa.py).
ICE_FRESNEL_REFLECTANCE = ((1.3031 - 1) / (1.3031 + 1)) ** 2


@dataclass(frozen=True)
class SnowParams(ModelParams):
    """Snowfall parameters (Hahner et al. 2022 population)."""

    model = "snow"
    summary = "flake returns near the sensor and occlusion (after Hahner et al. CVPR 2022)"

    rate_mm_h: float = param(
        1.5, "mm/h", "snowfall rate, water equivalent", low=0, high=20, aliases=("rate",)
    )
    snow_density_g_cm3: float = param(
        0.1, "g/cm^3", "density of the flakes (Hahner: 0.01-0.2)", low=0.01, high=0.9
    )
    terminal_velocity_mps: float = param(
        1.0, "m/s", "fall speed of the flakes (Hahner: 0.2-2)", low=0.1, high=10
    )
    flake_reflectivity: float = param(
        ICE_FRESNEL_REFLECTANCE,
        "1",
        "effective reflectivity of a flake",
        low=0,
        low_open=True,
        high=1,
    )
    blind_range_m: float = param(
        1.5, "m", "flakes closer than this are not seen (bistatic overlap)", low=0.1, high=20
    )

    def is_identity(self) -> bool:
        return self.rate_mm_h == 0

    @property
    def volume_fraction(self) -> float:
        return occupancy_ratio(self.rate_mm_h, self.snow_density_g_cm3, self.terminal_velocity_mps)

    @property
    def slope_per_mm(self) -> float:
        return sekhon_srivastava_slope_per_mm(self.rate_mm_h)

    @property
    def number_density_m3(self) -> float:
        return self.volume_fraction * self.slope_per_mm**3 / math.pi * 1e9

    @property
    def extinction_per_m(self) -> float:
        return 1e3 * self.volume_fraction * self.slope_per_mm


def occupancy_ratio(rate_mm_h: float, snow_density_g_cm3: float, velocity_mps: float) -> float:
    """Volume fraction of falling snow (Hahner et al. 2022): ``R / (3.6e6 rho_s v_t)``."""
    return rate_mm_h / (3.6e6 * snow_density_g_cm3 * velocity_mps)


def sekhon_srivastava_slope_per_mm(rate_mm_h: float) -> float:
    """Exponential size-distribution slope ``22.9 R^-0.45`` cm^-1, in 1/mm."""
    return 2.29 * rate_mm_h**-0.45


def population(params: SnowParams) -> particles.Population:
    return particles.Population(
        number_density_m3=params.number_density_m3,
        min_diameter_mm=0.0,
        slope_per_mm=params.slope_per_mm,
        reflectivity=params.flake_reflectivity,
        extinction_per_m=params.extinction_per_m,
    )


def transform(
    returns: Returns,
    image: RangeImage,
    params: SnowParams,
    rng: np.random.Generator,
    context: WeatherContext,
) -> Returns:
    """Array-level snowfall (see the module docstring)."""
    if params.is_identity():
        return returns
    return particles.transform(
        returns,
        population(params),
        Source.SNOW,
        params.blind_range_m,
        particles.snr_noise_m(image.calibration),
        rng,
        image,
    )


def snow(
    image: RangeImage, params: SnowParams, rng: np.random.Generator, context: WeatherContext
) -> RangeImage:
    """Snowfall on one sweep; returns a new range image (the context is not used)."""
    return on_image(transform, image, params, rng, context)

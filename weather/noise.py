"""Sensor faults: range noise, random dropout, a dead beam and crosstalk.

These are the sensor's own imperfections, applied last (after the weather):

* range noise: Gaussian, ``range_sigma_m``, added to every return (the
  sensor model's own ``range_noise_m`` is already in its output, so this is
  extra noise, e.g. a degraded unit); returns pushed outside the sensor's
  range limits are dropped;
* dropout: each return is lost with probability ``dropout_fraction``
  (CARLA's ``dropoff_general_rate`` is the same idea);
* dead beam: every return of beam ``dead_beam`` (row index of the range
  image, -1 for none) is lost;
* crosstalk: with probability ``crosstalk_fraction`` a ray receives a pulse
  from another lidar at a uniform random range on the open part of the ray
  (from the minimum range to its first hard surface or the rated range),
  with intensity uniform on [0, ``crosstalk_intensity``] (as the sensor
  reports it: in its intensity steps); as the first pulse
  to arrive it replaces a farther return (a heuristic, no published model).
  A ray that the carrying vehicle's body blocks sees no other lidar.
  Crosstalk returns are labelled NOISE, with margin 1 (the foreign pulse
  just triggered the detector).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.lidar_data import InputError, RangeImage, Source
from weather import draws
from weather.context import WeatherContext
from weather.params import ModelParams, param
from weather.returns import Returns, on_image


@dataclass(frozen=True)
class NoiseParams(ModelParams):
    """Sensor-fault parameters (all zero: no effect)."""

    model = "noise"
    summary = "sensor faults (range noise, dropout, a dead beam, crosstalk)"

    range_sigma_m: float = param(0.02, "m", "extra Gaussian range noise (1 sigma)", low=0, high=5)
    dropout_fraction: float = param(
        0.005, "1", "probability that a return is lost", low=0, high=1, aliases=("dropout",)
    )
    dead_beam: int = param(
        -1, "", "beam (row) that returns nothing; -1 = none", low=-1, high=1023, integer=True
    )
    crosstalk_fraction: float = param(
        0.0,
        "1",
        "probability that a ray receives another lidar's pulse",
        low=0,
        high=1,
        aliases=("crosstalk",),
    )
    crosstalk_intensity: float = param(
        0.1, "1", "largest intensity of a crosstalk return", low=0, high=1
    )

    def is_identity(self) -> bool:
        return (
            self.range_sigma_m == 0
            and self.dropout_fraction == 0
            and self.dead_beam < 0
            and self.crosstalk_fraction == 0
        )


def transform(
    returns: Returns,
    image: RangeImage,
    params: NoiseParams,
    rng: np.random.Generator,
    context: WeatherContext,
) -> Returns:
    """Array-level sensor faults (see the module docstring)."""
    if params.is_identity():
        return returns
    if params.dead_beam >= image.shape[0]:
        raise InputError(
            f"noise.dead_beam: {params.dead_beam} is outside this sensor's beams "
            f"[-1, {image.shape[0] - 1}]"
        )
    cal = image.calibration
    shape = returns.range_m.shape
    out = returns.copy()
    o = out.flat()

    n = shape[0] * shape[1]
    # Every draw is made per ray of the sweep (not per current return), so a
    # ray gets the same faults whatever the effects before this one did.
    jitter = np.float32(params.range_sigma_m) * draws.normal(rng, n)
    dropped = draws.bernoulli_subset(rng, n, params.dropout_fraction)
    if params.crosstalk_fraction > 0:
        talk = draws.bernoulli_subset(rng, n, params.crosstalk_fraction)
        end = image.open_end_m.reshape(-1)[talk]
        talk_range = cal.min_range_m + (end - cal.min_range_m) * draws.uniform(rng, len(talk))
        talk_intensity = cal.report(params.crosstalk_intensity * draws.uniform(rng, len(talk)))
        closer = np.flatnonzero((talk_range < o.range_m[talk]) & (end > cal.min_range_m))
        o.set(talk[closer], talk_range[closer], talk_intensity[closer], 1.0, Source.NOISE)
    if params.range_sigma_m > 0:
        # Jitter times 0 or 1 rather than a gather and scatter of the returns:
        # the same sums, a fraction of the cost.
        hit = o.source != int(Source.NONE)
        o.range_m[...] += jitter * hit
        outside = (o.range_m < cal.min_range_m) | (o.range_m > cal.max_range_m)
        o.drop(np.flatnonzero(hit & outside))
    o.drop(dropped)
    if params.dead_beam >= 0:
        out.drop(params.dead_beam)
    return out


def noise(
    image: RangeImage, params: NoiseParams, rng: np.random.Generator, context: WeatherContext
) -> RangeImage:
    """Sensor faults on one sweep; returns a new range image (the context is not used)."""
    return on_image(transform, image, params, rng, context)

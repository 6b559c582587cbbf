"""Snowfall: Hahner's occupancy, the flake population, returns and occlusion."""

import math

import numpy as np
import pytest

from sim.lidar_data import InputError, Source
from tests.weather.conftest import assert_same_returns
from weather.context import WeatherContext
from weather.snow import SnowParams, occupancy_ratio, sekhon_srivastava_slope_per_mm, snow
from weather.synthetic import wall_image

CONTEXT = WeatherContext()


def test_occupancy_ratio_oracle():
    # weather-physics.md section 6, item 19.
    assert occupancy_ratio(1.0, 0.1, 1.0) == pytest.approx(2.78e-6, rel=1e-3)
    # precompute.py's pair: 2.5 mm/h at 1.6 m/s gives ~4.3e-6.
    assert occupancy_ratio(2.5, 0.1, 1.6) == pytest.approx(4.3e-6, rel=0.01)


def test_flake_population_and_visibility():
    params = SnowParams(rate_mm_h=1.0)
    assert sekhon_srivastava_slope_per_mm(1.0) == pytest.approx(2.29)
    # n = f_v Lambda^3 / pi: 1.06e4 flakes per m^3 at 1 mm/h.
    assert params.number_density_m3 == pytest.approx(1.06e4, rel=0.01)
    # Its volume fraction is the occupancy ratio (E[pi D^3 / 6] = pi / Lambda^3).
    mean_volume_mm3 = math.pi / params.slope_per_mm**3
    assert params.number_density_m3 * mean_volume_mm3 * 1e-9 == pytest.approx(
        params.volume_fraction
    )
    visibility = [math.log(20) / SnowParams(rate_mm_h=r).extinction_per_m for r in (0.5, 1.5, 2.5)]
    assert visibility == pytest.approx([690, 377, 285], rel=0.02)


def test_zero_snowfall_is_the_identity():
    image = wall_image(25.0)
    assert_same_returns(
        snow(image, SnowParams(rate_mm_h=0.0), np.random.default_rng(0), CONTEXT), image
    )


def test_snow_returns_near_the_sensor_and_grow_with_rate(sky):
    counts = []
    for rate in (0.5, 1.5, 2.5):
        out = snow(sky, SnowParams(rate_mm_h=rate), np.random.default_rng(1), CONTEXT)
        r = out.range_m[out.source == Source.SNOW]
        counts.append(len(r))
        assert r.min() >= 1.5
        assert np.quantile(r, 0.99) <= 7.5
    assert np.all(np.diff(counts) > 0)


def test_occlusion_attenuates_and_removes_far_returns(highway):
    image = highway.image
    solid = np.isin(image.source, (Source.GROUND, Source.VEHICLE))
    affected = []
    for rate in (0.5, 1.5, 2.5):
        out = snow(image, SnowParams(rate_mm_h=rate), np.random.default_rng(2), CONTEXT)
        affected.append(np.mean(out.source[solid] != image.source[solid]))
        kept = solid & (out.source == image.source)
        alpha = SnowParams(rate_mm_h=rate).extinction_per_m
        np.testing.assert_allclose(
            out.intensity[kept],
            image.intensity[kept] * np.exp(np.float32(-2 * alpha) * image.range_m[kept]),
            rtol=1e-6,
        )
    assert np.all(np.diff(affected) > 0)


def test_negative_snowfall_is_an_error():
    with pytest.raises(InputError, match=r"snow.rate_mm_h.*\[0, 20\] mm/h"):
        SnowParams(rate_mm_h=-0.5)
